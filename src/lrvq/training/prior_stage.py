"""Stage 2: train the discrete-diffusion code prior with the stage-1 VQ-VAE frozen.

Model selection uses the validation split: the diffusion loss at fixed, seeded steps (so the
score is comparable between epochs). Code accuracy is reported beside it in two forms:
``acc`` (argmax of the predicted x0 equals the posterior code, averaged over uniformly drawn
steps) and ``acc_masked`` (the same from fully masked tokens, i.e. from the context alone: the
prior's single best guess of each code; this is the accuracy of Table 2 as we read it).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from lrvq.config import Config
from lrvq.data.batch import DatasetInfo, SceneBatch, SceneSet
from lrvq.models.lrvq import LRVQ
from lrvq.training.checkpoint import load_model_weights
from lrvq.training.loop import LoopSettings, seed_everything
from lrvq.training.stages import load_vqvae, read_stage


class PriorStage:
    name = "prior"
    select_key = "loss"

    def __init__(self, cfg: Config, info: DatasetInfo, vqvae_path: str | Path):
        seed_everything(cfg.train.seed)
        vqvae, vq_meta = load_vqvae(vqvae_path)
        self.cfg, self.info, self.vqvae_path = cfg, info, str(vqvae_path)
        # the architecture of stage 1 comes from its checkpoint, whatever the stage-2 config says
        self.cfg.model = Config.from_dict(vq_meta["config"]).model
        self.model = LRVQ(vqvae, cfg.prior, vq_meta.get("lambda_xi", 1.0))

    def settings(self) -> LoopSettings:
        t, p = self.cfg.train, self.cfg.prior
        return LoopSettings(
            epochs=p.epochs, batch_size=p.batch_size, lr=p.lr, betas=t.betas, weight_decay=t.weight_decay,
            lr_milestones=t.lr_milestones, lr_gamma=t.lr_gamma, rotation_deg=p.rotation_deg,
            val_every=p.val_every, seed=t.seed, threads=t.threads, device=t.device, grad_clip=t.grad_clip,
        )

    def train_loss(self, model: torch.nn.Module, batch: SceneBatch, progress: float):
        out = model(batch)
        return out["loss"], {"loss": out["loss"].item(), "acc": out["acc"].item()}

    @torch.no_grad()
    def validate(self, model: LRVQ, val_set: SceneSet, progress: float) -> dict[str, float]:
        return prior_metrics(model, val_set)

    def meta(self) -> dict[str, Any]:
        return {"stage": self.name, "config": self.cfg.to_dict(), "info": asdict(self.info),
                "lambda_xi": float(self.model.lambda_xi), "vqvae": self.vqvae_path}


@torch.no_grad()
def prior_metrics(model: LRVQ, scenes: SceneSet, batch_size: int = 256, seed: int = 0) -> dict[str, float]:
    """Validation loss and code accuracies, with seeded steps and noise (comparable over time)."""
    was = model.training
    model.eval()
    device = next(model.parameters()).device
    gen = torch.Generator(device=device).manual_seed(seed)
    loss_sum = acc_sum = masked_sum = weight_sum = 0.0
    for batch in scenes.batches(batch_size):
        batch = batch.to(device)
        B, n = batch.num_scenes, float(batch.num_agents)
        t = torch.randint(1, model.diffusion.steps + 1, (B,), generator=gen, device=device)
        out = model(batch, t=t, generator=gen)
        full = torch.full((B,), model.diffusion.steps, dtype=torch.long, device=device)
        masked = model(batch, t=full, generator=gen)
        loss_sum += float(out["loss"]) * n
        acc_sum += float(out["acc"]) * n
        masked_sum += float(masked["acc"]) * n
        weight_sum += n
    model.train(was)
    w = max(weight_sum, 1.0)
    return {"loss": loss_sum / w, "acc": acc_sum / w, "acc_masked": masked_sum / w}


def load_forecaster(path: str | Path, device: str = "cpu") -> tuple[LRVQ, dict[str, Any]]:
    """A trained forecaster (VQ-VAE + prior) from a stage-2 checkpoint, in eval mode."""
    tensors, meta, cfg, vqvae = read_stage(path, "prior")
    model = LRVQ(vqvae, cfg.prior, meta["lambda_xi"])
    load_model_weights(model, tensors)
    return model.to(device).eval(), meta
