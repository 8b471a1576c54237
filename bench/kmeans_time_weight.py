"""How the per-agent k-means time weight W (and restarts R) move minADE/minFDE, on ONE draw of the validation split.

Per-agent k-means can cluster an agent's N guesses with step t of T weighted by (t / T)^W
(``lrvq.sampling.select(..., time_weight=W)``; W = 0 is the paper's k-means). This script draws
the N guesses of every validation agent once (sampling seed ``--seed``, the model's own steps and
temperature), reduces that one draw with every W of ``--weights`` under ``--kmeans-seeds``
k-means++ seeds, and reports the mean and spread over those seeds at the last horizon: the
exploration that picks a W to try. ``--restarts`` adds the number of k-means runs R of which the
lowest-inertia one is kept (``select(..., restarts=R)``; 1 is one run) as a second axis. The choice itself is made on fresh draws by
``bench/compare_on_val.py --time-weights`` under a rule written first (docs/study/BENCHMARKS.md):

    python bench/kmeans_time_weight.py sdd --seed 100 --out w.json --plot w.png
    python bench/kmeans_time_weight.py nba-cle --scenes 100 --seed 100
    python bench/kmeans_time_weight.py nba-cle --scenes 100 --seed 100 --weights 1 --restarts 1 4 10
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "bench"))

import torch  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

import lrvq  # noqa: E402
from compare_on_val import validation_of  # noqa: E402
from lrvq.metrics import MetricAccumulator  # noqa: E402
from lrvq.rng import SceneRNG  # noqa: E402
from lrvq.sampling import select  # noqa: E402


@torch.no_grad()
def sweep(model: lrvq.Forecaster, scenes, weights: list[float], kmeans_seeds: int, seed: int,
          k: int = 20, samples: int = 200, batch_size: int = 8, progress: bool = True,
          restarts: list[int] = (1,)) -> dict:
    """``{(W, R): [horizons of k-means seed 0, 1, ...]}`` for one draw of ``samples`` guesses per agent."""
    settings = [(w, r) for w in weights for r in restarts]
    accs = {key: [MetricAccumulator(scenes.info) for _ in range(kmeans_seeds)] for key in settings}
    bar = tqdm(total=scenes.num_agents, unit="agent", desc="draw + reduce", disable=not progress)
    for i, batch in enumerate(scenes.batches(batch_size)):
        rng = SceneRNG.from_keys(seed, batch.scene_ids.tolist(), "cpu")
        guesses = model.model.sample(batch.past, batch.agent_mask, samples, generator=rng)
        for w, r in settings:
            for s, acc in enumerate(accs[(w, r)]):
                init = torch.Generator().manual_seed(1_000_003 * s + i)
                acc.update(select(guesses, k, "kmeans", generator=init, time_weight=w, restarts=r), batch,
                           coherent=False)
        bar.update(int(batch.agent_mask.sum()))
    bar.close()
    return {key: [acc.compute() for acc in runs] for key, runs in accs.items()}


def summarise(runs: dict) -> list[dict]:
    """Mean and sd over k-means seeds at the last horizon, and the change against W = 0, R = 1 (or the first row)."""
    rows = []
    for (w, restarts), horizons in runs.items():
        last = max(horizons[0], key=float)
        ade = [h[last]["ade"] for h in horizons]
        fde = [h[last]["fde"] for h in horizons]
        rows.append({"time_weight": w, "restarts": restarts, "horizon": last, "ade": statistics.mean(ade), "fde": statistics.mean(fde),
                     "ade_sd": statistics.stdev(ade) if len(ade) > 1 else 0.0,
                     "fde_sd": statistics.stdev(fde) if len(fde) > 1 else 0.0})
    base = next((r for r in rows if r["time_weight"] == 0 and r["restarts"] == 1), rows[0])
    for r in rows:
        r["ade_change_pct"] = 100 * (r["ade"] / base["ade"] - 1)
        r["fde_change_pct"] = 100 * (r["fde"] / base["fde"] - 1)
    return rows


def plot(rows: list[dict], title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = [r["time_weight"] for r in rows]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for key, label in (("ade", "minADE20"), ("fde", "minFDE20")):
        base = rows[[r["time_weight"] for r in rows].index(0.0)][key] if 0.0 in w else rows[0][key]
        ax.errorbar(w, [100 * (r[key] / base - 1) for r in rows], yerr=[100 * r[f"{key}_sd"] / base for r in rows],
                    marker="o", capsize=3, label=label)
    ax.axhline(0, color="grey", lw=0.8)
    ax.set_xlabel("k-means time weight W (step t of T weighted by (t/T)^W)")
    ax.set_ylabel("change against W = 0 (%)")
    ax.set_title(title, fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", help="a shipped name, .safetensors file or run folder")
    ap.add_argument("--scenes", type=int, default=100_000, help="first N validation scenes")
    ap.add_argument("--weights", type=float, nargs="+", default=[0.0, 0.5, 1.0, 1.5, 2.0, 3.0])
    ap.add_argument("--restarts", type=int, nargs="+", default=[1],
                    help="k-means runs per reduction, the lowest inertia kept (1: one run)")
    ap.add_argument("--kmeans-seeds", type=int, default=6, help="k-means++ seeds per weight (the spread shown)")
    ap.add_argument("--seed", type=int, default=100, help="sampling seed of the one draw (keep it apart from "
                                                          "the seeds a decision uses)")
    ap.add_argument("--steps", type=int, default=None, help="reverse steps (default: the model's own)")
    ap.add_argument("--temperature", type=float, default=None, help="sampling temperature (default: the model's own)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None, help="JSON with every row")
    ap.add_argument("--plot", type=Path, default=None, help="PNG of the change against W = 0")
    args = ap.parse_args()
    if any(not w >= 0 for w in args.weights) or args.kmeans_seeds < 1 or any(r < 1 for r in args.restarts):
        ap.error("--weights must be >= 0, --kmeans-seeds and --restarts >= 1")
    if args.plot and len(args.restarts) > 1:
        ap.error("--plot draws the W axis: give one value of --restarts")
    torch.set_num_threads(args.threads)
    model = lrvq.load(args.model, temperature=args.temperature)
    if args.steps:
        model.model.sample_steps = args.steps
    split = validation_of({args.model: model}, None, None)
    val = lrvq.load_dataset(split.pop("dataset"), "val", **split)
    val = val.subset(range(min(args.scenes, len(val))))
    start = time.time()
    rows = summarise(sweep(model, val, args.weights, args.kmeans_seeds, args.seed, restarts=args.restarts))
    print(f"{args.model}: {val.num_agents} val agents, one draw (seed {args.seed}, {model.model.sample_steps} steps, "
          f"T = {model.model.sample_temperature}), {args.kmeans_seeds} k-means seeds, {time.time() - start:.0f} s")
    for r in rows:
        print(f"  W = {r['time_weight']:<4} R = {r['restarts']:<3} ADE20 {r['ade']:.4f} (sd {r['ade_sd']:.4f}) {r['ade_change_pct']:+.2f}%"
              f"   FDE20 {r['fde']:.4f} (sd {r['fde_sd']:.4f}) {r['fde_change_pct']:+.2f}%  at {r['horizon']} s")
    record = {"model": args.model, "dataset": val.info.name, "split": "val", "scenes": len(val),
              "agents": val.num_agents, "seed": args.seed, "steps": model.model.sample_steps,
              "temperature": model.model.sample_temperature, "kmeans_seeds": args.kmeans_seeds,
              "unit": val.info.unit, "rows": rows}
    if args.out:
        args.out.write_text(json.dumps(record, indent=1) + "\n")
    if args.plot:
        plot(rows, f"{args.model}, validation ({val.num_agents} agents), one draw, "
                   f"{args.kmeans_seeds} k-means seeds", args.plot)


if __name__ == "__main__":
    main()
