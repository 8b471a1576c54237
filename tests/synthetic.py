"""Small synthetic scenes for tests that must run anywhere (no dataset needed)."""

from __future__ import annotations

import numpy as np
import torch

from lrvq.config import Config
from lrvq.data.batch import DatasetInfo, SceneSet, pack_scenes

INFO = DatasetInfo("synthetic", 0.4, "m", 8, 12, (2.0, 4.8), 2.0)


def scenes(n: int = 40, max_agents: int = 3, seed: int = 0) -> SceneSet:
    """Scenes of 1..max_agents agents walking straight lines with a little curvature."""
    rng = np.random.default_rng(seed)
    past, future = [], []
    t = np.arange(20)[None, :, None] * INFO.step_seconds
    for _ in range(n):
        a = int(rng.integers(1, max_agents + 1))
        start = rng.normal(size=(a, 1, 2)) * 3
        vel = rng.normal(size=(a, 1, 2))
        acc = rng.normal(size=(a, 1, 2)) * 0.1
        xy = start + vel * t + acc * t**2
        past.append(xy[:, :8].astype(np.float32))
        future.append(xy[:, 8:].astype(np.float32))
    return SceneSet(pack_scenes(past, future, INFO), "synthetic")


# A model small enough to train for a few steps in a test (also used as CLI overrides).
TINY_OVERRIDES = [
    "model.d_model=16", "model.heads=2", "model.mlp_dim=32", "model.dropout=0.1",
    "model.codebook_size=8", "model.code_dim=4", "model.rank=2",
    "train.epochs=2", "train.batch_size=8", "train.val_every=1", "train.threads=1",
    "prior.d_model=16", "prior.heads=2", "prior.mlp_dim=32", "prior.layers=1", "prior.steps=10",
    "prior.epochs=2", "prior.batch_size=8", "prior.val_every=1",
]


def tiny_config(*overrides: str) -> Config:
    """The tiny model's config; later overrides win."""
    return Config.load(None, TINY_OVERRIDES + list(overrides))


def split(sset: SceneSet, n_val: int = 8) -> tuple[SceneSet, SceneSet]:
    n = len(sset)
    return sset.subset(np.arange(n - n_val), "fit"), sset.subset(np.arange(n - n_val, n), "val")


def params_of(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def tiny_lrvq(seed: int = 0):
    """A randomly initialised tiny forecaster (VQ-VAE + prior) on INFO's shapes, in eval mode."""
    from lrvq.models.lrvq import LRVQ
    from lrvq.models.vqvae import VQVAE

    torch.manual_seed(seed)
    cfg = tiny_config()
    return LRVQ(VQVAE(cfg.model, INFO.past_len, INFO.future_len, INFO.scale), cfg.prior, 1.0).eval()
