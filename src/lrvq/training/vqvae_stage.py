"""Stage 1: train the VQ-VAE on reconstruction; the loop itself is in ``loop.py``.

``VQVAEStage`` is selected by validation reconstruction ADE. Stage 2 (``prior_stage.py``)
trains the code prior with this VQ-VAE frozen. Loading a trained VQ-VAE for use is
:func:`lrvq.checkpoints.load_vqvae`.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from lrvq.config import Config
from lrvq.data import dataset_files
from lrvq.data.batch import DatasetInfo, SceneBatch, SceneSet
from lrvq.evaluation.reconstruction import reconstruction_metrics
from lrvq.files import portable_path
from lrvq.models.codebooks import lambda_xi as lambda_ramp
from lrvq.models.vqvae import VQVAE
from lrvq.training.loop import LoopSettings, seed_everything
from lrvq.checkpoints import resolve_checkpoint


class VQVAEStage:
    name = "vqvae"
    select_key = "recon_ade"

    def __init__(self, cfg: Config, info: DatasetInfo, init: str | Path | None = None):
        """``init``: a trained checkpoint (stage 1 or forecaster) to start from instead of random
        weights, to fine-tune on other tracks or train a finished model longer. Such a run has
        a fresh optimiser and learning-rate schedule but skips what only a fresh model needs:
        the k-means codebook initialisation, the lambda_xi hold and ramp (lambda_xi is the
        trained model's from the first step) and the VQ-weight ramp."""
        seed_everything(cfg.train.seed)  # the initial weights depend on the seed alone
        self.cfg, self.info = cfg, info
        self.model = VQVAE(cfg.model, info.past_len, info.future_len, cfg.model.scale or info.scale)
        self.lambda_xi = 0.0
        self.reached = 0.0  # the progress a resumed run had reached by its own length (on_resume)
        self.init, self.init_sha256, self.init_lambda_xi = None, None, None
        if init is not None:
            from lrvq.checkpoints import init_weights

            meta = init_weights(self.model, init, "vqvae")
            self.init, self.init_sha256 = portable_path(init), meta["init_sha256"]
            self.init_lambda_xi = float(meta.get("lambda_xi", 1.0))
        self.input_files = [*([resolve_checkpoint(str(init))] if init is not None else []),
                            *dataset_files(cfg.data.dataset, cfg.data.data_dir)]

    def inputs(self) -> list[Path]:
        """The files this run reads (its --init checkpoint, its dataset's CSV): the loop refuses a
        run folder whose files would replace one of them."""
        return list(self.input_files)

    def settings(self) -> LoopSettings:
        t = self.cfg.train
        return LoopSettings(
            epochs=t.epochs, batch_size=t.batch_size, lr=t.lr, betas=t.betas, weight_decay=t.weight_decay,
            lr_milestones=t.lr_milestones, lr_gamma=t.lr_gamma, rotation_deg=t.rotation_deg, scale_range=t.scale_range,
            val_every=t.val_every, seed=t.seed, threads=t.threads, device=t.device, grad_clip=t.grad_clip,
            schedule=t.schedule, warmup=t.warmup, min_lr=t.min_lr, ema=t.ema, ema_warmup=t.ema_warmup,
        )

    def lambda_at(self, progress: float) -> float:
        """lambda_xi: 0 for the first ``model.lambda_hold`` of training, then a cosine ramp to 1
        over the next ``model.lambda_ramp``."""
        if self.cfg.model.codebook != "low_rank":
            return 1.0
        if self.init_lambda_xi is not None:
            return self.init_lambda_xi
        ramp = max(self.cfg.model.lambda_ramp, 1e-9)
        progress = max(progress, self.reached)
        return float(lambda_ramp(min(1.0, max(0.0, progress - self.cfg.model.lambda_hold) / ramp)))

    def vq_weight_at(self, progress: float) -> float:
        """Weight of the embedding + commitment losses: a linear ramp over ``model.vq_warmup``."""
        warm = self.cfg.model.vq_warmup
        return 1.0 if warm <= 0 or self.init is not None else min(1.0, max(progress, self.reached) / warm)

    def on_resume(self, meta: dict[str, Any]) -> None:
        """A run resumed with more ``train.epochs`` has a smaller progress than it had reached:
        its learning rate follows the longer schedule (a warm restart), but the lambda_xi and
        VQ-weight ramps stay where the run had brought them instead of stepping back."""
        state, epochs = meta["train_state"], meta.get("config", {}).get("train", {}).get("epochs")
        if epochs:
            self.reached = max(self.reached, state["epoch"] / epochs)

    def train_loss(self, model: torch.nn.Module, batch: SceneBatch, progress: float):
        self.lambda_xi = self.lambda_at(progress)
        out = model(batch, self.lambda_xi, vq_weight=self.vq_weight_at(progress))
        self._remember_latents(out, progress)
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

    # ------------------------------------------------ codebook care (k-means init, dead codes)
    def _remember_latents(self, out: dict, progress: float) -> None:
        if self.cfg.model.codebook_init != "kmeans" and not self.cfg.model.reseed_dead:
            return
        z = out["z"].detach().reshape(-1, out["z"].shape[-1])
        self._latents = z
        codes = out["codes_packed"].reshape(-1)
        used = torch.bincount(codes, minlength=self.cfg.model.codebook_size) > 0
        self._used = used if getattr(self, "_used", None) is None else self._used | used
        if self.cfg.model.codebook_init == "kmeans" and progress == 0.0 and self.init is None:
            self._pending_init = True  # the first step of a run (never again after a resume)

    @torch.no_grad()
    def end_epoch(self, model: torch.nn.Module) -> None:
        """k-means initialisation of the codebook's static table from the first epoch's latents
        (``model.codebook_init=kmeans``) and re-seeding of the codewords nobody chose during the
        epoch onto random latents of its last batch (``model.reseed_dead``). Only the static
        table ``e`` is touched (static and low-rank codebooks).

        Under torchrun each rank sees its own latents: a codeword counts as used when any rank
        chose it, rank 0 alone computes the new table, and it is broadcast to every rank, so the
        ranks' codebooks stay equal."""
        self.reseeded = False
        table = getattr(model.codebook_module, "weight", None)
        z = getattr(self, "_latents", None)
        if table is None or z is None or len(z) == 0:
            return
        distributed = torch.distributed.is_available() and torch.distributed.is_initialized()
        if distributed and getattr(self, "_used", None) is not None:
            used = self._used.to(torch.int32)
            torch.distributed.all_reduce(used, op=torch.distributed.ReduceOp.MAX)
            self._used = used.bool()
        self._update_table(table, z)
        if distributed and self.reseeded:  # every rank decides alike (pending init, used codes)
            torch.distributed.broadcast(table.data, src=0)
        self._used = None

    def _update_table(self, table: torch.Tensor, z: torch.Tensor) -> None:
        """The k-means initialisation or the dead-code re-seeding of :meth:`end_epoch`, from this
        rank's latents (rank 0's win under torchrun)."""
        C = table.shape[0]
        if getattr(self, "_pending_init", False):
            from sklearn.cluster import KMeans

            seed = int(torch.randint(0, 2**31 - 1, ()).item())  # from the global (saved) RNG
            centres = KMeans(C, n_init=1, random_state=seed).fit(z.cpu().numpy()[:20000]).cluster_centers_
            table.copy_(torch.as_tensor(centres, dtype=table.dtype))
            self._pending_init, self.reseeded = False, True
        elif self.cfg.model.reseed_dead and self._used is not None:
            dead = (~self._used).nonzero().flatten()
            if len(dead):
                pick = torch.randint(0, len(z), (len(dead),))
                table[dead] = z[pick].to(table.dtype)
                self.reseeded = True

    def validate(self, model: torch.nn.Module, val_set: SceneSet, progress: float) -> dict[str, float]:
        self.lambda_xi = self.lambda_at(progress)
        metrics = reconstruction_metrics(model, val_set, self.lambda_xi)
        metrics.pop("num_agents")
        return metrics

    def meta(self) -> dict[str, Any]:
        meta = {"stage": self.name, "config": self.cfg.to_dict(), "info": asdict(self.info),
                "lambda_xi": self.lambda_xi}
        return meta if self.init is None else {**meta, "init": self.init, "init_sha256": self.init_sha256}

