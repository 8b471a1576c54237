"""Stage 1: train the VQ-VAE on reconstruction; the loop itself is in ``loop.py``.

``VQVAEStage`` is selected by validation reconstruction ADE. Stage 2 (``prior_stage.py``)
trains the code prior with this VQ-VAE frozen. Loading a trained VQ-VAE for use is
:func:`lrvq.checkpoints.load_vqvae`.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import torch

from lrvq.config import Config
from lrvq.data.batch import DatasetInfo, SceneBatch, SceneSet
from lrvq.evaluation.reconstruction import reconstruction_metrics
from lrvq.models.codebooks import lambda_xi as lambda_ramp
from lrvq.models.vqvae import VQVAE
from lrvq.training.loop import LoopSettings, seed_everything


class VQVAEStage:
    name = "vqvae"
    select_key = "recon_ade"

    def __init__(self, cfg: Config, info: DatasetInfo):
        seed_everything(cfg.train.seed)  # the initial weights depend on the seed alone
        self.cfg, self.info = cfg, info
        self.model = VQVAE(cfg.model, info.past_len, info.future_len, cfg.model.scale or info.scale)
        self.lambda_xi = 0.0

    def settings(self) -> LoopSettings:
        t = self.cfg.train
        return LoopSettings(
            epochs=t.epochs, batch_size=t.batch_size, lr=t.lr, betas=t.betas, weight_decay=t.weight_decay,
            lr_milestones=t.lr_milestones, lr_gamma=t.lr_gamma, rotation_deg=t.rotation_deg,
            val_every=t.val_every, seed=t.seed, threads=t.threads, device=t.device, grad_clip=t.grad_clip,
        )

    def lambda_at(self, progress: float) -> float:
        """Cosine ramp of lambda_xi from 0 to 1 over the first ``model.lambda_ramp`` of training."""
        if self.cfg.model.codebook != "low_rank":
            return 1.0
        ramp = max(self.cfg.model.lambda_ramp, 1e-9)
        return float(lambda_ramp(min(1.0, progress / ramp)))

    def train_loss(self, model: torch.nn.Module, batch: SceneBatch, progress: float):
        self.lambda_xi = self.lambda_at(progress)
        out = model(batch, self.lambda_xi)
        with torch.no_grad():
            err = (out["recon"] - batch.future).norm(dim=-1).mean(-1)
            ade = float(err[batch.agent_mask].mean())
        return out["loss"], {
            "loss": out["loss"].item(),
            "recon_loss": out["recon_loss"].item(),
            "commit_loss": out["commit_loss"].item(),
            "ade": ade,
            "lambda_xi": self.lambda_xi,
        }

    def validate(self, model: torch.nn.Module, val_set: SceneSet, progress: float) -> dict[str, float]:
        self.lambda_xi = self.lambda_at(progress)
        metrics = reconstruction_metrics(model, val_set, self.lambda_xi)
        metrics.pop("num_agents")
        return metrics

    def meta(self) -> dict[str, Any]:
        return {"stage": self.name, "config": self.cfg.to_dict(), "info": asdict(self.info),
                "lambda_xi": self.lambda_xi}

