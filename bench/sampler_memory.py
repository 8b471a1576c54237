"""What the sampler's two memory changes buy, per dataset, on this checkout's code.

Variants, each in its own process (glibc settings are per process): ``plain`` (glibc's default
mmap/trim behaviour, one denoiser call per sampling group), ``keep-memory`` (lrvq.memory's
mallopt settings) and ``keep-memory+parts`` (also denoiser calls of at most
``LRVQ.chunk_tokens`` token rows: the shipped behaviour). Times ``LRVQ.sample_codes`` (the
reverse chain, N = 200 guesses, each model's default steps) on the first ``--scenes`` test
scenes of each dataset, median of ``--repeats``, and checks that every variant draws the same
codes. Writes bench/results/sampler_memory.json.

    python bench/sampler_memory.py --datasets sdd nfl nba-cle --scenes 2 --threads 1
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {"plain": ("0", False), "keep-memory": ("1", False), "keep-memory+parts": ("1", True)}


def worker(spec: dict) -> dict:
    import hashlib

    import torch

    import lrvq

    torch.set_num_threads(spec["threads"])
    model = lrvq.load(spec["dataset"]).model
    if not spec["parts"]:
        model.chunk_tokens = 1 << 40
    test = lrvq.load_dataset(spec["dataset"], "test")
    batch = next(test.subset(list(range(spec["scenes"]))).batches(spec["scenes"]))
    times = []
    for _ in range(spec["repeats"]):
        start = time.perf_counter()
        codes = model.sample_codes(batch.past, batch.agent_mask, 200, None, torch.Generator().manual_seed(0))[0]
        times.append(time.perf_counter() - start)
    return {"agents": int(batch.agent_mask.sum()), "steps": model.sample_steps, "seconds": times,
            "codes_sha1": hashlib.sha1(codes.numpy().tobytes()).hexdigest()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--datasets", nargs="+", default=["sdd", "nfl", "nba-cle"])
    p.add_argument("--scenes", type=int, default=2)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--output", default="bench/results/sampler_memory.json")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return
    rows = []
    for dataset in args.datasets:
        row = {"dataset": dataset, "scenes": args.scenes}
        for name, (keep, parts) in VARIANTS.items():
            spec = dict(dataset=dataset, scenes=args.scenes, repeats=args.repeats, threads=args.threads, parts=parts)
            env = {**os.environ, "LRVQ_KEEP_MEMORY": keep, "OMP_NUM_THREADS": str(args.threads),
                   "PYTHONPATH": str(ROOT / "src")}
            out = subprocess.run([sys.executable, __file__, "--worker", json.dumps(spec)], env=env,
                                 capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            row.update(agents=r["agents"], steps=r["steps"])
            row[name] = round(statistics.median(r["seconds"]) / r["agents"], 4)
            row.setdefault("codes_sha1", set()).add(r["codes_sha1"])
        row["same_codes"] = len(row.pop("codes_sha1")) == 1
        row["speedup"] = round(row["plain"] / row["keep-memory+parts"], 2)
        print(row, flush=True)
        rows.append(row)
    result = {"machine": f"{os.cpu_count()} cores, {args.threads} threads", "load_average_1min": os.getloadavg()[0],
              "date": time.strftime("%Y-%m-%d %H:%M"), "unit": "seconds per agent (reverse chain only)", "rows": rows}
    Path(args.output).write_text(json.dumps(result, indent=2) + "\n")
    print(f"written {args.output}")


if __name__ == "__main__":
    main()
