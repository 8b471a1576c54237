"""One config type shared by every command: YAML files plus ``key=value`` overrides.

A config has five sections (``data``, ``model``, ``train``, ``prior``, ``reducer``) and every field has a
default, so a YAML file only lists what differs. Overrides use dotted keys, e.g.
``lrvq train vqvae --config configs/sdd.yaml train.epochs=5 model.codebook=static``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


def config_path(name: str | Path) -> Path:
    """The YAML file ``--config`` names: an existing file, else a bundled config by name
    (``sdd-fast``; ``sdd-fast.yaml`` and ``configs/sdd-fast.yaml``, its path in a source checkout
    before it moved into the package, name the same). Anything else is a ConfigError listing them."""
    from lrvq.resources import config_file, config_names

    path = Path(name)
    if path.is_dir():
        raise ConfigError(f"config {path} is a directory, expected a YAML file")
    if path.is_file():
        return path
    bundled = config_file(str(name)) if path.parent in (Path("."), Path("configs")) else None
    if bundled is None:
        raise ConfigError(f"config file {path} not found, and it is not the name of a bundled config "
                          f"({', '.join(config_names())})")
    return bundled


class ConfigError(ValueError):
    """A config value, file or override that cannot be used (the message names the key)."""


# ETH/UCY filming locations a run can hold out (data.hold_out; lrvq.data.ethucy.LOCATIONS lists their recordings)
HOLD_OUT_LOCATIONS = ("eth", "hotel", "univ", "zara")


@dataclass
class DataConfig:
    dataset: str = "sdd"  # reader spec: sdd, nba, nba-cle, nfl, ethucy:<scene>, csv:<path>
    data_dir: str | None = None  # None: $LRVQ_DATA, else the package (sdd, ethucy) or the folder search
    val_fraction: float = 0.1  # fraction of training scenes held out for model selection
    split_seed: int = 0
    val_by: str = "scene"  # carve val by whole scenes, or "video" (held-out SDD videos, ETH/UCY recordings, NBA/NFL games, as test)
    hold_out: str = ""  # ETH/UCY: a training location (eth, hotel, univ, zara) left out of train and val; it is then the test split

    def reader_options(self) -> dict:
        """Reader options the data settings imply (only ``hold_out`` so far)."""
        return {"hold_out": self.hold_out} if self.hold_out else {}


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
    cv_frame: bool = False  # future offsets from the constant-velocity extrapolation (deviation from CV) instead of the last position
    speed_frame: float = 0.0  # > 0: a speed-normalised frame, offsets divided by scale * max(v, f) / f (v: scene mean step length)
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
    scale_range: tuple[float, float] = (1.0, 1.0)  # random scene stretch, log-uniform in [low, high]
    # about the scene's centre (speeds and distances scale together; (1, 1): off)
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
    ema_warmup: bool = False  # EMA decay min(ema, (1 + n) / (10 + n)) after n steps: safe for short runs


@dataclass
class PriorConfig:
    steps: int = 100  # Psi
    schedule: str = "linear"  # linear | cosine
    aux_weight: float = 1e-3  # lambda of the auxiliary x0 loss
    adaptive_aux: bool = False  # scale lambda by 2 - (t-1)/Psi, as VQ-Diffusion's (and the authors') code
    # fraction of training scenes whose context (the past) is replaced by a learned null memory, so
    # that the prior also learns p(codes) without context: classifier-free guidance at sampling
    # (LRVQ.guidance, lrvq.load(guidance=)); 0: off, the paper's prior
    context_dropout: float = 0.0
    d_model: int = 64
    heads: int = 8
    mlp_dim: int = 128
    layers: int = 2
    dropout: float = 0.01
    epochs: int = 100
    batch_size: int = 256
    lr: float = 5e-4
    rotation_deg: float = 5.0
    scale_range: tuple[float, float] = (1.0, 1.0)  # as train.scale_range, for stage 2
    val_every: int = 5
    samples: int = 200  # N guesses per agent at evaluation
    k: int = 20  # K predictions kept
    select: str = "kmeans"  # kmeans | kmeans-scene | medoid-scene | uniform | none, or "kmeans,kmeans-scene"
    sample_steps: int | None = None  # reverse steps used at sampling (at most steps; None: steps)
    # the optimiser's lr schedule and weight averaging for stage 2 (as train.schedule, .warmup,
    # .ema for stage 1; "schedule" above is the diffusion's noise schedule)
    lr_schedule: str = "multistep"  # multistep (train.lr_milestones x train.lr_gamma) | cosine
    warmup: float = 0.0  # fraction of optimiser steps with a linear lr warm-up (cosine)
    ema: float = 0.0  # EMA decay of the weights for validation and the best checkpoint (0: off);
    # its time constant 1 / (1 - ema) optimiser steps must be far below the run's steps (the
    # average starts from the initial weights: 0.999 over 870 steps keeps ~40% of them), or
    ema_warmup: bool = False  # ... the warm-up decay min(ema, (1 + n) / (10 + n)) (train.ema_warmup)


@dataclass
class ReducerConfig:
    """Stage 3, the learned N -> K reducer (lrvq.models.reducer; ``lrvq train reducer``)."""

    design: str = "refine"  # refine (k-means centroids + learned residuals) | attend (K queries over the guesses) | context (no guesses)
    scene: bool = True  # also learn the scene-coherent reduction (select learned-scene; not with design context)
    k: int = 20  # K forecasts
    samples: int = 200  # N guesses per agent drawn for training and validation
    min_samples: int = 20  # each training batch reduces a random N' in [min_samples, samples] of them
    d_model: int = 64
    heads: int = 4
    mlp_dim: int = 128
    layers: int = 2
    epochs: int = 30
    batch_size: int = 64  # scenes per batch
    lr: float = 1e-3
    weight_decay: float = 0.01
    relax: float = 0.05  # weight of the mean over all K in the relaxed winner-takes-all loss
    fde_weight: float = 1.0  # each forecast's error: ADE + fde_weight * FDE
    scene_weight: float = 1.0  # weight of the joint (scene-level) loss beside the per-agent one
    max_fit_agents: int = 6000  # guesses are drawn for at most this many training agents (whole scenes, seeded)
    max_val_agents: int = 2000  # ... and validation agents
    val_every: int = 2
    fit_temperature: float = 0.0  # sampling temperature of the training guesses (0: the forecaster's own)
    sample_steps: int = 0  # reverse steps of the guesses drawn for training and validation (0: the forecaster's default)


@dataclass
class Config:
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    prior: PriorConfig = field(default_factory=PriorConfig)
    reducer: ReducerConfig = field(default_factory=ReducerConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "config") -> "Config":
        """A validated config from nested mappings (a YAML file, a checkpoint's metadata)."""
        if d is None:
            d = {}
        if not isinstance(d, dict):
            raise ConfigError(f"{source}: expected a mapping of sections (data, model, train, prior), "
                              f"got {type(d).__name__}")
        cfg = cls()
        for section, values in d.items():
            if values is None:
                continue
            if not isinstance(values, dict):
                raise ConfigError(f"{source}: section {section!r} must be a mapping of key: value, "
                                  f"got {type(values).__name__}")
            for key, value in values.items():
                cfg.set(f"{section}.{key}", value)
        cfg.validate()
        return cfg

    @classmethod
    def load(cls, path: str | Path | None, overrides: list[str] = ()) -> "Config":
        """Read a YAML file (or start from defaults), apply ``key=value`` overrides, validate.

        Every problem is a :class:`ConfigError` naming the file (and YAML line) or the override.
        """
        cfg = cls()
        if path is not None:
            path = config_path(path)
            try:
                data = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)
            except yaml.YAMLError as e:
                raise ConfigError(f"{path}: not valid YAML: {_yaml_problem(e)}") from None
            except UnicodeDecodeError:
                raise ConfigError(f"{path}: not a text (UTF-8) file") from None
            try:
                cfg = cls.from_dict(data, source=str(path))
            except ConfigError as e:
                msg = str(e)
                raise ConfigError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
        for item in overrides:
            if "=" not in item:
                raise ConfigError(f"override {item!r} is not of the form section.key=value")
            key, value = item.split("=", 1)
            try:
                parsed = yaml.safe_load(value)
            except yaml.YAMLError as e:
                raise ConfigError(f"override {item!r}: the value is not valid YAML: {_yaml_problem(e)}") from None
            cfg.set(key.strip(), parsed)
        cfg.validate()
        return cfg

    def set(self, dotted: str, value: Any) -> None:
        """Set ``section.key`` to ``value``, converting to the field's type; unknown keys fail."""
        parts = dotted.split(".")
        if len(parts) != 2:
            raise ConfigError(f"config key {dotted!r} must be section.key")
        section, key = parts
        sections = [f.name for f in dataclasses.fields(self)]
        if section not in sections:
            raise ConfigError(f"unknown config section {section!r} in {dotted!r} (known: {', '.join(sections)})")
        obj = getattr(self, section)
        fields = {f.name: f for f in dataclasses.fields(obj)}
        if key not in fields:
            raise ConfigError(f"unknown config key {dotted!r} (known: {', '.join(fields)})")
        setattr(obj, key, _convert(dotted, fields[key].type, value))

    def validate(self) -> "Config":
        """Check every field's type and range (see ``RANGES``); the first problem names its key."""
        for section in dataclasses.fields(self):
            obj = getattr(self, section.name)
            for f in dataclasses.fields(obj):
                dotted = f"{section.name}.{f.name}"
                value = _convert(dotted, f.type, getattr(obj, f.name))
                check = RANGES.get(dotted)
                if check is not None and value is not None:
                    ok, wanted = check
                    items = value if isinstance(value, tuple) else (value,)
                    if not all(ok(v) for v in items):
                        raise ConfigError(f"config key {dotted} must be {wanted}, got {value!r}")
        if self.model.d_model % self.model.heads:
            raise ConfigError(f"config key model.d_model ({self.model.d_model}) must be a multiple of "
                              f"model.heads ({self.model.heads})")
        if self.prior.d_model % self.prior.heads:
            raise ConfigError(f"config key prior.d_model ({self.prior.d_model}) must be a multiple of "
                              f"prior.heads ({self.prior.heads})")
        if len(self.train.betas) != 2:
            raise ConfigError(f"config key train.betas must be two numbers, got {self.train.betas!r}")
        for key, rng in (("train.scale_range", self.train.scale_range), ("prior.scale_range", self.prior.scale_range)):
            if len(rng) != 2 or rng[0] > rng[1]:
                raise ConfigError(f"config key {key} must be two numbers [low, high] with low <= high, got {rng!r}")
        r = self.reducer
        if r.d_model % r.heads:
            raise ConfigError(f"config key reducer.d_model ({r.d_model}) must be a multiple of reducer.heads ({r.heads})")
        if not r.min_samples <= r.samples or r.k > r.min_samples:
            raise ConfigError(f"config keys reducer.k <= reducer.min_samples <= reducer.samples must hold, got "
                              f"{r.k}, {r.min_samples}, {r.samples}")
        if r.scene and r.design == "context":
            raise ConfigError("config key reducer.scene=true needs the guesses (the joint reduction refines the scene "
                              "k-means centroids of the guesses), but reducer.design=context sees none; set reducer.scene=false")
        if self.prior.sample_steps is not None and self.prior.sample_steps > self.prior.steps:
            raise ConfigError(f"config key prior.sample_steps ({self.prior.sample_steps}) must be <= prior.steps "
                              f"({self.prior.steps}), the diffusion's steps")
        if self.prior.select != "none" and self.prior.k > self.prior.samples:
            raise ConfigError(f"config key prior.k ({self.prior.k}) must be <= prior.samples "
                              f"({self.prior.samples}) unless prior.select is none")
        return self

    def save(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml's safe loader, refusing a key given twice in one mapping (yaml keeps the last one
    silently, so a repeated section would replace the first)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (a key may appear once in a mapping)", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def _yaml_problem(e: Exception) -> str:
    mark = getattr(e, "problem_mark", None)
    problem = getattr(e, "problem", None) or str(e).splitlines()[0]
    return f"line {mark.line + 1}, column {mark.column + 1}: {problem}" if mark is not None else str(problem)


_NUMBER = (int, float)


def _convert(dotted: str, annotation: Any, value: Any) -> Any:
    """``value`` as the field's declared type, or a ConfigError naming ``dotted``.

    Strict where YAML is loose: ``true`` is not an epoch count and ``"5"`` is not an integer;
    an int (or a string like ``5e-4``, which YAML 1.1 does not read as a number) is accepted
    for a float field, a list for a tuple field.
    """
    text = str(annotation).replace(" ", "")
    optional = "None" in text.split("|")
    base = text.split("|")[0] if text.split("|")[0] != "None" else text.split("|")[-1]
    if value is None:
        if optional:
            return None
        raise ConfigError(f"config key {dotted} must be set (got null)")

    def bad(expected: str) -> ConfigError:
        return ConfigError(f"config key {dotted} expects {expected}, got {value!r} ({type(value).__name__})")

    if base == "bool":
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if base == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
                return int(value)
            raise bad("an integer")
        return value
    if base == "float":
        if isinstance(value, str):  # YAML 1.1 reads 5e-4 (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                raise bad("a number") from None
        if isinstance(value, bool) or not isinstance(value, _NUMBER):
            raise bad("a number")
        if not math.isfinite(value):
            raise bad("a finite number")
        return float(value)
    if base == "str":
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if base.startswith("tuple["):
        if not isinstance(value, (list, tuple)):
            raise bad("a list of numbers")
        if any(isinstance(v, bool) or not isinstance(v, _NUMBER) for v in value):
            raise bad("a list of numbers")
        return tuple(float(v) for v in value) if "float" in base else tuple(value)
    return value  # a type this checker does not know: accepted as given


def _at_least(low: float) -> tuple:
    return (lambda v: v >= low, f">= {low:g}")


def _between(low: float, high: float) -> tuple:
    """A size-like option: at least ``low`` and at most ``high``, so that no config (a file, an
    override, a checkpoint's metadata) can make lrvq allocate without bound."""
    return (lambda v: low <= v <= high, f">= {low:g} and <= {high:g}")


_WIDTH = _between(1, 4096)  # d_model, mlp_dim: the shipped models use 64-256
_DEPTH = _between(1, 64)  # layers, heads
_POSITIVE = (lambda v: v > 0, "> 0")
_FRACTION = (lambda v: 0 <= v < 1, "in [0, 1)")
_LR = (lambda v: 0 < v <= 1, "in (0, 1] (an AdamW learning rate above 1 diverges)")
_SEED = (lambda v: 0 <= v < 2**32, "an integer in [0, 2^32)")


def _one_of(*names: str) -> tuple:
    return (lambda v: v in names, "one of " + ", ".join(names))


# the selection methods of lrvq.sampling.SCENE_COHERENT (kept here as names: config stays torch-free)
_SELECT_NAMES = ("kmeans", "kmeans-scene", "medoid-scene", "uniform", "learned", "learned-scene", "none")


def _valid_selects(v: str) -> bool:
    names = [n.strip() for n in v.split(",")]
    return bool(names) and all(n in _SELECT_NAMES for n in names) and ("none" not in names or len(names) == 1)


_SELECTS = (_valid_selects, "one of " + ", ".join(_SELECT_NAMES) + ", or a comma list of them without none "
            "(several selections of one draw)")


# Allowed values of every numeric (and enumerated) setting, checked when a config is built.
# A new field gets its type checked from its annotation; add a line here for its range.
RANGES: dict[str, tuple] = {
    "data.val_fraction": _FRACTION,
    "data.split_seed": _SEED, "data.val_by": _one_of("scene", "video"),
    "data.hold_out": _one_of("", *HOLD_OUT_LOCATIONS),
    "data.dataset": (lambda v: bool(v.strip()), "a dataset spec"),
    "model.d_model": _WIDTH, "model.heads": _DEPTH, "model.mlp_dim": _WIDTH,
    "model.dropout": _FRACTION, "model.layers": _DEPTH,
    "model.codebook": _one_of("static", "full_rank", "low_rank"),
    "model.codebook_size": _between(2, 65536), "model.code_dim": _WIDTH, "model.rank": _WIDTH,
    "model.beta": _at_least(0), "model.scale": _POSITIVE, "model.speed_frame": _at_least(0),
    "model.lambda_ramp": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "model.lambda_hold": (lambda v: 0 <= v <= 1, "in [0, 1]"), "model.vq_warmup": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "model.recon_loss": _one_of("mse", "l2"), "model.codebook_init": _one_of("random", "kmeans"),
    "train.schedule": _one_of("multistep", "cosine"), "train.warmup": _FRACTION,
    "train.min_lr": (lambda v: 0 <= v <= 1, "in [0, 1]"), "train.ema": _FRACTION,
    "train.epochs": _between(1, 10**6), "train.batch_size": _between(1, 10**6), "train.lr": _LR,
    "train.betas": _FRACTION, "train.weight_decay": _at_least(0),
    "train.lr_milestones": (lambda v: 0 <= v <= 1, "fractions in [0, 1]"), "train.lr_gamma": _POSITIVE,
    "train.rotation_deg": (lambda v: 0 <= v <= 360, "in [0, 360]"), "train.scale_range": _POSITIVE, "train.val_every": _between(1, 10**6),
    "train.seed": _SEED, "train.threads": _between(1, 1024), "train.grad_clip": _at_least(0),
    "train.device": (lambda v: v == "cpu" or v == "mps" or v == "cuda" or
                     (v.startswith("cuda:") and v[5:].isdigit()), "cpu, cuda, cuda:N or mps"),
    "train.out_dir": (lambda v: bool(v.strip()), "a folder path"),
    "prior.steps": (lambda v: 1 <= v <= 10000, "in [1, 10000]"), "prior.schedule": _one_of("linear", "cosine"),
    "prior.aux_weight": _at_least(0), "prior.context_dropout": _FRACTION, "prior.d_model": _WIDTH, "prior.heads": _DEPTH,
    "prior.mlp_dim": _WIDTH, "prior.layers": _DEPTH, "prior.dropout": _FRACTION,
    "prior.epochs": _between(1, 10**6), "prior.batch_size": _between(1, 10**6), "prior.lr": _LR,
    "prior.rotation_deg": (lambda v: 0 <= v <= 360, "in [0, 360]"), "prior.scale_range": _POSITIVE, "prior.val_every": _between(1, 10**6),
    "prior.samples": _between(1, 10000), "prior.k": _between(1, 1000), "prior.select": _SELECTS,
    "prior.sample_steps": _between(1, 10000), "prior.lr_schedule": _one_of("multistep", "cosine"),
    "prior.warmup": _FRACTION, "prior.ema": _FRACTION,
    "reducer.design": _one_of("refine", "attend", "context"), "reducer.k": _between(1, 1000),
    "reducer.samples": _between(1, 10000), "reducer.min_samples": _between(1, 10000), "reducer.d_model": _WIDTH,
    "reducer.heads": _DEPTH, "reducer.mlp_dim": _WIDTH, "reducer.layers": _DEPTH,
    "reducer.epochs": _between(1, 10**6), "reducer.batch_size": _between(1, 10**6), "reducer.lr": _POSITIVE,
    "reducer.weight_decay": _at_least(0), "reducer.relax": _FRACTION, "reducer.fde_weight": _at_least(0),
    "reducer.scene_weight": _at_least(0), "reducer.max_fit_agents": _between(1, 10**8),
    "reducer.max_val_agents": _between(1, 10**8), "reducer.val_every": _between(1, 10**6), "reducer.fit_temperature": _at_least(0),
    "reducer.sample_steps": _between(0, 10000),
}


def check_device(device: str, key: str = "train.device") -> str:
    """``device`` if this machine has it; a clear error (naming ``key``) instead of a torch crash."""
    import torch

    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(f"{key}={device}, but this machine has no CUDA device (torch "
                              f"{torch.__version__}); use cpu")
        index = int(device[5:]) if device[5:].isdigit() else 0
        if index >= torch.cuda.device_count():
            raise ConfigError(f"{key}={device}, but this machine has {torch.cuda.device_count()} CUDA device(s)")
    elif device == "mps" and not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
        raise ConfigError(f"{key}=mps, but MPS is not available on this machine; use cpu")
    elif device not in ("cpu", "mps") and not device.startswith("cuda"):
        raise ConfigError(f"{key}={device!r} is not a device (cpu, cuda, cuda:N or mps)")
    return device
