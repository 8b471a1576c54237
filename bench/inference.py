"""Inference time of a trained forecaster on SDD test scenes: N = 200 -> K = 20 (k-means) with
100 and with fewer reverse steps, and N = K = 20; with the ADE20/FDE20 of each setting.

The original authors' code on this machine: about 1,240 s for 200 SDD test scenes holding 271
agents (200 -> 20, 100 steps, k-means), i.e. 4.6 s per agent-trajectory, and about 0.55 s per
agent-trajectory for 20 samples. Writes bench/results/inference.json.

    python bench/inference.py --checkpoint sdd [--scenes 200] [--threads 2] [--steps 100 10]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import torch

import lrvq

ORIGINAL_S_PER_AGENT = {"200->20 kmeans, 100 steps": 1240 / 271, "N=K=20, 100 steps": 0.55}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="sdd")
    p.add_argument("--scenes", type=int, default=200, help="first N test scenes (the original's batch)")
    p.add_argument("--steps", type=int, nargs="+", default=[100, 10])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--data-dir", default=None)
    p.add_argument("--output", default="bench/results/inference.json")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    forecaster = lrvq.load(args.checkpoint)
    test = lrvq.load_dataset("sdd", "test", data_dir=args.data_dir)
    scenes = test.subset(range(min(args.scenes, len(test))))
    full_agents = test.num_agents
    runs = [(200, "kmeans", s) for s in args.steps] + [(20, "none", args.steps[-1])]
    if 100 in args.steps:
        runs.append((20, "none", 100))
    results = {"machine": f"{platform.machine()}, {args.threads} threads, torch {torch.__version__}",
               "date": time.strftime("%Y-%m-%d"), "checkpoint": args.checkpoint,
               "scenes": len(scenes), "agents": scenes.num_agents, "runs": []}
    for n, select, steps in runs:
        r = lrvq.evaluate(forecaster, scenes, k=20, samples=n, select=select, steps=steps, batch_size=64)
        sec = r.extra["seconds"]
        row = {"samples": n, "select": select, "steps": steps, "seconds": sec,
               "s_per_scene": round(sec / len(scenes), 4), "s_per_agent": round(sec / scenes.num_agents, 4),
               "whole_test_split_minutes": round(sec / scenes.num_agents * full_agents / 60, 2),
               "ade20": round(r.horizons["4.8"]["ade"], 3), "fde20": round(r.horizons["4.8"]["fde"], 3)}
        key = "200->20 kmeans, 100 steps" if n == 200 else "N=K=20, 100 steps"
        row["speedup_vs_original"] = round(ORIGINAL_S_PER_AGENT[key] / row["s_per_agent"], 1)
        row["compared_with"] = f"original {key}: {ORIGINAL_S_PER_AGENT[key]:.2f} s per agent"
        results["runs"].append(row)
        print(row)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(results, indent=2) + "\n")
    print(f"written {args.output}")


if __name__ == "__main__":
    main()
