"""Checkpoints that never unpickle: safetensors for tensors, JSON for everything else.

A checkpoint is ONE ``.safetensors`` file holding the model weights (``model.*``), and for a
resumable checkpoint also the optimizer moments (``optim.*``) and RNG states (``rng.*``). Its
metadata carries a JSON document with the config, the training state (epoch, best score, ...)
and the optimizer's hyper-parameters, so weights and state can never disagree. The same JSON
is written beside it (``.json``) for people to read. Every write goes to a temporary file in
the same folder and is moved into place with ``os.replace``, so a crash (even ``kill -9``)
leaves either the old checkpoint or the new one, never a torn file.
"""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from lrvq.files import atomic_write, write_json_atomic

META_KEY = "lrvq"


def rng_state() -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Global RNG states as tensors (for safetensors) and plain values (for JSON)."""
    np_name, np_keys, np_pos, np_has_gauss, np_gauss = np.random.get_state()
    tensors = {
        "rng.torch": torch.get_rng_state(),
        "rng.numpy": torch.from_numpy(np.asarray(np_keys, dtype=np.int64)),
    }
    plain = {
        "numpy": [np_name, int(np_pos), int(np_has_gauss), float(np_gauss)],
        "python": [list(x) if isinstance(x, tuple) else x for x in random.getstate()],
    }
    return tensors, plain


def set_rng_state(tensors: dict[str, torch.Tensor], plain: dict[str, Any]) -> None:
    torch.set_rng_state(tensors["rng.torch"])
    name, pos, has_gauss, gauss = plain["numpy"]
    np.random.set_state((name, tensors["rng.numpy"].numpy().astype(np.uint32), pos, has_gauss, gauss))
    version, internal, gauss_next = plain["python"]
    random.setstate((version, tuple(internal), gauss_next))


def save_checkpoint(
    path: str | Path,
    model: torch.nn.Module,
    meta: dict[str, Any],
    optimizer: torch.optim.Optimizer | None = None,
) -> None:
    """Write weights (+ optimizer and RNG state when ``optimizer`` is given) atomically."""
    path = Path(path)
    tensors = {f"model.{k}": v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    meta = dict(meta)
    if optimizer is not None:
        sd = optimizer.state_dict()
        for pid, state in sd["state"].items():
            for name, value in state.items():
                tensors[f"optim.{pid}.{name}"] = torch.as_tensor(value).contiguous().cpu()
        meta["optimizer"] = {"param_groups": sd["param_groups"]}
        rng_tensors, rng_plain = rng_state()
        tensors.update(rng_tensors)
        meta["rng"] = rng_plain
    write_tensors(path, tensors, meta)
    write_json_atomic(path.with_suffix(".json"), {k: v for k, v in meta.items() if k != "rng"})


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


def load_optimizer_state(
    optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict[str, Any]
) -> None:
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in tensors.items():
        if key.startswith("optim."):
            _, pid, name = key.split(".", 2)
            state.setdefault(int(pid), {})[name] = value
    groups = meta["optimizer"]["param_groups"]
    for g in groups:
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
    optimizer.load_state_dict({"state": state, "param_groups": groups})
