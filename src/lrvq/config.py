"""One config type shared by every command: YAML files plus ``key=value`` overrides.

A config has four sections (``data``, ``model``, ``train``, ``prior``) and every field has a
default, so a YAML file only lists what differs. Overrides use dotted keys, e.g.
``lrvq train vqvae --config configs/sdd.yaml train.epochs=5 model.codebook=static``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


@dataclass
class DataConfig:
    dataset: str = "sdd"  # reader spec: sdd, nba, nba-cle, nfl, ethucy:<scene>, csv:<path>
    data_dir: str | None = None  # None: $LRVQ_DATA or ../shared/data
    val_fraction: float = 0.1  # fraction of training scenes held out for model selection
    split_seed: int = 0


@dataclass
class ModelConfig:
    d_model: int = 64
    heads: int = 8
    mlp_dim: int = 128
    dropout: float = 0.01
    layers: int = 1  # social-temporal blocks per network
    codebook: str = "low_rank"  # static | full_rank | low_rank
    static_l2: bool = True  # static codebook rows l2-normalised (the paper's baseline); false: raw
    codebook_size: int = 16  # C
    code_dim: int = 8  # D_r
    rank: int = 8  # r of the low-rank instance codebook
    beta: float = 0.25  # commitment weight
    scale: float | None = None  # coordinate scale; None: the dataset's default
    lambda_ramp: float = 0.5  # fraction of training over which lambda_xi ramps 0 -> 1 (cosine)
    lambda_hold: float = 0.0  # fraction of training with lambda_xi = 0 before the ramp starts
    decoder_context: bool = True  # decoder cross-attends to the past (the paper's G(z_q, Z_q) does not)
    recon_loss: str = "mse"  # mse (squared error per coordinate) | l2 (mean Euclidean error, the authors')
    vq_warmup: float = 0.0  # fraction of training over which the VQ-loss weight ramps 0 -> 1 (linear)
    codebook_init: str = "random"  # random | kmeans (k-means on the first batch's latents)
    reseed_dead: bool = False  # each epoch, codewords no agent chose are moved onto random latents


@dataclass
class TrainConfig:
    epochs: int = 100
    batch_size: int = 256  # scenes per batch
    lr: float = 5e-4
    betas: tuple[float, float] = (0.5, 0.9)
    weight_decay: float = 0.01
    lr_milestones: tuple[float, ...] = (0.5, 0.75, 0.9)  # fractions of training
    lr_gamma: float = 0.6
    rotation_deg: float = 180.0  # random scene rotation in [0, rotation_deg]
    val_every: int = 5  # epochs between validations
    seed: int = 0
    threads: int = 2
    device: str = "cpu"
    out_dir: str = "runs/default"
    grad_clip: float = 1.0
    schedule: str = "multistep"  # multistep (per epoch, lr_milestones x lr_gamma) | cosine (per step)
    warmup: float = 0.0  # fraction of optimiser steps with a linear lr warm-up (cosine schedule)
    min_lr: float = 0.01  # cosine schedule: final lr as a fraction of lr
    ema: float = 0.0  # decay of an exponential moving average of the weights used for validation
    # and the best checkpoint (0: off; e.g. 0.999)


@dataclass
class PriorConfig:
    steps: int = 100  # Psi
    schedule: str = "linear"  # linear | cosine
    aux_weight: float = 1e-3  # lambda of the auxiliary x0 loss
    adaptive_aux: bool = False  # scale lambda by 2 - (t-1)/Psi, as VQ-Diffusion's (and the authors') code
    d_model: int = 64
    heads: int = 8
    mlp_dim: int = 128
    layers: int = 2
    dropout: float = 0.01
    epochs: int = 100
    batch_size: int = 256
    lr: float = 5e-4
    rotation_deg: float = 5.0
    val_every: int = 5
    samples: int = 200  # N guesses per agent at evaluation
    k: int = 20  # K predictions kept
    select: str = "kmeans"  # kmeans | uniform | none
    sample_steps: int = 100  # reverse steps used at sampling (<= steps)


@dataclass
class Config:
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    prior: PriorConfig = field(default_factory=PriorConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Config":
        cfg = cls()
        for section, values in (d or {}).items():
            for key, value in (values or {}).items():
                cfg.set(f"{section}.{key}", value)
        return cfg

    @classmethod
    def load(cls, path: str | Path | None, overrides: list[str] = ()) -> "Config":
        """Read a YAML file (or start from defaults) and apply ``key=value`` overrides."""
        cfg = cls()
        if path is not None:
            text = Path(path).read_text()
            try:
                cfg = cls.from_dict(yaml.safe_load(text) or {})
            except (KeyError, ValueError, TypeError) as e:
                raise ValueError(f"{path}: {e}") from None
        for item in overrides:
            if "=" not in item:
                raise ValueError(f"override {item!r} is not of the form section.key=value")
            key, value = item.split("=", 1)
            cfg.set(key, yaml.safe_load(value))
        return cfg

    def set(self, dotted: str, value: Any) -> None:
        """Set ``section.key`` to ``value``, converting to the field's type; unknown keys fail."""
        parts = dotted.split(".")
        if len(parts) != 2:
            raise KeyError(f"config key {dotted!r} must be section.key")
        section, key = parts
        if section not in {f.name for f in dataclasses.fields(self)}:
            raise KeyError(f"unknown config section {section!r}")
        obj = getattr(self, section)
        fields = {f.name: f for f in dataclasses.fields(obj)}
        if key not in fields:
            raise KeyError(f"unknown config key {dotted!r} (known: {', '.join(fields)})")
        current = getattr(obj, key)
        if isinstance(current, tuple) and isinstance(value, (list, tuple)):
            value = tuple(value)
        elif isinstance(current, bool):
            value = bool(value)
        elif isinstance(current, float) and isinstance(value, int):
            value = float(value)
        elif current is not None and value is not None and not isinstance(value, type(current)):
            raise ValueError(f"config key {dotted!r} expects {type(current).__name__}, got {value!r}")
        setattr(obj, key, value)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))
