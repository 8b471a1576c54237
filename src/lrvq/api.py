"""The Python API: load a trained forecaster, forecast scenes or plain arrays, score them.

    import lrvq
    f = lrvq.load("sdd")                                   # shipped name, .safetensors or run folder
    scenes = lrvq.load_dataset("sdd", "test").subset(range(10))
    forecast = f.predict(scenes, k=20)                     # Forecast: positions (B, A, K, T, 2)
    print(lrvq.evaluate(f, scenes).table())                # Results: per-agent and joint ADE/FDE

Everything here is typed and takes plain values; the ``lrvq`` command is a thin
shell over these calls. Loading imports nothing from :mod:`lrvq.training`. See docs/API.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from lrvq import checks
from lrvq import (
    data as lrvq_data,  # looked up at call time (tests stand in for load_dataset)
)
from lrvq.checkpoints import (
    check_dataset,
    dataset_family,
    info_from_dict,
    load_forecaster,
    resolve_checkpoint,
    validated_sampling,
)
from lrvq.data.batch import DatasetInfo, SceneBatch, SceneSet
from lrvq.evaluation import model_report
from lrvq.evaluation.baselines import BASELINES, get_baseline
from lrvq.evaluation.report import (
    evaluate_modes,
    evaluate_predictor,
    format_flat,
    format_table,
    read_json,
    write_json,
)
from lrvq.models.lrvq import LRVQ, ForecastPredictor
from lrvq.resources import is_shipped
from lrvq.rng import SceneRNG
from lrvq.sampling import is_scene_coherent, parse_selects

__all__ = ["Forecast", "Forecaster", "Results", "evaluate", "evaluate_selections", "load", "load_dataset", "plot"]


@dataclass(frozen=True)
class Forecast:
    """K forecasts for every real agent of B scenes, as NumPy arrays in the data's own unit.

    positions: (B, A, K, T, 2) absolute positions, NaN in padding slots (``~mask``)
    mask:      (B, A) bool, True for the real agents
    coherent:  True when sample k of every agent of a scene comes from one joint draw of the
               scene (so joint, scene-level metrics mean something); decided by ``select``
    unit:      "px" or "m"; step_seconds: time between two future steps
    select:    how N guesses were reduced to K ("kmeans", "kmeans-scene", "medoid-scene",
               "uniform", "none"; :data:`lrvq.sampling.SCENE_COHERENT` says which are coherent)
    past:      (B, A, Tp, 2) the observed positions forecast from (for :meth:`plot`)
    future:    (B, A, T, 2) the true futures when the input had them (a SceneSet or SceneBatch), else None
    dataset:   the name of the data the model was trained on ("sdd": image pixels, y pointing down)
    """

    positions: np.ndarray
    mask: np.ndarray
    coherent: bool
    unit: str
    step_seconds: float
    select: str
    past: np.ndarray | None = None
    future: np.ndarray | None = None
    dataset: str = ""

    @property
    def num_scenes(self) -> int:
        return self.positions.shape[0]

    @property
    def k(self) -> int:
        return self.positions.shape[2]

    @property
    def future_len(self) -> int:
        return self.positions.shape[3]

    def scene(self, index: int) -> np.ndarray:
        """(A_i, K, T, 2): the forecasts of scene ``index``'s real agents, padding dropped."""
        return self.positions[index][self.mask[index]]

    def plot(self, scene: int = 0, path: str | Path | None = None, *, agent: int | None = None,
             modes: bool = False, gif: bool = False, title: str = ""):
        """Draw scene ``scene``: each agent's past, its K forecasts and (when known) its true future,
        framed on the agents, with axis labels in :attr:`unit`, a legend and a scale bar
        (:mod:`lrvq.evaluation.plots`). ``agent``: zoom on that agent (its number on the plot,
        0..A-1). ``modes``: the K joint scene forecasts as small multiples (scene-coherent
        selections only). ``gif``: an animation of past then future (needs ``path``).

        Returns the matplotlib Figure, or with ``path`` the file written (PNG, or GIF)."""
        from lrvq.evaluation import plots

        if self.past is None:
            raise ValueError("this Forecast holds no pasts to draw (make it with Forecaster.predict)")
        if not 0 <= scene < self.num_scenes:
            raise ValueError(f"scene {scene} is outside 0..{self.num_scenes - 1}")
        if modes and not self.coherent:
            raise ValueError(f"modes are joint scene forecasts: select={self.select!r} is not scene-coherent")
        future = None if self.future is None else self.future[scene]
        args = (self.past[scene], future, np.nan_to_num(self.positions[scene]), self.mask[scene], self.dataset)
        if gif:
            if path is None:
                raise ValueError("gif=True writes a file: give path")
            return plots.animate_scene(*args, path, title, unit=self.unit, agent=agent)
        if modes:
            fig = plots.modes_figure(*args, unit=self.unit, title=title)
        else:
            fig = plots.scene_figure(*args, unit=self.unit, title=title, agent=agent)
        return fig if path is None else plots.save_figure(fig, path)


class Forecaster:
    """A trained LRVQ forecaster (VQ-VAE + code prior) ready to predict; made by :func:`load`.

    ``model`` is the torch module (:class:`lrvq.models.lrvq.LRVQ`), ``meta`` the checkpoint's
    metadata, ``source`` the name or path it was loaded from (recorded in results files),
    ``info`` the facts of the data it was trained on (unit, step, past and future lengths).
    """

    def __init__(self, model: LRVQ, meta: dict[str, Any], source: str):
        self.model, self.meta, self.source = model, meta, source
        self.info: DatasetInfo = info_from_dict(meta["info"])
        self.dataset: str = meta["config"]["data"]["dataset"]  # the load_dataset spec it was trained on
        # what predict / evaluate use when not told: the learned reducer for a checkpoint that has
        # one, k-means otherwise; lrvq.load sets a shipped model's validated choice
        self.default_select: str = "learned" if model.reducer is not None else "kmeans"
        self.default_samples: int = 200

    def __repr__(self) -> str:
        return (f"Forecaster({self.source!r}: {self.dataset}, {self.past_len} past -> {self.future_len} "
                f"future steps of {self.info.step_seconds} s, {self.unit})")

    @property
    def past_len(self) -> int:
        return self.info.past_len

    @property
    def future_len(self) -> int:
        return self.info.future_len

    @property
    def unit(self) -> str:
        return self.info.unit

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def to(self, device: str | torch.device) -> "Forecaster":
        self.model.to(device)
        return self

    def predictor(self, samples: int | None = None, select: str | None = None,
                  steps: int | None = None) -> ForecastPredictor:
        """The adapter :func:`evaluate` scores (same interface as the baselines); ``None``: the
        model's defaults (``default_samples``, ``default_select``)."""
        samples, select = self.sampler_defaults(samples, select)
        is_scene_coherent(select)  # an unknown mode fails here, before any sampling
        return ForecastPredictor(self.model, samples, select, steps)

    def sampler_defaults(self, samples: int | None, select: str | None, k: int | None = None) -> tuple[int, str]:
        """``samples`` and ``select``, each None replaced by the model's default. A default learned
        reducer that makes another number of forecasts than ``k`` (design attend or context: K
        fixed in training) gives way to k-means, with a warning; asked for by name, it is an error."""
        if select is None:
            select = self.default_select
            red = self.model.reducer
            if select == "learned" and k is not None and red is not None and not red.uses_centroids and k != red.k:

                checks.warn(f"{self.source}: its learned reducer makes K={red.k} forecasts, not k={k}: "
                              "reducing by kmeans (the paper's) instead")
                select = "kmeans"
        return (self.default_samples if samples is None else samples), select

    @torch.no_grad()
    def predict(
        self,
        scenes: SceneSet | SceneBatch | np.ndarray | Sequence[np.ndarray],
        k: int = 20,
        samples: int | None = None,
        select: str | None = None,
        steps: int | None = None,
        seed: int = 0,
        *,
        mask: np.ndarray | None = None,
        batch_size: int = 64,
    ) -> Forecast:
        """K forecasts per agent: ``samples`` guesses reduced to ``k`` by ``select`` (``None``: the
        model's defaults, ``default_samples`` and ``default_select``: for a shipped model the ones
        chosen on its validation split).

        ``scenes``: a SceneSet or SceneBatch; a list of per-scene pasts (A_i, Tp, 2); a padded
        array (B, A, Tp, 2) with ``mask`` (B, A) (default: the agents whose past is all
        finite, so NaN padding works); or one scene (A, Tp, 2). Positions are absolute, in the
        model's unit (``self.unit``), Tp = ``self.past_len``. ``select="none"`` draws N = K
        samples (``samples`` is then unused). ``steps``: reverse diffusion steps (default: the
        checkpoint's). Each scene draws from its own generator, seeded from ``seed`` and the
        scene's key (its ``scene_ids`` entry for a SceneSet/SceneBatch, as :func:`evaluate`
        does; its position for arrays), so a scene's forecasts do not depend on ``batch_size``
        or on the other scenes given.
        """
        samples, select = self.sampler_defaults(samples, select, k)
        coherent = is_scene_coherent(select)
        k, samples, steps, seed, batch_size = checks.sampling(k, samples, steps, seed, batch_size)
        past, agent_mask = self._pasts(scenes, mask)
        self.model.check_memory(agent_mask, k if select == "none" else samples)
        drawn_past = torch.where(agent_mask[..., None, None], past.double(), float("nan")).numpy()
        device = self.device
        B, A = agent_mask.shape
        batch = scenes.scenes if isinstance(scenes, SceneSet) else scenes
        keys = batch.scene_ids.tolist() if isinstance(batch, SceneBatch) else list(range(B))
        generator = SceneRNG.from_keys(seed, keys, device)
        # arrays arrive in float64: re-centre each scene on its first agent's last position
        # before the float32 cast (UTM-like 5e6 m would otherwise be quantised to 0.5 m)
        origin = torch.zeros(B, 2, dtype=torch.float64)
        if past.dtype == torch.float64:
            first = agent_mask.int().argmax(1)
            origin = torch.where(agent_mask.any(1)[:, None], past[torch.arange(B), first, -1], 0.0)
            past = torch.where(agent_mask[..., None, None], past - origin[:, None, None], 0.0)
        past = past.float()
        out = torch.full((B, A, k, self.future_len, 2), float("nan"), dtype=torch.float64)
        for start in range(0, B, batch_size):
            sl = slice(start, start + batch_size)
            m = agent_mask[sl].to(device)
            gen = generator.subset(range(start, min(start + batch_size, B)))
            pred = self.model.forecast(past[sl].to(device), m, k, samples, select, steps, gen).cpu()
            out[sl] = torch.where(m.cpu()[..., None, None, None], pred.double() + origin[sl, None, None, None], out[sl])
        future = None
        if isinstance(batch, SceneBatch):
            future = torch.where(batch.agent_mask[..., None, None], batch.future.double(), float("nan")).numpy()
        return Forecast(out.numpy(), agent_mask.numpy(), coherent, self.unit, self.info.step_seconds, select,
                        drawn_past, future, self.info.name)

    def _pasts(self, scenes, mask) -> tuple[torch.Tensor, torch.Tensor]:
        """``(past (B, A, Tp, 2), mask (B, A) bool)`` from any accepted input, checked: float64
        for arrays (re-centred by ``predict`` before the float32 cast), float32 for scenes."""
        if isinstance(scenes, SceneSet):
            scenes = scenes.scenes
        if isinstance(scenes, SceneBatch):
            if mask is not None:
                raise ValueError("mask is only for plain arrays; a SceneBatch/SceneSet carries its own")
            if scenes.info.unit != self.unit:
                raise ValueError(f"scenes are in {scenes.info.unit!r} ({scenes.info.name}), the model in {self.unit!r}")
            past, agent_mask = scenes.past.float(), scenes.agent_mask.bool()
        elif isinstance(scenes, (list, tuple)):
            if mask is not None:
                raise ValueError("mask is only for a padded (B, A, Tp, 2) array; a list has no padding")
            past, agent_mask = self._pad(scenes)
        else:
            past, agent_mask = self._padded_array(scenes, mask)
        if past.shape[2] != self.past_len:
            raise ValueError(f"pasts have {past.shape[2]} steps; this model needs {self.past_len} "
                             f"(of {self.info.step_seconds} s each)")
        real = past[agent_mask]
        if not torch.isfinite(real).all():
            b, a = agent_mask.nonzero()[(~torch.isfinite(real)).flatten(1).any(1).nonzero()[0, 0]].tolist()
            raise ValueError(f"scene {b}, agent {a}: past has NaN or infinite values")
        return torch.where(agent_mask[..., None, None], past, 0.0), agent_mask

    def _pad(self, pasts: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
        if not len(pasts):
            raise ValueError("no scenes given")
        arrays = []
        for i, p in enumerate(pasts):
            p = np.asarray(p, dtype=np.float64)
            if p.ndim != 3 or p.shape[2] != 2:
                raise ValueError(f"scene {i}: past must be (A, Tp, 2), got shape {p.shape}")
            arrays.append(p)
        counts = np.array([len(p) for p in arrays])
        A, Tp = max(int(counts.max()), 1), arrays[0].shape[1]
        if any(p.shape[1] != Tp for p in arrays):
            raise ValueError(f"scenes have different past lengths: {sorted({p.shape[1] for p in arrays})}")
        past = np.zeros((len(arrays), A, Tp, 2), np.float64)
        for i, p in enumerate(arrays):  # one copy per scene, not per agent
            past[i, : len(p)] = p
        return torch.from_numpy(past), torch.from_numpy(np.arange(A)[None, :] < counts[:, None])

    def _padded_array(self, scenes, mask) -> tuple[torch.Tensor, torch.Tensor]:
        past = np.asarray(scenes, dtype=np.float64)
        if past.ndim == 3:  # one scene
            past = past[None]
            mask = None if mask is None else np.asarray(mask)[None]
        if past.ndim != 4 or past.shape[-1] != 2:
            raise ValueError(f"pasts must be (B, A, Tp, 2) or (A, Tp, 2), got shape {past.shape}")
        if 0 in past.shape[:3]:
            raise ValueError(f"pasts of shape {past.shape} hold no agent or no step; give (B, A, Tp, 2) with "
                             "at least one agent")
        if mask is None:  # padding is an all-NaN past; a real past with a NaN or inf is refused below
            mask = ~np.isnan(past).all(axis=(2, 3))
        mask = np.asarray(mask)
        if mask.shape != past.shape[:2]:
            raise ValueError(f"mask must be (B, A) = {past.shape[:2]}, got shape {mask.shape}")
        return torch.from_numpy(past), torch.from_numpy(mask.astype(bool))


def load_dataset(spec: str, split: str, data_dir: str | None = None, val_fraction: float = 0.1,
                 split_seed: int = 0, val_by: str = "scene", **reader_options: Any) -> SceneSet:
    """One split of a dataset as a SceneSet (:func:`lrvq.data.load_dataset`).

    ``spec``: ``sdd``, ``nfl``, ``nba``, ``nba-cle``, ``ethucy:<scene>`` or ``csv:<path>``;
    ``split``: ``train``, ``val``, ``fit`` (train minus val, cut by ``val_fraction`` and
    ``split_seed``, by whole scenes or, ``val_by="video"``, whole videos or games) or ``test``;
    ``data_dir`` (else ``$LRVQ_DATA``) names a folder to read the dataset from; without one SDD and
    ETH/UCY come from the package, NFL and nba-cle from the folder search (docs/DATASETS.md). ``reader_options`` per
    reader, e.g. ETH/UCY ``hold_out="zara"``: that training location leaves train and val and
    its whole recordings are ``test`` (cross-validation inside the training data).
    """
    return lrvq_data.load_dataset(spec, split, data_dir=data_dir, val_fraction=val_fraction,
                                  split_seed=split_seed, val_by=val_by, **reader_options)


def recorded_sampling(meta: dict[str, Any]) -> dict[str, Any]:
    """The sampler settings a stage-3 (reducer) checkpoint's guesses were drawn with (its ``sampling``
    metadata; a shipped model's at training time), so that loading the run forecasts as it was trained
    and validated; ``{}`` for other checkpoints."""
    if meta.get("stage") != "reducer":
        return {}
    return {k: v for k, v in meta.get("sampling", {}).items() if v is not None}  # speed_cap None: no cap, load's default


def load(name_or_path: str | Path, device: str | torch.device = "cpu",
         temperature: float | None = None, time_weight: float | None = None,
         kmeans_restarts: int | None = None, speed_cap: float | None = None,
         guidance: float | None = None) -> Forecaster:
    """A trained forecaster from a shipped name (``"sdd"``, ``"nfl"``, ...), a ``.safetensors``
    stage-2 checkpoint or a run folder (its ``best.safetensors``), in eval mode on ``device``.

    A shipped model samples with the reverse steps and temperature chosen on its validation
    split (``weights/sample_steps.json``); a reducer run (stage 3) with the settings its guesses were
    drawn with (:func:`recorded_sampling`); any other checkpoint with its config's
    ``prior.sample_steps`` and temperature 1. ``temperature`` (> 0) overrides either: the
    prior's x0 logits are divided by it at every reverse step (below 1: fewer, sharper modes).
    ``time_weight`` (>= 0) overrides the per-agent k-means time weight likewise (validated one, else
    0, the paper's plain k-means; see :func:`lrvq.sampling.select`), and ``kmeans_restarts`` (>= 1)
    the number of per-agent k-means runs of which the lowest-inertia one is kept (validated, else 1).
    ``speed_cap`` (> 0, data units per step) likewise: a scene whose agents' mean observed step
    is longer is forecast shrunk to it and the forecasts stretched back (validated, else none;
    ``math.inf``: none; see :func:`lrvq.models.lrvq.shrink_fast_scenes`). ``guidance`` (>= 0) the
    classifier-free guidance scale g of a prior trained with ``prior.context_dropout > 0`` (validated,
    else 1: the plain conditional prior; see ``LRVQ.guidance``).
    """
    temperature = None if temperature is None else checks.number("temperature", temperature, 0, strict=True)
    time_weight = None if time_weight is None else checks.number("time_weight", time_weight, 0)
    kmeans_restarts = checks.optional_integer("kmeans_restarts", kmeans_restarts, 1, 1000)
    speed_cap = None if speed_cap is None else checks.number("speed_cap", speed_cap, 0, strict=True, inf=True,
                                                             note="inf: no cap")
    guidance = None if guidance is None else checks.number("guidance", guidance, 0)
    path = resolve_checkpoint(str(name_or_path))
    model, meta = load_forecaster(path, str(device))
    chosen = validated_sampling(path)
    shipped = is_shipped(path)
    settings = chosen if shipped else recorded_sampling(meta)
    if "steps" in settings:  # a shipped model's from validation; a reducer run's: its guesses were drawn so
        model.sample_steps = min(settings["steps"], model.diffusion.steps)
    model.sample_temperature = float(temperature if temperature is not None else settings.get("temperature", 1.0))
    model.kmeans_time_weight = float(time_weight if time_weight is not None else settings.get("kmeans_time_weight", 0.0))
    model.kmeans_restarts = int(kmeans_restarts if kmeans_restarts is not None else settings.get("kmeans_restarts", 1))
    cap = float(speed_cap if speed_cap is not None else settings.get("speed_cap", math.inf))
    model.speed_cap = cap if math.isfinite(cap) else None
    g = float(guidance if guidance is not None else settings.get("guidance", 1.0))
    if g != 1.0 and not model.denoiser.has_null_context:
        raise ValueError(f"guidance={g}: {path} has a prior trained without context dropout "
                         "(prior.context_dropout=0), so it cannot be guided; use guidance 1")
    model.guidance = g
    forecaster = Forecaster(model, meta, str(name_or_path))
    if "select" in chosen:
        forecaster.default_select = chosen["select"]
    elif shipped:  # a shipped model uses its reducer by default only where its validation entry says so
        forecaster.default_select = "kmeans"
    if "samples" in chosen:
        forecaster.default_samples = chosen["samples"]
    return forecaster


@dataclass
class Results:
    """Scores of one method on one split (what ``lrvq evaluate`` prints and saves).

    ``horizons`` maps a horizon in seconds (a string, e.g. ``"4.8"``) to per-agent and joint
    minADE/minFDE (``ade``, ``fde``, ``joint_ade``, ``joint_fde``); a stage-1 report has flat
    ``metrics`` instead. ``extra`` holds the protocol, timing, seed and method parameters.
    """

    dataset: str
    split: str
    method: str
    num_scenes: int
    num_agents: int
    unit: str
    k: int | None = None
    horizons: dict[str, dict[str, float]] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    checkpoint: str | None = None

    _ORDER = ("dataset", "split", "method", "k", "num_scenes", "num_agents", "unit", "horizons",
              "metrics", "extra", "checkpoint")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Results":
        unknown = set(d) - set(cls._ORDER)
        if unknown:
            raise ValueError(f"not a results record: unknown fields {sorted(unknown)}")
        return cls(**d)

    @classmethod
    def from_json(cls, path: str | Path) -> "Results":
        return cls.from_dict(read_json(path))

    def to_dict(self) -> dict[str, Any]:
        """The JSON record, fields in a fixed order; empty optional fields left out."""
        out = {}
        for key in self._ORDER:
            value = getattr(self, key)
            if value is None or (key in ("horizons", "metrics", "extra") and not value):
                continue
            out[key] = value
        return out

    def table(self) -> str:
        """A paper-style text table (one column per horizon), or ``key: value`` lines."""
        return format_table(self.to_dict()) if self.horizons else format_flat(self.to_dict())

    @property
    def summary(self) -> str | None:
        """One line on reconstruction and prior accuracy (``evaluate(..., diagnostics=True)``)."""
        return self.extra.get("summary")

    def to_json(self, path: str | Path) -> Path:
        """Write the record to ``path`` atomically (a crash never leaves half a file)."""
        return write_json(self.to_dict(), path)

    def __str__(self) -> str:
        return self.table()


def _check_scenes(model: Forecaster, scenes: SceneSet, allow: bool) -> None:
    """Refuse to score a forecaster on another dataset's scenes (``allow``: a warning instead).

    A known dataset of another family (an SDD model on NBA scenes) is refused even when the shapes
    happen to fit; one's own tracks (``csv:``) and scenes of no known dataset (synthetic scenes)
    only when their unit differs from the model's. The CLI makes the same check (``check_dataset``)
    before loading the data."""
    name = scenes.info.name
    if dataset_family(name) == dataset_family(model.dataset):
        return
    try:
        lrvq_data.dataset_info(name)
    except Exception:  # not a known spec: the model's unit is all there is to check
        if scenes.info.unit == model.unit:
            return
    check_dataset(model.meta, name, model.source, allow=allow, unit=scenes.info.unit,
                  hint="pass allow_other_dataset=True to score it anyway")


def evaluate(
    model: Forecaster | str | Any,
    scenes: SceneSet,
    k: int = 20,
    samples: int | None = None,
    select: str | None = None,
    steps: int | None = None,
    seed: int = 0,
    *,
    batch_size: int | None = None,
    progress: bool = False,
    device: str = "cpu",
    diagnostics: bool = False,
    fit: SceneSet | None = None,
    data_dir: str | None = None,
    dataset: str | None = None,
    extra: dict[str, Any] | None = None,
    resume: str | Path | None = None,
    allow_other_dataset: bool = False,
) -> Results:
    """Score ``model`` on ``scenes``: per-agent and joint minADE/minFDE at every horizon.

    ``model``: a :class:`Forecaster` (``samples`` guesses -> ``k`` by ``select``, by default the
    model's ``default_samples`` and ``default_select``; ``steps``
    reverse steps; ``diagnostics`` adds reconstruction and prior code accuracy on the same
    scenes), a baseline name (``"cv"``: one constant-velocity future, so k is 1;
    ``"cv-sampled"``: k perturbed ones, its noise fitted on ``fit``, by default the ``fit``
    split of ``scenes``' dataset read from ``data_dir``), or any predictor with
    ``predict(batch, k, generator)``. ``batch_size``: scenes per batch (64 for a forecaster, 256
    otherwise; results are reproducible for a given batch size). ``device`` is for baselines (a
    forecaster runs where it was loaded). ``dataset`` labels the results
    (default: the scenes' dataset); ``extra`` is recorded in ``Results.extra``. ``resume``: a
    progress file, saved after every batch; a killed run given the same file continues where it
    stopped, with the numbers of an uninterrupted run (it refuses a file of another evaluation,
    and stays when the run ends: delete it once the results are saved). A forecaster is refused on
    the scenes of another dataset than its own (``allow_other_dataset``: a warning instead).
    """
    if not isinstance(scenes, SceneSet):
        raise TypeError(f"scenes must be a SceneSet (lrvq.load_dataset(...)), got {type(scenes).__name__}")
    if len(scenes) == 0 or scenes.num_agents == 0:
        raise ValueError(f"nothing to evaluate: the {scenes.split} split of {scenes.info.name} has no scenes")
    if isinstance(model, Forecaster):
        samples, select = model.sampler_defaults(samples, select, k)
    else:  # a baseline draws its own K
        samples, select = (200 if samples is None else samples), (select or "kmeans")
    k, samples, steps, seed, batch_size = checks.sampling(k, samples, steps, seed, batch_size)
    extra = dict(extra or {})
    if isinstance(model, Forecaster):
        _check_scenes(model, scenes, allow_other_dataset)
        model.model.check_memory(scenes.scenes.agent_mask, k if select == "none" else samples)
        predictor = model.predictor(samples, select, steps)
        method = f"lrvq {samples}->{k} {select}" if select != "none" else f"lrvq N=K={k}"
        record = evaluate_predictor(
            predictor, scenes, k, dataset=dataset, method=method, batch_size=batch_size or 64, seed=seed,
            device=model.device, progress=progress,
            extra={"checkpoint": model.source, "params": predictor.params(), **extra}, resume=resume,
        )
        if diagnostics:
            record["extra"].update(model_report.diagnostics(
                model.model, scenes, record["extra"]["seconds"], record["num_agents"], progress=progress))
        return Results.from_dict(record)
    if isinstance(model, str):
        if model not in BASELINES:
            raise ValueError(f"unknown baseline {model!r} (known: {', '.join(BASELINES)}); "
                             f"for a trained model pass lrvq.load({model!r})")
        predictor = get_baseline(model)
        k = k if predictor.stochastic else 1
        if predictor.stochastic:
            # hyper-parameters only ever see train minus validation
            fit = fit if fit is not None else lrvq_data.load_dataset(scenes.info.name, "fit", data_dir=data_dir)
            predictor.fit(fit, k=k, seed=seed)
        extra["params"] = predictor.params()
        method = model
    elif callable(getattr(model, "predict", None)):
        predictor, method = model, None
    else:
        raise TypeError(f"cannot evaluate a {type(model).__name__}: pass a Forecaster (lrvq.load), "
                        f"a baseline name ({', '.join(BASELINES)}) or a predictor")
    record = evaluate_predictor(predictor, scenes, k, dataset=dataset, method=method,
                                batch_size=batch_size or 256, seed=seed, device=device, progress=progress,
                                extra=extra, resume=resume)
    return Results.from_dict(record)


def _method_label(samples: int, k: int, select: str) -> str:
    return f"lrvq {samples}->{k} {select}" if select != "none" else f"lrvq N=K={k}"


def evaluate_selections(
    model: Forecaster,
    scenes: SceneSet,
    k: int = 20,
    samples: int | None = None,
    selects: Sequence[str] = ("kmeans", "kmeans-scene", "uniform"),
    steps: int | None = None,
    seed: int = 0,
    *,
    batch_size: int | None = None,
    progress: bool = False,
    diagnostics: bool = False,
    dataset: str | None = None,
    extra: dict[str, Any] | None = None,
    resume: str | Path | None = None,
    allow_other_dataset: bool = False,
) -> list[Results]:
    """Score several N -> K selections of **one** draw of ``samples`` guesses per batch: one
    :class:`Results` per method of ``selects``, in order.

    Sampling is the whole cost and the reductions are cheap, so this costs about one
    :func:`evaluate`. Each method's numbers equal those of :func:`evaluate` with that method
    alone (each reduction has its own seeded stream). Joint metrics are ``None`` for methods
    that are not scene-coherent (``kmeans``). ``none`` (N = K) is its own draw: use
    :func:`evaluate`. ``extra["seconds"]`` is the time of the shared draw. ``resume``: a
    progress file, and ``allow_other_dataset``, as in :func:`evaluate`.
    """
    if not isinstance(model, Forecaster):
        raise TypeError(f"evaluate_selections needs a Forecaster (lrvq.load), got {type(model).__name__}")
    if not isinstance(scenes, SceneSet):
        raise TypeError(f"scenes must be a SceneSet (lrvq.load_dataset(...)), got {type(scenes).__name__}")
    if len(scenes) == 0 or scenes.num_agents == 0:
        raise ValueError(f"nothing to evaluate: the {scenes.split} split of {scenes.info.name} has no scenes")
    samples = model.default_samples if samples is None else samples
    k, samples, steps, seed, batch_size = checks.sampling(k, samples, steps, seed, batch_size)
    _check_scenes(model, scenes, allow_other_dataset)
    model.model.check_memory(scenes.scenes.agent_mask, samples)
    selects = parse_selects(selects)
    predictor = ForecastPredictor(model.model, samples, selects, steps)
    records = evaluate_modes(
        predictor, scenes, k, methods={m: _method_label(samples, k, m) for m in selects}, dataset=dataset,
        batch_size=batch_size or 64, seed=seed, device=model.device, progress=progress,
        extra={"checkpoint": model.source, "params": predictor.params(), **dict(extra or {})}, resume=resume,
    )
    report = None
    if diagnostics:
        report = model_report.diagnostics(model.model, scenes, records[0]["extra"]["seconds"],
                                          records[0]["num_agents"], progress=progress)
        if len(selects) > 1:
            report["summary"] += f" ({len(selects)} selections of one draw)"
    for select, record in zip(selects, records):
        record["extra"]["params"] = predictor.params(select)
        if report:
            record["extra"].update(report)
    return [Results.from_dict(r) for r in records]


def plot(forecast: Forecast, scene: int = 0, path: str | Path | None = None, **options: Any):
    """``forecast.plot(scene, path, ...)``: see :meth:`Forecast.plot`."""
    if not isinstance(forecast, Forecast):
        raise TypeError(f"lrvq.plot draws a Forecast (Forecaster.predict), got {type(forecast).__name__}")
    return forecast.plot(scene, path, **options)
