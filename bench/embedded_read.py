"""Time the first read of an embedded dataset two ways: straight from its xz files (what lrvq
does) and unpacked into a folder first (the alternative), each in a fresh process with an empty
cache, so what is timed is what a user's first main job pays.

    python bench/embedded_read.py [--runs 5] [--output bench/results/embedded_read.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from time_readme_commands import cpu_model  # noqa: E402

STRAIGHT = """
import time; t = time.perf_counter()
from lrvq.data import load_dataset
load_dataset({spec!r}, {split!r})
print(time.perf_counter() - t)
"""
UNPACKED = """
import time; t = time.perf_counter()
from lrvq.data.sources import export_dataset
from lrvq.data import load_dataset
export_dataset({kind!r}, {folder!r})
load_dataset({spec!r}, {split!r}, data_dir={folder!r})
print(time.perf_counter() - t)
"""


def _time(code: str, cache: Path) -> float:
    env = {"LRVQ_CACHE": str(cache), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--output", type=Path, default=Path("bench/results/embedded_read.json"))
    args = parser.parse_args(argv)
    rows = []
    for spec, split, kind in (("sdd", "test", "sdd"), ("sdd", "train", "sdd"), ("ethucy:univ", "test", "ethucy")):
        times = {"straight": [], "unpacked": []}
        for _ in range(args.runs):
            for how in times:
                with tempfile.TemporaryDirectory() as tmp:
                    code = (STRAIGHT if how == "straight" else UNPACKED).format(
                        spec=spec, split=split, kind=kind, folder=str(Path(tmp) / "data"))
                    times[how].append(_time(code, Path(tmp) / "cache"))
        row = {"dataset": spec, "split": split, **{f"{how}_median_s": round(statistics.median(t), 4)
                                                   for how, t in times.items()}, "runs": args.runs}
        rows.append(row)
        print(row)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    cpu = cpu_model(Path("/proc/cpuinfo").read_text()) if Path("/proc/cpuinfo").is_file() else platform.machine()
    args.output.write_text(json.dumps({"command": "python bench/embedded_read.py", "cpu": cpu, "rows": rows},
                                      indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
