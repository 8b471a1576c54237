"""Accuracy against cost of the N -> K reductions on a model's VALIDATION split.

For each number of reverse steps, one draw of ``max(--samples)`` guesses per validation agent
(each scene from its own seeded generator, as ``lrvq evaluate`` draws); the first N of them are
a draw of N (the guesses of an agent are independent chains), reduced to K by every method of
``--selects``. Per-agent minADE/minFDE (best of K, full horizon, the data's unit) for each
(method, N, steps). Seconds per agent are measured separately, as whole forecasts
(``LRVQ.forecast``: sampling plus the reduction) of the first ``--time-scenes`` validation scenes,
on one thread, for every (method, N, steps):

    python bench/reducer_cost.py runs/sdd-reducer/best.safetensors --steps 10 20 \\
        --samples 20 50 100 200 --out docs/results/sdd_reducer_cost_val.json \\
        --plot docs/img/sdd_reducer_cost_val.png

The results file's ``chosen`` is the cheapest (method, N, steps) whose ADE and FDE are both within
``--tolerance`` (1%) of the best of all rows: the rule that sets a shipped model's default;
``chosen_learned`` the same rule among the learned reducer's rows alone (the learned setting scored
on test where the default is k-means). ``--rechoose FILE`` recomputes both from the file's rows.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import torch  # noqa: E402

import lrvq  # noqa: E402
from lrvq.rng import SceneRNG  # noqa: E402
from lrvq.training.reducer_stage import best_of, draw_guesses  # noqa: E402


def choose(rows: list[dict], tolerance: float = 0.01) -> dict:
    """The cheapest row (seconds per agent) whose ADE and FDE are both within ``tolerance`` of
    the best ADE and the best FDE of all rows. When no row is (the best ADE and the best FDE come
    from settings far apart), the gap allowed grows to the smallest one any row achieves, so the
    rule still picks the cheapest of the rows nearest both bests; ``rule`` says which applied."""
    best_ade, best_fde = min(r["ade"] for r in rows), min(r["fde"] for r in rows)
    gap = {id(r): max(r["ade"] / best_ade, r["fde"] / best_fde) - 1 for r in rows}
    allowed = max(tolerance, min(gap.values()))
    ok = [r for r in rows if gap[id(r)] <= allowed + 1e-12]
    best = min(ok, key=lambda r: r["seconds_per_agent"])
    return {**best, "rule": f"cheapest within {100 * allowed:.2f}% of the best ADE and of the best FDE"}


def choices(rows: list[dict], tolerance: float = 0.01) -> dict:
    """``chosen`` (the rule over all rows) and, where there are learned rows, ``chosen_learned``."""
    out = {"chosen": choose(rows, tolerance)}
    learned = [r for r in rows if r["select"] == "learned"]
    if learned:
        out["chosen_learned"] = choose(learned, tolerance)
    return out


def reduce(model, guesses, batch, k: int, method: str, seed: int):
    """``guesses`` of ``batch`` reduced by ``method`` with the per-scene reduction streams that
    ``forecast_modes`` uses after a draw (so a row equals a forecast of those guesses)."""
    from lrvq.models.lrvq import selection_streams
    from lrvq.sampling import LEARNED, select

    gen = SceneRNG.from_keys(seed, batch.scene_ids.tolist())
    streams = selection_streams(gen, guesses.device)
    mask = batch.agent_mask
    if method in LEARNED:
        return model.reduce_learned(guesses, batch.past, mask, k, method == "learned-scene", streams(method, mask))
    return select(guesses, k, method, generator=streams(method, mask), agent_mask=mask,
                  time_weight=model.kmeans_time_weight if method == "kmeans" else 0.0,
                  restarts=model.kmeans_restarts if method == "kmeans" else 1)


def accuracy(model, scenes, samples: list[int], selects: list[str], steps: int, k: int, seed: int) -> list[dict]:
    """ADE/FDE of every (method, N) at ``steps`` from one draw of max(samples) guesses."""
    n_max = max(samples)
    rows = {(m, n): [0.0, 0.0] for m in selects for n in samples}
    with torch.no_grad():
        for batch in scenes.batches(32):
            gen = SceneRNG.from_keys(seed, batch.scene_ids.tolist())
            g = model.forecast_modes(batch.past, batch.agent_mask, n_max, n_max, ("none",), steps, gen)["none"]
            for n in samples:
                for m in selects:
                    a, f = best_of(reduce(model, g[:, :, :n], batch, k, m, seed), batch.future, batch.agent_mask)
                    rows[m, n][0] += float(a)
                    rows[m, n][1] += float(f)
    agents = scenes.num_agents
    return [{"select": m, "samples": n, "steps": steps, "ade": v[0] / agents, "fde": v[1] / agents}
            for (m, n), v in rows.items()]


def seconds_per_agent(model, scenes, n: int, method: str, steps: int, k: int, seed: int) -> float:
    """Wall seconds per agent of whole forecasts (sampling + reduction) of ``scenes``."""
    batch = scenes.scenes
    gen = SceneRNG.from_keys(seed, batch.scene_ids.tolist())
    start = time.perf_counter()
    model.forecast(batch.past, batch.agent_mask, k, n, method, steps, gen)
    return (time.perf_counter() - start) / scenes.num_agents


def plot(rows: list[dict], title: str, unit: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for ax, metric in zip(axes, ("ade", "fde")):
        for (method, steps) in sorted({(r["select"], r["steps"]) for r in rows}):
            pts = sorted((r for r in rows if r["select"] == method and r["steps"] == steps), key=lambda r: r["samples"])
            x, y = [r["seconds_per_agent"] for r in pts], [r[metric] for r in pts]
            line, = ax.plot(x, y, marker="o", label=f"{method}, {steps} steps")
            for r in pts:
                ax.annotate(f"N={r['samples']}", (r["seconds_per_agent"], r[metric]), fontsize=7,
                            textcoords="offset points", xytext=(3, 3), color=line.get_color())
        ax.set_xscale("log")
        from matplotlib.ticker import NullFormatter, ScalarFormatter

        ticks = [t for t in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5)
                 if min(r["seconds_per_agent"] for r in rows) / 1.5 <= t <= max(r["seconds_per_agent"] for r in rows) * 1.5]
        ax.set_xticks(ticks)
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("seconds per agent (1 thread, sampling + reduction)")
        ax.set_ylabel(f"min{metric.upper()}20 ({unit})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", nargs="?", help="a forecaster with a reducer (stage-3 file, run folder or shipped name)")
    ap.add_argument("--replot", type=Path, default=None, help="only redraw --plot from this results file")
    ap.add_argument("--samples", type=int, nargs="+", default=[20, 50, 100, 200])
    ap.add_argument("--steps", type=int, nargs="+", default=None, help="reverse steps (default: the model's)")
    ap.add_argument("--selects", default="kmeans,learned", help="comma-separated reductions")
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--scenes", type=int, default=100000, help="first N validation scenes")
    ap.add_argument("--time-scenes", type=int, default=40, help="validation scenes timed per row")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data-dir", default=None)
    ap.add_argument("--tolerance", type=float, default=0.01)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--plot", type=Path, default=None)
    ap.add_argument("--rechoose", type=Path, default=None, help="only recompute the choices of this results file")
    args = ap.parse_args()
    if args.rechoose:
        c = json.loads(args.rechoose.read_text())
        c.update(choices(c["rows"], c.get("tolerance", args.tolerance)))
        args.rechoose.write_text(json.dumps(c, indent=1) + "\n")
        print(json.dumps({k: c[k] for k in ("chosen", "chosen_learned") if k in c}))
        return
    if args.replot:
        c = json.loads(args.replot.read_text())
        plot(c["rows"], f"{c['dataset']} validation ({c['num_agents']} agents): N -> {c['k']} reductions", c["unit"],
             args.plot)
        return
    if args.out is None or args.model is None:
        ap.error("give the model and --out (or --replot FILE --plot PNG)")
    torch.set_num_threads(1)
    fc = lrvq.load(args.model)
    model = fc.model
    d = fc.meta["config"]["data"]
    val = lrvq.load_dataset(fc.dataset, "val", data_dir=args.data_dir, val_fraction=d.get("val_fraction", 0.1),
                            split_seed=d.get("split_seed", 0), val_by=d.get("val_by", "scene"),
                            **({"hold_out": d["hold_out"]} if d.get("hold_out") else {}))
    scenes = val.subset(range(min(args.scenes, len(val))))
    timed = val.subset(range(min(args.time_scenes, len(val))))
    selects = [s.strip() for s in args.selects.split(",")]
    steps_list = args.steps or [model.sample_steps]
    rows = []
    for steps in steps_list:
        print(f"steps {steps}: accuracy on {scenes.num_agents} agents", flush=True)
        part = accuracy(model, scenes, args.samples, selects, steps, args.k, args.seed)
        for r in part:
            r["seconds_per_agent"] = seconds_per_agent(model, timed, r["samples"], r["select"], steps, args.k, args.seed)
            print(json.dumps(r), flush=True)
        rows += part
    chosen = choices(rows, args.tolerance)
    from lrvq.evaluation.report import machine

    out = {"model": args.model, "dataset": fc.dataset, "split": "val", "unit": fc.unit, "k": args.k,
           "num_scenes": len(scenes), "num_agents": scenes.num_agents, "timed_agents": timed.num_agents,
           "seed": args.seed, "machine": machine(), "tolerance": args.tolerance, **chosen, "rows": rows,
           # the command as anyone reruns it: without this machine's data folder
           "command": "python bench/reducer_cost.py " + " ".join(
               a for i, a in enumerate(sys.argv[1:]) if a != "--data-dir" and sys.argv[i:i + 1] != ["--data-dir"])}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print("chosen:", json.dumps(chosen["chosen"]), "learned:", json.dumps(chosen.get("chosen_learned")))
    if args.plot:
        plot(rows, f"{fc.dataset} validation ({scenes.num_agents} agents): N -> {args.k} reductions", fc.unit, args.plot)


if __name__ == "__main__":
    main()
