"""Where sampling time goes: torch.profiler's operator table for 200 -> 20 k-means on the first
SDD test scenes, with whichever ``lrvq`` is on the path (for the previous sampler, put a
``git archive`` of its commit's ``src`` first on PYTHONPATH).

    python bench/profile_sampler.py [--scenes 60] [--steps 10] [--threads 1] [--rows 15]
"""

from __future__ import annotations

import argparse
import time

import torch
from torch.profiler import ProfilerActivity, profile


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="sdd")
    p.add_argument("--scenes", type=int, default=60)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rows", type=int, default=15)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    try:
        import lrvq

        model = lrvq.load(args.checkpoint).model
        test = lrvq.load_dataset("sdd", "test")
    except AttributeError:  # a commit before the public API
        from lrvq.data import load_dataset
        from lrvq.training.prior_stage import load_forecaster
        from lrvq.checkpoints import resolve_checkpoint

        model, _ = load_forecaster(resolve_checkpoint(args.checkpoint))
        test = load_dataset("sdd", "test")
    from lrvq.evaluation.report import evaluate_predictor
    from lrvq.models.lrvq import ForecastPredictor

    scenes = test.subset(list(range(args.scenes)))
    predictor = ForecastPredictor(model, 200, "kmeans", args.steps)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        start = time.perf_counter()
        evaluate_predictor(predictor, scenes, 20, dataset="sdd", batch_size=64, progress=False)
        seconds = time.perf_counter() - start
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=args.rows))
    print(f"{scenes.num_agents} agents, {seconds:.1f} s, {seconds / scenes.num_agents:.3f} s per agent")


if __name__ == "__main__":
    main()
