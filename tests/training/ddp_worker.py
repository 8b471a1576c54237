"""Run by test_distributed.py under torchrun: train a tiny VQ-VAE, then a prior on it, and save
this rank's weights of both."""

import sys
from pathlib import Path

import torch.distributed as dist
from safetensors.torch import save_file

from lrvq.training.loop import train
from lrvq.training.prior_stage import PriorStage
from lrvq.training.vqvae_stage import VQVAEStage
from tests.synthetic import INFO, scenes, split, tiny_config

out = Path(sys.argv[1])
cfg = tiny_config("train.epochs=2", "train.batch_size=8", "prior.epochs=1")
fit, val = split(scenes(40, max_agents=3))
vq = VQVAEStage(cfg, INFO)
train(vq, vq.settings(), fit, val, out / "vqvae", progress_bar=False)
rank = dist.get_rank()
save_file({k: v.contiguous() for k, v in vq.model.state_dict().items()}, str(out / f"vqvae_rank{rank}.safetensors"))
dist.barrier()  # rank 0 has written best.safetensors
prior = PriorStage(cfg, INFO, out / "vqvae" / "best.safetensors")
train(prior, prior.settings(), fit, val, out / "prior", progress_bar=False)
save_file({k: v.contiguous() for k, v in prior.model.state_dict().items()}, str(out / f"prior_rank{rank}.safetensors"))
dist.destroy_process_group()
