"""Stage 2: train the discrete-diffusion code prior with the stage-1 VQ-VAE frozen.

Model selection uses the validation split: the diffusion loss at fixed, seeded steps (so the
score is comparable between epochs), with the code accuracies beside it
(:func:`lrvq.evaluation.prior.prior_metrics`). Loading the trained forecaster for use is
:func:`lrvq.checkpoints.load_forecaster`.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from lrvq.checkpoints import check_dataset, load_vqvae, resolve_checkpoint
from lrvq.config import Config
from lrvq.data import dataset_files
from lrvq.data.batch import DatasetInfo, SceneBatch, SceneSet
from lrvq.evaluation.prior import prior_metrics
from lrvq.files import portable_path
from lrvq.models.lrvq import LRVQ
from lrvq.training.loop import LoopSettings, seed_everything


class PriorStage:
    name = "prior"
    select_key = "loss"

    def __init__(self, cfg: Config, info: DatasetInfo, vqvae_path: str | Path, init: str | Path | None = None):
        """``init``: a forecaster whose prior network to start from (fresh optimiser and
        schedule), e.g. to fine-tune a shipped model's prior after its stage 1 was fine-tuned."""
        seed_everything(cfg.train.seed)
        vqvae, vq_meta = load_vqvae(vqvae_path)
        # a prior learns the codes of its data: a VQ-VAE of another dataset is refused
        check_dataset(vq_meta, info.name, vqvae_path, hint="train the prior on a VQ-VAE of that dataset",
                      unit=info.unit)
        self.cfg, self.info, self.vqvae_path = cfg, info, portable_path(vqvae_path)
        # where that stage 1 itself started (``train vqvae --init``), so a forecaster file names it
        self.vqvae_init = {k: vq_meta[k] for k in ("init", "init_sha256") if k in vq_meta}
        # the architecture of stage 1 comes from its checkpoint, whatever the stage-2 config says
        self.cfg.model = Config.from_dict(vq_meta["config"]).model
        self.model = LRVQ(vqvae, cfg.prior, vq_meta.get("lambda_xi", 1.0))
        self.init, self.init_sha256 = None, None
        if init is not None:
            from lrvq.checkpoints import init_weights

            meta = init_weights(self.model.denoiser, init, "denoiser")
            self.init, self.init_sha256 = portable_path(init), meta["init_sha256"]
        self.input_files = [Path(vqvae_path), *([resolve_checkpoint(str(init))] if init is not None else []),
                            *dataset_files(cfg.data.dataset, cfg.data.data_dir)]

    def inputs(self) -> list[Path]:
        """The files this run reads (--vqvae, --init, its dataset's CSV): the loop refuses a run
        folder whose files would replace one of them."""
        return list(self.input_files)

    def settings(self) -> LoopSettings:
        t, p = self.cfg.train, self.cfg.prior
        return LoopSettings(
            epochs=p.epochs, batch_size=p.batch_size, lr=p.lr, betas=t.betas, weight_decay=t.weight_decay,
            lr_milestones=t.lr_milestones, lr_gamma=t.lr_gamma, rotation_deg=p.rotation_deg, scale_range=p.scale_range,
            val_every=p.val_every, seed=t.seed, threads=t.threads, device=t.device, grad_clip=t.grad_clip,
            schedule=p.lr_schedule, warmup=p.warmup, min_lr=t.min_lr, ema=p.ema, ema_warmup=p.ema_warmup,
        )

    def train_loss(self, model: torch.nn.Module, batch: SceneBatch, progress: float):
        out = model(batch)
        return out["loss"], {"loss": out["loss"].item(), "acc": out["acc"].item()}

    @torch.no_grad()
    def validate(self, model: LRVQ, val_set: SceneSet, progress: float) -> dict[str, float]:
        return prior_metrics(model, val_set)

    def meta(self) -> dict[str, Any]:
        meta = {"stage": self.name, "config": self.cfg.to_dict(), "info": asdict(self.info),
                "lambda_xi": float(self.model.lambda_xi), "vqvae": self.vqvae_path}
        meta.update({"vqvae_" + k: v for k, v in self.vqvae_init.items()})  # vqvae_init, vqvae_init_sha256
        return meta if self.init is None else {**meta, "init": self.init, "init_sha256": self.init_sha256}
