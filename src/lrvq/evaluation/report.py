"""Run a predictor over a split, print paper-style tables, and save results as JSON.

A results dict (what :func:`evaluate_predictor` returns and :func:`write_json` saves)::

    {"dataset": "sdd", "split": "test", "method": "cv", "k": 1,
     "num_scenes": 1999, "num_agents": 2829, "unit": "px",
     "horizons": {"4.8": {"ade": ..., "fde": ..., "joint_ade": ..., "joint_fde": ...}},
     "extra": {"protocol": ..., "seconds": ..., ...}}

How each number is averaged is stated in :mod:`lrvq.metrics` (and copied into
``extra["protocol"]`` so a results file explains itself).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol, Sequence

import torch
from tqdm.auto import tqdm

from lrvq.config import check_device
from lrvq.data.batch import SceneBatch, SceneSet
from lrvq.files import read_json_file, write_json_atomic
from lrvq.metrics import PROTOCOL, MetricAccumulator


class Predictor(Protocol):
    name: str

    def predict(
        self, batch: SceneBatch, k: int, generator: torch.Generator | None = None
    ) -> torch.Tensor: ...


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
) -> dict[str, Any]:
    """Predict ``k`` futures for every scene of ``sceneset`` and return the results dict.

    The sampling generator is seeded with ``seed`` and consumed in batch order, so a run is
    reproducible for a given batch size.
    """
    check_device(str(device), "device")
    generator = torch.Generator(device=device).manual_seed(seed)
    acc = MetricAccumulator(sceneset.info)
    start = time.perf_counter()
    # the bar counts agents, not batches: a batch costs about its agents x samples, and batches
    # differ many times over in agents (1 to 20+ per scene), so agents/s and the ETA stay honest
    bar = tqdm(total=sceneset.num_agents, desc=f"evaluate {method or predictor.name}", unit="agent",
               disable=not progress, leave=False, smoothing=0.1)
    for batch in sceneset.batches(batch_size):
        batch = batch.to(device)
        pred = predictor.predict(batch, k, generator=generator)
        acc.update(pred, batch)
        bar.update(int(batch.agent_mask.sum()))
    bar.close()
    info = sceneset.info
    return {
        "dataset": dataset or info.name,
        "split": sceneset.split,
        "method": method or predictor.name,
        "k": k,
        "num_scenes": acc.num_scenes,
        "num_agents": acc.num_agents,
        "unit": info.unit,
        "horizons": acc.compute(),
        "extra": {
            "protocol": PROTOCOL,
            "seconds": round(time.perf_counter() - start, 3),
            "batch_size": batch_size,
            "seed": seed,
            "machine": machine(),
            **(extra or {}),
        },
    }


def _cell(ade: float, fde: float) -> str:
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
    return "\n".join([title, line(header), rule] + [line(r) for r in rows])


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
