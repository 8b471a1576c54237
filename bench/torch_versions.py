"""The test suite and a sampled SDD evaluation on several torch versions, side by side.

Each ``--python`` is the interpreter of a venv with lrvq installed from this checkout
(``pip install -e .``) and one torch version. For each: the torch version, optionally the test
suite (``python -m pytest -q``, its summary line), and ``lrvq evaluate --checkpoint sdd --limit 200
--seed S`` for every seed (one thread), whose per-agent minADE/minFDE at 4.8 s are recorded. The
file says whether each seed's numbers are identical across the versions and, per version, the
spread over the seeds (what a difference across versions would have to be measured against).

    python bench/torch_versions.py --python .venv/bin/python --python ~/venv214/bin/python --tests
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], env: dict) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)


def measure(python: str, seeds: list[int], limit: int, tests: bool, log=print) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}
    env.pop("LRVQ_DATA", None)
    version = _run([python, "-c", "import torch; print(torch.__version__)"], env).stdout.strip()
    out = {"venv": Path(python).parent.parent.name, "torch": version, "evaluations": []}  # no machine's paths
    if tests:
        start = time.perf_counter()
        p = _run([python, "-m", "pytest", "-o", "addopts=--import-mode=importlib", "-q", "-p", "no:cacheprovider"], env)
        lines = [line for line in p.stdout.strip().splitlines() if line.strip()]
        out["tests"] = {"rc": p.returncode, "summary": lines[-1] if lines else "",
                        "seconds": round(time.perf_counter() - start, 1)}
        log(f"torch {version}: tests rc {p.returncode}: {out['tests']['summary']}")
    lrvq = str(Path(python).with_name("lrvq"))
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            result = Path(tmp) / "r.json"
            p = _run([lrvq, "evaluate", "--checkpoint", "sdd", "--limit", str(limit), "--seed", str(seed),
                      "--threads", "1", "--no-progress", "--output", str(result)], {**env, "LRVQ_CACHE": tmp})
            if p.returncode != 0:
                raise RuntimeError(f"torch {version}, seed {seed}: exit code {p.returncode}\n{p.stderr[-2000:]}")
            h = json.loads(result.read_text())["horizons"]["4.8"]
        out["evaluations"].append({"seed": seed, "ade": h["ade"], "fde": h["fde"]})
        log(f"torch {version}, seed {seed}: {h['ade']:.4f} / {h['fde']:.4f} px")
    for key in ("ade", "fde"):
        values = [e[key] for e in out["evaluations"]]
        out[f"{key}_seed_spread"] = {"min": min(values), "max": max(values), "mean": statistics.mean(values),
                                     "std": statistics.stdev(values) if len(values) > 1 else 0.0}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python", action="append", required=True, help="a venv's interpreter (repeat)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--limit", type=int, default=200)
    parser.add_argument("--tests", action="store_true", help="also run the test suite with each")
    parser.add_argument("--output", type=Path, default=ROOT / "bench" / "results" / "torch_versions.json")
    args = parser.parse_args(argv)
    versions = [measure(p, args.seeds, args.limit, args.tests) for p in args.python]
    identical = {str(s): len({(v["evaluations"][i]["ade"], v["evaluations"][i]["fde"]) for v in versions}) == 1
                 for i, s in enumerate(args.seeds)}
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    probe = "from lrvq.data import data_source\ntry:\n    data_source('nfl')\n    print(1)\nexcept Exception:\n    print(0)"
    found = _run([args.python[0], "-c", probe], dict(os.environ)).stdout.strip() == "1"
    result = {"measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "commit": head,
              "external_data_found": found,  # False: the NFL and nba-cle tests skipped
              "command": f"lrvq evaluate --checkpoint sdd --limit {args.limit} --seed S --threads 1",
              "identical_across_versions": identical, "versions": versions}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=1) + "\n")
    print(f"written {args.output}; identical across versions: {identical}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
