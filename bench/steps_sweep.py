"""Reverse steps and N chosen on VALIDATION data: ADE20/FDE20 and seconds per agent of
N -> K = 20 (k-means) for every (steps, N) pair, on a fixed seeded subset of the validation
split (carved from train, ``lrvq.data.splits``) of each dataset, with the shipped models.

Test data plays no part: the shipped default steps (``src/lrvq/weights/sample_steps.json``,
read by ``lrvq.load``) are, at N = 200, the fewest steps within 1% of the best validation
ADE20 (see docs/study/BENCHMARKS.md). Resumable: rows already in the output are
kept and skipped. Writes bench/results/steps_sweep.json and docs/study/img/steps_sweep.png.

    python bench/steps_sweep.py [--datasets sdd nfl] [--scenes 60] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import torch  # noqa: E402

import lrvq  # noqa: E402
from lrvq.evaluation.report import evaluate_predictor  # noqa: E402
from lrvq.files import write_json_atomic  # noqa: E402


def val_subset(dataset: str, scenes: int, seed: int, data_dir: str | None):
    """``scenes`` validation scenes drawn with ``seed`` (sorted), or all when fewer."""
    val = lrvq.load_dataset(dataset, "val", data_dir=data_dir)
    if scenes >= len(val):
        return val
    pick = np.sort(np.random.default_rng(seed).choice(len(val), scenes, replace=False))
    return val.subset(pick.tolist())


def choose(rows: list[dict], samples: int = 200, tolerance: float = 0.01) -> dict:
    """At ``samples`` guesses (the protocol's N), the fewest reverse steps whose validation ADE20
    is within ``tolerance`` (relative) of the best ADE20 over all steps tried."""
    rows = [r for r in rows if r["samples"] == samples]
    best = min(r["ade20"] for r in rows)
    return min((r for r in rows if r["ade20"] <= best * (1 + tolerance)), key=lambda r: r["steps"])


def write_defaults(results: dict, path: Path) -> None:
    """The chosen steps per shipped model, read by ``lrvq.load`` (lrvq.weights); a model's
    validated sampling temperature, k-means time weight and restarts and speed cap, each chosen
    separately (bench/compare_on_val.py --temperatures, --time-weights, ...), are kept (the sweep itself samples at
    them, through ``lrvq.load``)."""
    table = json.loads(path.read_text()) if path.is_file() else {}
    table["source"] = ("bench/steps_sweep.py: at N = 200, the fewest reverse steps within 1% of the best "
                       "ADE20 on a seeded subset of the validation split")
    models = table.setdefault("models", {})
    for name, entry in results["datasets"].items():
        if "chosen" in entry:
            kept = {k: v for k, v in models.get(name, {}).items()
                    if k in ("temperature", "guidance", "kmeans_time_weight", "kmeans_restarts", "speed_cap",
                             "select", "samples")}  # each chosen by its own rule (select, samples: bench/reducer_cost.py)
            models[name] = {"steps": entry["chosen"]["steps"], **kept, "val_ade20": entry["chosen"]["ade20"],
                            "val_scenes": entry["scenes"], "val_agents": entry["agents"]}
    write_json_atomic(path, table)


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results["datasets"])
    fig, axes = plt.subplots(2, len(names), figsize=(5 * len(names), 7), squeeze=False)
    for j, name in enumerate(names):
        rows = results["datasets"][name]["rows"]
        for i, metric in enumerate(("ade20", "fde20")):
            ax = axes[i, j]
            for n in sorted({r["samples"] for r in rows}):
                sel = sorted((r for r in rows if r["samples"] == n), key=lambda r: r["steps"])
                ax.plot([r["s_per_agent"] for r in sel], [r[metric] for r in sel], "o-", label=f"N = {n}")
                for r in sel:
                    ax.annotate(str(r["steps"]), (r["s_per_agent"], r[metric]), fontsize=7,
                                xytext=(3, 3), textcoords="offset points")
            ax.set_xscale("log")
            ax.set_xlabel("seconds per agent (labels: reverse steps)")
            ax.set_ylabel(f"{metric.upper()} ({results['datasets'][name]['unit']})")
            ax.set_title(f"{name} validation ({results['datasets'][name]['agents']} agents)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--datasets", nargs="+", default=["sdd", "nfl"], help="shipped model = dataset name")
    p.add_argument("--scenes", type=int, default=60, help="seeded validation subset size")
    p.add_argument("--seed", type=int, default=0, help="seed of the subset and of sampling")
    p.add_argument("--steps", type=int, nargs="+", default=[2, 4, 5, 10, 20, 100])
    p.add_argument("--samples", type=int, nargs="+", default=[50, 100, 200])
    p.add_argument("--samples-100", type=int, nargs="+", default=[200],
                   help="N values run at 100 steps (the dearest rows)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--data-dir", default=None)
    p.add_argument("--output", default="bench/results/steps_sweep.json")
    p.add_argument("--plot", default="docs/study/img/steps_sweep.png")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    out = Path(args.output)
    results = json.loads(out.read_text()) if out.is_file() else {"datasets": {}}
    results.update(threads=args.threads, torch=torch.__version__, seed=args.seed)
    for name in args.datasets:
        forecaster = lrvq.load(name)
        scenes = val_subset(name, args.scenes, args.seed, args.data_dir)
        entry = results["datasets"].setdefault(name, {"rows": []})
        entry.update(split="val", scenes=len(scenes), agents=scenes.num_agents, unit=scenes.info.unit)
        done = {(r["samples"], r["steps"]) for r in entry["rows"]}
        grid = [(n, s) for s in args.steps for n in (args.samples_100 if s == 100 else args.samples)]
        for n, steps in grid:
            if (n, steps) in done:
                continue
            predictor = forecaster.predictor(n, "kmeans", steps)
            start = time.perf_counter()
            r = evaluate_predictor(predictor, scenes, 20, dataset=name, batch_size=64, seed=args.seed,
                                   progress=False)
            sec = time.perf_counter() - start
            horizon = max(r["horizons"], key=float)
            row = {"samples": n, "steps": steps, "s_per_agent": round(sec / scenes.num_agents, 4),
                   "ade20": round(r["horizons"][horizon]["ade"], 4),
                   "fde20": round(r["horizons"][horizon]["fde"], 4), "horizon_s": float(horizon)}
            entry["rows"].append(row)
            print(name, row, flush=True)
            write_json_atomic(out, results)
        entry["chosen"] = choose(entry["rows"])
        write_json_atomic(out, results)
        print(name, "chosen on validation:", entry["chosen"], flush=True)
    write_defaults(results, ROOT / "src" / "lrvq" / "weights" / "sample_steps.json")
    plot(results, ROOT / args.plot)
    print(f"written {out} and {args.plot}")


if __name__ == "__main__":
    main()
