"""Time the README's two commands as a new user runs them: whole processes, from a fresh clone.

Each run clones this repository's committed HEAD into a new, empty temporary folder (no venv, no
cache, no results, no data folder anywhere above it: what a user starts from; lrvq's cache goes
to a new empty folder too), and runs the command with ``bash -c`` in the clone, timing the whole
process. ``--shared DIR`` links a data folder beside the clone as ``../shared`` instead. The commands are the README's first two
```bash blocks (the main job, then the tests), each run ``--repeats`` times (default 3).
Writes ``docs/results/readme_times.json`` (median, min and max wall seconds per command, the
CPU model from /proc/cpuinfo, cores, load average before each run, commit, date), which
``bench/write_results.py`` puts into the README. Run it on a quiet machine:

    python bench/time_readme_commands.py            # both commands, 3 runs each (about an hour)
    python bench/time_readme_commands.py --only tests
    python bench/time_readme_commands.py --command main='sleep 1' --repeats 2 --output runs/t.json

A failing run stops the script with its exit code and the tail of its output; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("main", "tests")


def readme_commands(text: str) -> dict[str, str]:
    """The README's first two ```bash blocks: ``{"main": ..., "tests": ...}`` (one command line each)."""
    blocks = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    if len(blocks) < 2:
        raise ValueError(f"README.md has {len(blocks)} ```bash block(s); expected the main job and the tests first")
    out = {}
    for name, block in zip(NAMES, blocks):
        lines = [line for line in block.strip().splitlines() if line.strip() and not line.startswith("#")]
        if len(lines) != 1:
            raise ValueError(f"README.md's {name} block should be one command line, has {len(lines)}")
        out[name] = lines[0].strip()
    return out


def cpu_model(cpuinfo: str) -> str:
    """The ``model name`` of /proc/cpuinfo (the first one), or ``unknown``."""
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and value.strip():
            return value.strip()
    return "unknown"


def summarise(seconds: list[float]) -> dict:
    return {"seconds": [round(s, 1) for s in seconds], "median_s": round(statistics.median(seconds), 1),
            "min_s": round(min(seconds), 1), "max_s": round(max(seconds), 1)}


def run_once(command: str, source: Path, shared: Path | None, timeout: float | None = None) -> tuple[float, int, str]:
    """Clone ``source`` (committed HEAD only) into a fresh folder (with ``shared`` linked beside it
    as ../shared when given), run ``command`` there with an empty user cache: (wall seconds of the
    command, exit code, output tail)."""
    with tempfile.TemporaryDirectory(prefix="lrvq-time-") as tmp:
        clone = Path(tmp) / "lrvq"
        subprocess.run(["git", "clone", "--quiet", "--no-hardlinks", str(source), str(clone)], check=True)
        if shared is not None:
            (Path(tmp) / "shared").symlink_to(shared.resolve())
        env = {k: v for k, v in os.environ.items() if k not in ("LRVQ_DATA", "LRVQ_CACHE", "VIRTUAL_ENV", "PYTHONPATH")}
        env["XDG_CACHE_HOME"] = str(Path(tmp) / "cache")  # a new user's empty cache (pip's own included)
        env["XDG_DATA_HOME"] = str(Path(tmp) / "data-home")
        start = time.perf_counter()
        proc = subprocess.run(["bash", "-c", command], cwd=clone, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, timeout=timeout)
        return time.perf_counter() - start, proc.returncode, proc.stdout[-3000:]


def time_commands(commands: dict[str, str], repeats: int, source: Path, shared: Path | None,
                  log=print) -> dict[str, dict]:
    """``{name: {"command", "seconds", "median_s", "min_s", "max_s", "load_average_1min"}}``; raises on a failed run."""
    out = {}
    for name, command in commands.items():
        seconds, loads = [], []
        for i in range(repeats):
            loads.append(round(os.getloadavg()[0], 2))
            wall, rc, tail = run_once(command, source, shared)
            if rc != 0:
                raise RuntimeError(f"{name}, run {i + 1}: exit code {rc}\n{tail}")
            log(f"{name}, run {i + 1}/{repeats}: {wall:.1f} s (load before {loads[-1]})")
            seconds.append(wall)
        out[name] = {"command": command, **summarise(seconds), "load_average_1min": loads}
    return out


def machine() -> dict:
    info = Path("/proc/cpuinfo")
    return {"cpu": cpu_model(info.read_text()) if info.exists() else "unknown", "cores": os.cpu_count()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--only", choices=NAMES, action="append", help="time this README command only (repeatable)")
    p.add_argument("--command", action="append", metavar="NAME=CMD", help="time CMD instead of the README's (for tests)")
    p.add_argument("--source", type=Path, default=ROOT, help="the repository to clone (its committed HEAD)")
    p.add_argument("--shared", type=Path, default=None,
                   help="a data folder to link as ../shared beside each clone (default: none, as on a new machine)")
    p.add_argument("--output", type=Path, default=ROOT / "docs" / "results" / "readme_times.json")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be at least 1")
    if args.command:
        commands = dict(item.split("=", 1) for item in args.command)
    else:
        commands = readme_commands((args.source / "README.md").read_text())
        if args.only:
            commands = {k: v for k, v in commands.items() if k in args.only}
    shared = args.shared
    head = subprocess.run(["git", "-C", str(args.source), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()
    try:
        timed = time_commands(commands, args.repeats, args.source, shared)
    except RuntimeError as e:
        print(f"time_readme_commands: {e}", file=sys.stderr)
        return 1
    for entry in timed.values():  # a later run of one command keeps the other's entry, with its own machine
        entry.update(machine(), commit=head)
    before = json.loads(args.output.read_text()) if args.output.exists() else {}
    kept = {k: v for k, v in before.get("commands", {}).items() if k not in timed} if not before.get("placeholder") else {}
    result = {"placeholder": False, "measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), **machine(),
              "commit": head, "repeats": args.repeats,
              "how": "each run: a fresh `git clone` of the commit in an empty temporary folder "
                     + (f"with {shared} linked beside it as ../shared" if shared else "with no data folder anywhere")
                     + " and an empty cache, the command run with bash -c as one process (install included), "
                       "wall seconds",
              "commands": {**kept, **timed}}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    print(f"written {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
