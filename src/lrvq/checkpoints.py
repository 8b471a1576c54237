"""Checkpoint files, read and written without unpickling, and the models they hold.

A checkpoint is ONE ``.safetensors`` file: model weights under ``model.*`` (and, for a
resumable training checkpoint, optimizer moments ``optim.*`` and RNG states ``rng.*``, written
by :mod:`lrvq.training.checkpoint`). Its metadata carries a JSON document (under
``META_KEY``) with the stage, the config and the dataset facts, so weights and settings can
never disagree. :func:`write_tensors` is the one writer of the format (training and
``lrvq export`` both use it); :func:`read_checkpoint` the one reader.

This module is what inference needs: :func:`load_forecaster` and :func:`load_vqvae` build the
trained networks from a file without importing anything from :mod:`lrvq.training`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from lrvq.config import Config
from lrvq.data.batch import DatasetInfo
from lrvq.files import atomic_write
from lrvq.models.lrvq import LRVQ
from lrvq.models.vqvae import VQVAE

META_KEY = "lrvq"


def write_tensors(path: str | Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    """The checkpoint format itself: safetensors with the metadata as JSON under ``META_KEY``,
    written atomically (used by training and by ``lrvq export``)."""
    atomic_write(Path(path), lambda tmp: save_file(tensors, tmp, metadata={META_KEY: json.dumps(meta)}))


def read_checkpoint(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """All tensors and the metadata of a checkpoint; a missing or foreign file is a clear error."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        with safe_open(str(path), framework="pt") as f:
            text = (f.metadata() or {}).get(META_KEY)
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as e:  # safetensors raises its own error types
        raise ValueError(f"{path}: not a readable safetensors checkpoint ({e})") from None
    if text is None:
        raise ValueError(f"{path}: safetensors file without lrvq metadata")
    return tensors, json.loads(text)


def load_model_weights(model: torch.nn.Module, tensors: dict[str, torch.Tensor]) -> None:
    state = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    model.load_state_dict(state)


def info_from_dict(d: dict[str, Any]) -> DatasetInfo:
    """The dataset facts stored in a checkpoint's metadata, as a DatasetInfo."""
    d = dict(d)
    d["horizons"] = tuple(d["horizons"])
    return DatasetInfo(**d)


def read_stage(path: str | Path, stage: str) -> tuple[dict, dict[str, Any], Config, VQVAE]:
    """Tensors, metadata and config of a checkpoint of ``stage``, with a fresh VQ-VAE of its
    architecture (the weights are loaded by the caller, into whatever holds the VQ-VAE)."""
    tensors, meta = read_checkpoint(path)
    if meta.get("stage") != stage:
        label = {"vqvae": "stage-1 (vqvae)", "prior": "stage-2 (prior)"}[stage]
        raise ValueError(f"{path}: not a {label} checkpoint (stage={meta.get('stage')!r})")
    cfg = Config.from_dict(meta["config"])
    info = info_from_dict(meta["info"])
    return tensors, meta, cfg, VQVAE(cfg.model, info.past_len, info.future_len, cfg.model.scale or info.scale)


def load_vqvae(path: str | Path, device: str = "cpu") -> tuple[VQVAE, dict[str, Any]]:
    """A trained VQ-VAE from a stage-1 checkpoint, in eval mode, and its metadata."""
    tensors, meta, _, model = read_stage(path, "vqvae")
    load_model_weights(model, tensors)
    return model.to(device).eval(), meta


def load_forecaster(path: str | Path, device: str = "cpu") -> tuple[LRVQ, dict[str, Any]]:
    """A trained forecaster (VQ-VAE + prior) from a stage-2 checkpoint, in eval mode."""
    tensors, meta, cfg, vqvae = read_stage(path, "prior")
    model = LRVQ(vqvae, cfg.prior, meta["lambda_xi"])
    load_model_weights(model, tensors)
    return model.to(device).eval(), meta
