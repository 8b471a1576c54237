"""Run by test_distributed.py under torchrun: train a tiny VQ-VAE, save this rank's weights."""

import sys
from pathlib import Path

import torch.distributed as dist
from safetensors.torch import save_file

from lrvq.training.loop import train
from lrvq.training.stages import VQVAEStage
from tests.synthetic import INFO, scenes, split, tiny_config

out = Path(sys.argv[1])
cfg = tiny_config("train.epochs=2", "train.batch_size=8")
fit, val = split(scenes(40, max_agents=3))
stage = VQVAEStage(cfg, INFO)
train(stage, stage.settings(), fit, val, out / "run", progress_bar=False)
rank = dist.get_rank()
save_file({k: v.contiguous() for k, v in stage.model.state_dict().items()}, str(out / f"rank{rank}.safetensors"))
dist.destroy_process_group()
