"""Stage-1 training-recipe study on SDD: validation reconstruction ADE against CPU-minutes.

Every recipe trains the same model (configs/sdd-fast.yaml: d = 64, 1 layer, C = 16, D_r = 8,
low-rank r = 8) for about the same CPU budget on one thread, and is scored on the validation
split carved from the training data (never test). Runs are resumable: rerunning a recipe
continues it from its ``last.safetensors``.

    python bench/recipe_study.py --run baseline        # one recipe (run one per core)
    python bench/recipe_study.py --collect             # table + plot of the finished runs

The x axis is the process CPU time (``cpu_seconds`` in each run's log.jsonl), so two jobs
sharing the machine do not distort the comparison the way wall time would.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = "configs/sdd-fast.yaml"

# name -> (overrides, what it tests). Epochs set so that each run costs about 18 CPU-minutes
# on this machine (batch 256: ~6 s per epoch on one thread; batch 32: ~13 s).
SMALL = ["train.batch_size=32", "train.epochs=80", "train.val_every=4"]
COSINE_EMA = ["train.schedule=cosine", "train.warmup=0.02", "train.ema=0.999"]
CODE_CARE = ["model.codebook_init=kmeans", "model.reseed_dead=true"]
AUTHORS = ["model.lambda_hold=0.3", "model.recon_loss=l2", "model.vq_warmup=0.05"]
RECIPES: dict[str, tuple[list[str], str]] = {
    "baseline": (["train.epochs=170", "train.val_every=10"], "shipped recipe: batch 256, multistep lr, lambda ramp over the first half"),
    "b32": (SMALL, "batch 32 (8x the optimiser steps per epoch), otherwise the shipped recipe"),
    "b32-cosine-ema": (SMALL + COSINE_EMA, "batch 32, warm-up + cosine lr, EMA (0.999) of the weights for validation"),
    "b32-cosine-ema-codes": (SMALL + COSINE_EMA + CODE_CARE, "+ k-means codebook init and dead-codeword re-seeding"),
    "b32-authors": (SMALL + COSINE_EMA + CODE_CARE + AUTHORS, "+ the authors' schedules: lambda_xi held at 0 for 30%, L2 loss, VQ weight ramp"),
    # the winner at twice the budget: stage 1 of configs/sdd-cpu.yaml (`lrvq fit --config
    # configs/sdd-cpu.yaml train.out_dir=<out>/sdd-cpu` trains it with its prior)
    "sdd-cpu": (SMALL + COSINE_EMA + CODE_CARE + AUTHORS + ["train.epochs=160", "train.val_every=5"],
                "b32-authors for 160 epochs (configs/sdd-cpu.yaml)"),
}


def run_dir(out: Path, name: str) -> Path:
    return out / name


def run(name: str, out: Path, extra: list[str]) -> None:
    overrides, _ = RECIPES[name]
    folder = run_dir(out, name)
    cmd = [sys.executable, "-m", "lrvq.cli", "train", "vqvae", "--config", CONFIG,
           *overrides, "train.threads=1", f"train.out_dir={folder}", *extra]
    if (folder / "vqvae" / "last.safetensors").exists():
        cmd.insert(4, "--resume")
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT)


def curve(folder: Path) -> list[tuple[float, float, int]]:
    """(cumulative CPU-minutes, validation recon ADE, epoch) at every validation."""
    points, cpu = [], 0.0
    log = folder / "vqvae" / "log.jsonl"
    if not log.exists():
        return points
    for line in log.read_text().splitlines():
        r = json.loads(line)
        cpu += r.get("cpu_seconds", r["seconds"])
        if "val_recon_ade" in r:
            points.append((cpu / 60, r["val_recon_ade"], r["epoch"]))
    return points


def collect(out: Path, docs: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, fig = [], plt.figure(figsize=(7, 4.5))
    for name, (overrides, what) in RECIPES.items():
        pts = curve(run_dir(out, name))
        if not pts:
            continue
        best = min(pts, key=lambda p: p[1])
        rows.append({"recipe": name, "what": what, "overrides": overrides, "cpu_minutes": round(pts[-1][0], 1),
                     "epochs": pts[-1][2], "final_val_recon_ade": round(pts[-1][1], 3),
                     "best_val_recon_ade": round(best[1], 3), "best_at_cpu_minutes": round(best[0], 1)})
        plt.plot([p[0] for p in pts], [p[1] for p in pts], marker=".", label=name)
    plt.yscale("log")
    plt.xlabel("CPU-minutes (one thread)")
    plt.ylabel("validation reconstruction ADE (px)")
    plt.title("SDD stage 1: recipes at the same model size")
    plt.grid(alpha=0.3, which="both")
    plt.legend()
    docs.mkdir(parents=True, exist_ok=True)
    fig.savefig(docs / "img" / "recipe_study_sdd.png", dpi=120, bbox_inches="tight")
    (docs / "results" / "recipe_study_sdd.json").write_text(json.dumps(rows, indent=2) + "\n")
    lines = ["| recipe | what | CPU-min | epochs | best val recon ADE (px) | at CPU-min | final |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| `{r['recipe']}` | {r['what']} | {r['cpu_minutes']} | {r['epochs']} | "
                     f"{r['best_val_recon_ade']:.2f} | {r['best_at_cpu_minutes']} | {r['final_val_recon_ade']:.2f} |")
    print("\n".join(lines))
    (docs / "recipe_study_sdd_table.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", choices=sorted(RECIPES), help="train one recipe (resumes if started)")
    ap.add_argument("--collect", action="store_true", help="table and plot of the runs found")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "recipe-study")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "study")
    ap.add_argument("overrides", nargs="*", help="extra section.key=value overrides for --run")
    args = ap.parse_args()
    if args.run:
        run(args.run, args.out, args.overrides)
    if args.collect:
        collect(args.out, args.docs)


if __name__ == "__main__":
    main()
