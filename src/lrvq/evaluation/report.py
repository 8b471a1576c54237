"""Run a predictor over a split, print paper-style tables, and save results as JSON.

A results dict (what :func:`evaluate_predictor` returns and :func:`write_json` saves)::

    {"dataset": "sdd", "split": "test", "method": "cv", "k": 1,
     "num_scenes": 1999, "num_agents": 2829, "unit": "px",
     "horizons": {"4.8": {"ade": ..., "fde": ..., "joint_ade": ..., "joint_fde": ...}},
     "extra": {"protocol": ..., "coherent": true, "seconds": ..., ...}}

``joint_ade``/``joint_fde`` are ``null`` when the K samples are not scene-coherent (e.g.
per-agent k-means); ``extra["protocol"]`` then says why and tables print ``-``.

How each number is averaged is stated in :mod:`lrvq.metrics` (and copied into
``extra["protocol"]`` so a results file explains itself).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol, Sequence

import torch

from lrvq.config import check_device
from lrvq.data.batch import SceneBatch, SceneSet
from lrvq.files import read_json_file, write_json_atomic
from lrvq.evaluation.progress import agent_bar
from lrvq.evaluation.resume import EvaluationProgress, scenes_digest, weights_digest
from lrvq.metrics import PROTOCOL, MetricAccumulator, collision_threshold
from lrvq.sampling import INCOHERENT_REASON


class Predictor(Protocol):
    """What :func:`evaluate_predictor` runs. ``coherent``: whether sample k of every agent of a
    scene comes from one joint draw; a predictor without the attribute is taken as incoherent
    (its joint metrics are null). A predictor may instead offer ``predict_modes`` (several
    reductions of one draw) with a ``coherence`` dict, see :func:`evaluate_modes`."""

    name: str

    def predict(
        self, batch: SceneBatch, k: int, generator: torch.Generator | None = None
    ) -> torch.Tensor: ...


def protocol_text(coherent: bool, method: str) -> str:
    """The protocol line of a results file: how each number is formed, and why joints are null."""
    return PROTOCOL if coherent else f"{PROTOCOL}; {INCOHERENT_REASON.format(method=method)}"


@torch.no_grad()
def evaluate_predictor(
    predictor: Predictor,
    sceneset: SceneSet,
    k: int = 20,
    *,
    dataset: str | None = None,
    method: str | None = None,
    batch_size: int = 256,
    seed: int = 0,
    device: str | torch.device = "cpu",
    progress: bool = True,
    extra: dict[str, Any] | None = None,
    resume: str | Path | None = None,
) -> dict[str, Any]:
    """Predict ``k`` futures for every scene of ``sceneset`` and return the results dict.

    The sampling generator is seeded with ``seed`` and consumed in batch order, so a run is
    reproducible for a given batch size. ``resume``: a progress file, saved after every batch
    and continued from if it exists (see :mod:`lrvq.evaluation.resume`).
    """
    name = method or predictor.name
    coherent = getattr(predictor, "coherent", False)

    def predict(batch, k, generator):
        return {name: predictor.predict(batch, k, generator=generator)}

    return _evaluate(predict, {name: coherent}, sceneset, k, dataset=dataset, batch_size=batch_size,
                     seed=seed, device=device, progress=progress, extra=extra or {},
                     resume=resume, model=getattr(predictor, "model", None))[0]


@torch.no_grad()
def evaluate_modes(
    predictor: Any,
    sceneset: SceneSet,
    k: int = 20,
    *,
    methods: dict[str, str],
    dataset: str | None = None,
    batch_size: int = 256,
    seed: int = 0,
    device: str | torch.device = "cpu",
    progress: bool = True,
    extra: dict[str, Any] | None = None,
    resume: str | Path | None = None,
) -> list[dict[str, Any]]:
    """One draw per batch, scored under several reductions: one results dict per mode.

    ``predictor.predict_modes(batch, k, generator)`` returns ``{mode: (B, A, K, T, 2)}`` and
    ``predictor.coherence[mode]`` says whether that mode is scene-coherent; ``methods`` maps
    each mode to the ``method`` label of its results. ``extra["seconds"]`` is the time of the
    shared draw and every reduction together (the same in each results dict). ``resume`` as in
    :func:`evaluate_predictor`.
    """
    names = {mode: methods[mode] for mode in predictor.coherence}

    def predict(batch, k, generator):
        return {names[m]: pred for m, pred in predictor.predict_modes(batch, k, generator).items()}

    coherence = {names[m]: c for m, c in predictor.coherence.items()}
    runs = _evaluate(predict, coherence, sceneset, k, dataset=dataset, batch_size=batch_size, seed=seed,
                     device=device, progress=progress, extra=extra or {}, resume=resume,
                     model=getattr(predictor, "model", None))
    for mode, r in zip(predictor.coherence, runs):
        r["extra"]["select"] = mode
        r["extra"]["modes_in_draw"] = list(predictor.coherence)
    return runs


def _evaluate(predict, coherence: dict[str, bool], sceneset: SceneSet, k: int, *, dataset, batch_size,
              seed, device, progress, extra, resume=None, model=None) -> list[dict[str, Any]]:
    check_device(str(device), "device")
    generator = torch.Generator(device=device).manual_seed(seed)
    accs = {name: MetricAccumulator(sceneset.info) for name in coherence}
    saved = None
    if resume is not None:
        identity = {
            "methods": coherence, "k": k, "seed": seed, "batch_size": batch_size, "dataset": dataset,
            "split": sceneset.split, "num_scenes": len(sceneset), "num_agents": sceneset.num_agents,
            "scenes": scenes_digest(sceneset.scenes),
            "weights": weights_digest(model) if isinstance(model, torch.nn.Module) else None,
            **{f"extra.{key}": value for key, value in extra.items()},  # steps, samples, checkpoint, ...
        }
        saved = EvaluationProgress(resume, identity, accs)
        saved.restore(generator)
    done = saved.batches_done if saved else 0
    cpu = machine()["cpu"]
    start = time.perf_counter()
    # the bar counts agents, not batches: a batch costs about its agents x samples, and batches
    # differ many times over in agents (1 to 20+ per scene), so agents/s and the ETA stay honest
    scored = next(iter(accs.values())).num_agents
    bar = agent_bar(sceneset.num_agents, f"evaluate {', '.join(coherence)}", progress, initial=scored, smoothing=0.1)
    rest = torch.arange(done * batch_size, len(sceneset))
    for i, batch in enumerate(sceneset.batches(batch_size, indices=rest), start=done + 1):
        batch = batch.to(device)
        preds = predict(batch, k, generator)
        for name, pred in preds.items():
            accs[name].update(pred, batch, coherent=coherence[name])
        bar.update(int(batch.agent_mask.sum()))
        if saved:
            saved.save(i, time.perf_counter() - start, generator, cpu)
    bar.close()
    seconds = round(time.perf_counter() - start + (saved.seconds_before if saved else 0.0), 3)
    info = sceneset.info
    resumed = {}
    if saved and saved.resumed_from:
        resumed = {"resumed": {"from_batch": saved.resumed_from, "progress_file": Path(resume).name,
                               "cpus": saved.cpus}}
    return [{
        "dataset": dataset or info.name,
        "split": sceneset.split,
        "method": name,
        "k": k,
        "num_scenes": acc.num_scenes,
        "num_agents": acc.num_agents,
        "unit": info.unit,
        "horizons": acc.compute(),
        "extra": {
            "protocol": protocol_text(coherence[name], name),
            "coherent": coherence[name],
            **({"collision_threshold": collision_threshold(info)} if coherence[name] else {}),
            "seconds": seconds,
            "batch_size": batch_size,
            "seed": seed,
            "machine": machine(),
            **resumed,
            **extra,
        },
    } for name, acc in accs.items()]


def _cell(ade: float | None, fde: float | None) -> str:
    """``ADE/FDE``, or ``-`` for a joint metric that is null (samples not scene-coherent)."""
    if ade is None or fde is None:
        return "-"
    return f"{ade:.2f}/{fde:.2f}"


def format_table(results: dict[str, Any] | Sequence[dict[str, Any]]) -> str:
    """A text table like the paper's: one row per method (plus a joint row), one column per
    horizon, cells ``ADE/FDE``. Several results (same dataset) give several method rows."""
    runs = [results] if isinstance(results, dict) else list(results)
    if not runs:
        return ""
    keys: list[str] = []
    for r in runs:
        keys += [h for h in r["horizons"] if h not in keys]
    keys.sort(key=float)
    rows = []
    for r in runs:
        label = r["method"] if r["k"] == 1 else f"{r['method']} (K={r['k']})"
        for suffix, a, f in (("", "ade", "fde"), (" joint", "joint_ade", "joint_fde")):
            cells = [
                _cell(r["horizons"][h][a], r["horizons"][h][f]) if h in r["horizons"] else "-"
                for h in keys
            ]
            rows.append([label + suffix] + cells)
    header = ["method"] + [f"{h} s" for h in keys]
    widths = [max(len(row[i]) for row in rows + [header]) for i in range(len(header))]

    def line(row: list[str]) -> str:
        return " | ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in
                          enumerate(zip(row, widths)))

    first = runs[0]
    title = (
        f"{first['dataset']} ({first['split']}: {first['num_agents']} agents in "
        f"{first['num_scenes']} scenes), minADE/minFDE in {first['unit']}"
    )
    rule = "-+-".join("-" * w for w in widths)
    notes = [f"joint '-' for {r['method']}: samples not scene-coherent (per-agent selection)"
             for r in runs if not r.get("extra", {}).get("coherent", True)]
    last = keys[-1] if keys else None
    for r in runs:
        h = r["horizons"].get(last, {})
        if h.get("collision_rate") is not None:
            truth = h.get("truth_collision_rate")
            notes.append(f"{r['method']}: {100 * h['collision_rate']:.1f}% of joint forecasts have two agents closer "
                         f"than {r['extra'].get('collision_threshold', '?')} {r['unit']} within {last} s"
                         + ("" if truth is None else f" (ground truth: {100 * truth:.1f}%)"))
    return "\n".join([title, line(header), rule] + [line(r) for r in rows] + notes)


def output_paths(path: str | Path, modes: Sequence[str]) -> list[Path]:
    """Where the results of each selection mode go: ``path`` itself for one mode; for several,
    ``path`` with ``{select}`` replaced by the mode, or ``_<mode>`` added before the suffix."""
    path = Path(path)
    if len(modes) == 1:
        return [Path(str(path).replace("{select}", modes[0]))]
    if "{select}" in str(path):
        return [Path(str(path).replace("{select}", m)) for m in modes]
    return [path.with_name(f"{path.stem}_{m}{path.suffix}") for m in modes]


def format_flat(results: dict[str, Any]) -> str:
    """A report without horizons (e.g. stage-1 reconstruction): one ``key: value`` line each."""
    lines = [f"{results['dataset']} ({results['split']}), {results['method']}"]
    lines += [f"  {k}: {v:.4g}" if isinstance(v, float) else f"  {k}: {v}" for k, v in results["metrics"].items()]
    return "\n".join(lines)


def write_json(results: dict[str, Any], path: str | Path) -> Path:
    """Write ``results`` to ``path`` atomically: a crash never leaves a half-written file."""
    return write_json_atomic(path, results)


def read_json(path: str | Path) -> dict[str, Any]:
    return read_json_file(path, "results file")


def machine() -> dict[str, Any]:
    """Where a result was computed: sampled numbers differ slightly between CPU models (float
    rounding flips some categorical draws), so every results file records the CPU."""
    import platform

    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith(("model name", "hardware", "processor\t: arm")):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu or platform.processor() or platform.machine(), "machine": platform.machine(),
            "torch": torch.__version__, "threads": torch.get_num_threads()}
