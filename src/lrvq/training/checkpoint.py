"""Training checkpoints: weights plus what resuming needs, in the format of :mod:`lrvq.checkpoints`.

A resumable checkpoint holds the model weights (``model.*``), the optimizer moments
(``optim.*``) and RNG states (``rng.*``). Its metadata carries the config, the training state
(epoch, best score, ...) and the optimizer's hyper-parameters, so weights and state can never
disagree. The same JSON is written beside it (``.json``) for people to read. Every write goes
to a temporary file in the same folder and is moved into place with ``os.replace``, so a crash
(even ``kill -9``) leaves either the old checkpoint or the new one, never a torn file.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lrvq.checkpoints import META_KEY, load_model_weights, read_checkpoint, write_tensors
from lrvq.files import write_json_atomic

__all__ = ["META_KEY", "load_model_weights", "load_optimizer_state", "read_checkpoint", "rng_state",
           "save_checkpoint", "set_rng_state", "write_tensors"]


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
    extra: dict[str, torch.Tensor] | None = None,
) -> None:
    """Write weights (+ optimizer and RNG state when ``optimizer`` is given, + ``extra``
    tensors such as the EMA weights under ``ema.*``) atomically."""
    path = Path(path)
    tensors = {f"model.{k}": v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    tensors.update({k: v.detach().contiguous().cpu() for k, v in (extra or {}).items()})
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
