"""Seed-to-seed spread of the shipped SDD model's 40-scene evaluation (the reproduction test).

Sampled metrics differ between CPU models (float rounding flips some categorical draws), so
tests/weights/test_shipped_sdd.py compares them with a tolerance grounded in how much they
move between seeds on one machine. This script measures that spread:

    python bench/seed_spread.py --seeds 0 1 2 3 4 5 --out docs/results/sdd_shipped_subset_seeds.json

Each seed runs ``lrvq evaluate --checkpoint sdd --limit 40 --steps 10 --seed S --threads 1``
(the recorded command with another seed); per-seed results go to ``--work`` and are reused
when present.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

from lrvq.evaluation.report import machine
from lrvq.files import write_json_atomic

METRICS = ("ade", "fde", "joint_ade", "joint_fde")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    p.add_argument("--work", default="runs/seed_spread", help="folder of the per-seed results")
    p.add_argument("--out", default="docs/results/sdd_shipped_subset_seeds.json")
    args = p.parse_args()
    work = Path(args.work)
    runs = {}
    for seed in args.seeds:
        path = work / f"seed{seed}.json"
        if not path.exists():
            subprocess.run([sys.executable, "-m", "lrvq.cli", "evaluate", "--checkpoint", "sdd", "--limit", "40",
                            "--steps", "10", "--seed", str(seed), "--threads", "1", "--no-progress",
                            "--output", str(path)], check=True)
        runs[seed] = json.loads(path.read_text())
    horizon = next(iter(runs[args.seeds[0]]["horizons"]))
    per_seed = {m: [runs[s]["horizons"][horizon][m] for s in args.seeds] for m in METRICS}
    summary = {
        "command": "lrvq evaluate --checkpoint sdd --limit 40 --steps 10 --seed S --threads 1",
        "horizon": horizon,
        "seeds": args.seeds,
        "per_seed": per_seed,
        # joint metrics are null for per-agent k-means (not scene-coherent): no spread to measure
        "mean": {m: None if None in v else statistics.mean(v) for m, v in per_seed.items()},
        "sd": {m: None if None in v else statistics.stdev(v) for m, v in per_seed.items()},
        "recon_ade": sorted({runs[s]["extra"]["reconstruction"]["recon_ade"] for s in args.seeds}),
        "machine": runs[args.seeds[0]]["extra"].get("machine") or machine(),
    }
    write_json_atomic(args.out, summary)
    for m in METRICS:
        if summary["sd"][m] is None:
            print(f"{m}: null (not scene-coherent)")
        else:
            print(f"{m}: mean {summary['mean'][m]:.3f}, sd {summary['sd'][m]:.3f} over {len(args.seeds)} seeds")
    print(f"-> {args.out}")


if __name__ == "__main__":
    main()
