"""Rescore every results file that README and docs/study/RESULTS.md use, on the WHOLE test splits.

Datasets: SDD, NFL, nba-cle and the five ETH/UCY scenes, each with its shipped model: N = 200
-> K = 20 by every selection (per-agent k-means, scene k-means, scene medoids, uniform: scored
from ONE draw, ``lrvq.evaluate_selections``) and N = K = 20, plus the two
baselines (constant velocity, sampled constant velocity). Files go to
``docs/results/<key>_lrvq_<select>.json``, ``<key>_lrvq_n20.json`` and
``baseline_<spec>_<method>.json`` (the names bench/write_results.py reads).

Resumable at two levels: a file that already covers its whole split (its num_agents is the
split's) is skipped (``--force`` rescores anyway), and each lrvq evaluation saves its running
sums after every batch in ``--work-dir`` (default runs/rescore-progress; see
lrvq.evaluation.resume), so a run killed mid-dataset continues from its last batch, in this
session or a later one, with the numbers of an uninterrupted run. A progress file is removed
once its results files are written. ``--limit``
is for checking the script only (files then go to ``--out-dir``, which must not be
docs/results). Prints each job's time and the total, with a progress bar (agents/s, ETA) for
each evaluation.

    OMP_NUM_THREADS=2 python bench/rescore_all.py [--datasets sdd nfl ...] [--threads 2]
    python bench/rescore_all.py --limit 2 --out-dir runs/rescore-check      # a quick check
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

DATASETS = {  # results key -> dataset spec (the shipped model of the same name)
    "sdd": "sdd", "nfl": "nfl", "nba-cle": "nba-cle",
    **{f"ethucy-{s}": f"ethucy:{s}" for s in ("eth", "hotel", "univ", "zara1", "zara2")},
}
BASELINES = ("cv", "cv-sampled")


def selects() -> tuple[str, ...]:
    """Every N = 200 -> 20 selection of the paper's sampler: per-agent k-means and the scene-level ones (not the
    learned reducer's, whose N and steps are chosen per model: ``lrvq evaluate --select learned``)."""
    from lrvq.sampling import LEARNED, SCENE_COHERENT

    return tuple(s for s in SCENE_COHERENT if s != "none" and s not in LEARNED)


def is_complete(path: Path, agents: int, limit: int | None, lrvq_file: bool = False) -> bool:
    """A readable results file on exactly these scenes (the whole split unless ``limit``); an
    lrvq file must also record whether its samples are scene-coherent (older ones paired
    unrelated per-agent samples in their joint columns, and their uniform draw was per agent)."""
    try:
        r = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    extra = r.get("extra", {})
    return (r.get("num_agents") == agents and extra.get("limit") == limit
            and (not lrvq_file or "coherent" in extra))


def score_lrvq(key: str, scenes, names: dict[str, Path], steps: int | None, seed: int, limit: int | None,
               work: Path) -> None:
    """Every missing lrvq file of one dataset: the N = 200 selections (from one draw where the
    package scores several selections at once) and N = K = 20, each resumable from ``work``."""
    model = lrvq.load(key)
    common = dict(k=20, steps=steps, seed=seed, diagnostics=True, dataset=key, extra={"limit": limit}, progress=True)
    many = [s for s in names if s != "n20"]
    if many:
        resume = work / f"{key}_lrvq_{'+'.join(many)}.progress.pt"
        for s, r in zip(many, lrvq.evaluate_selections(model, scenes, samples=200, selects=many,
                                                       resume=resume, **common)):
            r.to_json(names[s])
        resume.unlink(missing_ok=True)  # none when the split had no scenes
    if "n20" in names:
        resume = work / f"{key}_lrvq_n20.progress.pt"
        lrvq.evaluate(model, scenes, samples=20, select="none", resume=resume, **common).to_json(names["n20"])
        resume.unlink(missing_ok=True)  # none when the split had no scenes


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--datasets", nargs="+", default=list(DATASETS), choices=list(DATASETS))
    p.add_argument("--steps", type=int, default=None, help="reverse steps (default: each model's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--limit", type=int, default=None, help="first N test scenes: checks only")
    p.add_argument("--out-dir", default="docs/results")
    p.add_argument("--work-dir", default="runs/rescore-progress",
                   help="progress files of unfinished evaluations (continued from on the next run)")
    p.add_argument("--force", action="store_true", help="rescore files that are already complete")
    args = p.parse_args()
    out = Path(args.out_dir)
    if args.limit is not None and out.resolve() == (ROOT / "docs" / "results").resolve():
        p.error("--limit would overwrite the whole-split files in docs/results: pass --out-dir")
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    for key in args.datasets:
        spec = DATASETS[key]
        scenes = lrvq.load_dataset(spec, "test")
        if args.limit is not None:
            scenes = scenes.subset(range(min(args.limit, len(scenes))))
        agents = scenes.num_agents
        tag = spec.replace(":", "-")
        lrvq_files = {s: out / f"{key}_lrvq_{s}.json" for s in (*selects(), "n20")}
        base_files = {m: out / f"baseline_{tag}_{m}.json" for m in BASELINES}
        todo = {s: f for s, f in lrvq_files.items() if args.force or not is_complete(f, agents, args.limit, True)}
        t0 = time.perf_counter()
        print(f"{key}: scoring {agents} agents in {len(scenes)} scenes ({len(todo)} lrvq files to write)", flush=True)
        if todo:
            work = Path(args.work_dir) / ("whole" if args.limit is None else f"limit{args.limit}")
            score_lrvq(key, scenes, todo, args.steps, args.seed, args.limit, work)
        for m, f in base_files.items():
            if args.force or not is_complete(f, agents, args.limit):
                lrvq.evaluate(m, scenes, k=20, seed=args.seed, dataset=spec, extra={"limit": args.limit},
                              progress=True).to_json(f)
        done = "all complete, skipped" if not todo else f"{len(todo)} lrvq files"
        print(f"{key}: {agents} agents in {len(scenes)} scenes, {done}, {time.perf_counter() - t0:.1f} s",
              flush=True)
    print(f"total {time.perf_counter() - start:.1f} s for {', '.join(args.datasets)}")


if __name__ == "__main__":
    main()
