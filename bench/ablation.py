"""The paper's ablations at equal budget, several seeds: writes each table as Markdown.

Table 1: static vs full-rank vs low-rank codebook (ADE/FDE of K=20 at the last horizon,
200 -> 20 k-means), plus uniform selection for the low-rank model (k-means vs uniform).
Table 2: rank r of the low-rank codebook (reconstruction ADE of stage 1, code accuracy of the
prior three ways, ADE/FDE). Both tables add the joint (scene-level) ADE/FDE of scene k-means
from the same draw as the per-agent k-means numbers. Every run is ``lrvq fit`` with overrides, so an interrupted table resumes
where it stopped when rerun. Runs go in parallel, one thread each; two table commands may run
at once (each run folder is locked), and Table 2 reuses Table 1's runs at the default rank.

    python bench/ablation.py --config configs/sdd-fast.yaml --table 1 --seeds 0 1 2 \
        --epochs 20 --prior-epochs 15 --eval-limit 400 --jobs 2
    python bench/ablation.py --config configs/nfl-fast.yaml --table 2 --epochs 12 --prior-epochs 8 \
        --eval-limit 10 --set train.batch_size=16 prior.batch_size=16
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

VARIANTS = {
    1: {"static": ["model.codebook=static"], "full_rank": ["model.codebook=full_rank"],
        "low_rank": ["model.codebook=low_rank"]},
    2: {"rank4": ["model.codebook=low_rank", "model.rank=4"], "rank8": ["model.codebook=low_rank", "model.rank=8"],
        "rank16": ["model.codebook=low_rank", "model.rank=16"]},
}


def lrvq(*args: str) -> list[str]:
    return [sys.executable, "-m", "lrvq.cli", *args]


def run(cmd: list[str], log: Path) -> None:
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="PASSIVE")
    with open(log, "a") as f:
        subprocess.run(cmd, check=True, stdout=f, stderr=subprocess.STDOUT, env=env)


def folder(args, overrides: list[str]) -> str:
    """Run folder named by what the run is, so Table 2's default rank reuses Table 1's run."""
    from lrvq import Config

    m = Config.load(args.config, [*args.set, *overrides]).model
    return m.codebook if m.codebook != "low_rank" else f"low_rank_r{m.rank}"


def one(args, name: str, overrides: list[str], seed: int) -> dict:
    """One run folder; a lock file lets Table 1 and Table 2 commands run at once and share
    the default-rank runs (the second waits, then reads the first's results)."""
    out = Path(args.out) / f"{folder(args, overrides)}-s{seed}"
    if args.collect_only and not (out / "results.json").exists():
        return None  # not finished (and no folder is made for it)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".lock", "w") as lock:
        if not args.collect_only:
            fcntl.flock(lock, fcntl.LOCK_EX)
        return _one(args, out, name, overrides, seed)


SELECTS = "kmeans,kmeans-scene,uniform"  # one draw, three reductions: per agent, per scene, uniform


def _one(args, out: Path, name: str, overrides: list[str], seed: int) -> dict:
    """Train and score one run (``lrvq fit``): per-agent k-means in results.json, and from the
    same draw the scene-coherent scene k-means and uniform selections (with joint numbers) in
    results_kmeans-scene.json and results_uniform.json. A run finished before the scene-level
    selections existed gets them from one extra ``lrvq evaluate`` draw."""
    common = [f"train.seed={seed}", f"train.epochs={args.epochs}", f"prior.epochs={args.prior_epochs}",
              "train.threads=1", f"prior.select={SELECTS}", *args.set, *overrides]
    start = time.time()
    if not (out / "results.json").exists():
        run(lrvq("fit", "--config", args.config, "--out", str(out), "--no-progress", "--steps", str(args.steps),
                 *(["--eval-limit", str(args.eval_limit)] if args.eval_limit else []), *common), out / "run.log")
    res = json.loads((out / "results.json").read_text())
    row = {"name": name, "seed": seed, "seconds": round(time.time() - start, 1), "results": res}
    scene, uni = out / "results_kmeans-scene.json", out / "results_uniform.json"
    if not (scene.exists() and uni.exists()) and not args.collect_only:
        params = res["extra"]["params"]
        run(lrvq("evaluate", "--checkpoint", str(out / "prior"), "--select", "kmeans-scene,uniform",
                 "--steps", str(args.steps), "--samples", str(params["samples"]), "--k", str(res["k"]),
                 "--seed", str(seed), "--no-progress", "--threads", "1", "--output", str(out / "results_{select}.json"),
                 *(["--limit", str(args.eval_limit)] if args.eval_limit else [])), out / "run.log")
    for key, path in (("scene", scene), ("uniform", uni)):
        if path.exists():
            row[key] = json.loads(path.read_text())
    row["train_cpu_seconds"] = sum(_cpu_seconds(out / stage / "log.jsonl") for stage in ("vqvae", "prior"))
    return row


def _cpu_seconds(log: Path) -> float:
    """CPU seconds of a run's training epochs (``cpu_seconds`` in each line of its log)."""
    if not log.exists():
        return 0.0
    return sum(json.loads(line).get("cpu_seconds", 0.0) for line in log.read_text().splitlines() if line.strip())


def mean_std(xs: list[float | None]) -> str:
    """``mean ± std`` over seeds; ``-`` when a value is null (a joint metric of samples that are
    not scene-coherent, e.g. per-agent k-means)."""
    if any(x is None for x in xs):
        return "-"
    if len(xs) == 1:
        return f"{xs[0]:.3f}"
    return f"{statistics.mean(xs):.3f} ± {statistics.stdev(xs):.3f}"


def table(args, rows: list[dict]) -> str:
    first = rows[0]["results"]
    h = max(first["horizons"], key=float)
    unit = first["unit"]
    lines = [
        f"Dataset `{first['dataset']}`, test split ({'first ' + str(args.eval_limit) + ' scenes, ' if args.eval_limit else ''}"
        f"{first['num_agents']} agents), {len({r['seed'] for r in rows})} seeds (mean ± std), budget "
        f"{args.epochs} + {args.prior_epochs} epochs{' (' + ', '.join(args.set) + ')' if args.set else ''}, {args.steps} reverse steps, K = {first['k']} of "
        f"N = {first['extra']['params']['samples']}. ADE/FDE: per-agent minADE/minFDE of per-agent k-means "
        f"(the paper's protocol); joint ADE/FDE: scene-level minimum (one sample index for every agent "
        f"of a scene) of scene k-means (`kmeans-scene`) from the same draw; at {h} s in {unit}.",
        "",
    ]
    names = list(dict.fromkeys(r["name"] for r in rows))

    def joint(rs: list[dict], key: str, metric: str) -> str:
        return mean_std([r[key]["horizons"][h][metric] if key in r else None for r in rs])

    if args.table == 1:
        lines += ["| codebook | ADE | FDE | joint ADE | joint FDE | recon ADE |", "|---|---|---|---|---|---|"]
    else:
        lines += ["| rank | recon ADE | code acc. (sampled chain, the authors' way) | code acc. (from all-[MASK]) "
                  "| code acc. (random step) | ADE | FDE | joint ADE | joint FDE |", "|---|---|---|---|---|---|---|---|---|"]
    for name in names:
        rs = [r for r in rows if r["name"] == name]
        get = lambda key: [r["results"]["horizons"][h][key] for r in rs]  # noqa: E731
        rec = [r["results"]["extra"]["reconstruction"]["recon_ade"] for r in rs]
        js = f"{joint(rs, 'scene', 'joint_ade')} | {joint(rs, 'scene', 'joint_fde')}"
        if args.table == 1:
            lines.append(f"| {name} | {mean_std(get('ade'))} | {mean_std(get('fde'))} | {js} | {mean_std(rec)} |")
        else:
            acc_m = [r["results"]["extra"]["prior"]["acc_masked"] for r in rs]
            acc = [r["results"]["extra"]["prior"]["acc"] for r in rs]
            acc_c = [r["results"]["extra"]["prior"].get("acc_chain") for r in rs]
            lines.append(f"| {name[4:]} | {mean_std(rec)} | {mean_std(acc_c)} | {mean_std(acc_m)} | {mean_std(acc)} | {mean_std(get('ade'))} | {mean_std(get('fde'))} | {js} |")
    if args.table == 1:
        uni = [r for r in rows if r["name"] == "low_rank" and "uniform" in r]
        if uni:
            u = lambda metric: mean_std([r["uniform"]["horizons"][h][metric] for r in uni])  # noqa: E731
            lines.append(f"| low_rank, uniform {first['k']} of {first['extra']['params']['samples']} | {u('ade')} | {u('fde')} | "
                         f"{u('joint_ade')} | {u('joint_fde')} | |")
    if any("scene" not in r for r in rows):
        lines += ["", "Joint `-`: a run without its scene k-means results (per-agent k-means samples are not "
                  "scene-coherent, so they have no joint number)."]
    train_min = sum(r.get("train_cpu_seconds", 0.0) for r in rows) / 60
    score_min = sum(r["results"]["extra"]["seconds"] for r in rows) / 60
    lines += ["", f"Compute: {len(rows)} runs, {train_min:.0f} CPU-minutes of training (both stages, one thread "
              f"each) and {score_min:.0f} minutes of scoring (the 200-guess draws; wall time on one thread, longer where "
              "a run shared its core)."]
    lines += ["", "Command: `python bench/ablation.py " + " ".join(_command_args(sys.argv[1:])) + "`"]
    return "\n".join(lines) + "\n"


def _command_args(argv: list[str]) -> list[str]:
    """The command line to quote: without --collect-only, and without --out / --markdown (where
    files go, not what is computed)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ("--out", "--markdown"):
            skip = True
        elif a != "--collect-only" and not a.startswith(("--out=", "--markdown=")):
            out.append(a)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", required=True)
    p.add_argument("--table", type=int, choices=(1, 2), required=True)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--prior-epochs", type=int, default=15)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--eval-limit", type=int, default=None)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="config overrides for every run (e.g. train.batch_size=16)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--name", default=None,
                   help="name of this table's runs (default: the config's name; e.g. sdd-fast-nodc for a --set variant)")
    p.add_argument("--out", default=None, help="runs folder (default: runs/ablation/<name>)")
    p.add_argument("--collect-only", action="store_true", help="only tabulate the runs that have finished")
    p.add_argument("--markdown", default=None, help="table file (default: docs/ablation_<name>_table<N>.md)")
    args = p.parse_args()
    stem = args.name or Path(args.config).stem
    args.out = args.out or f"runs/ablation/{stem}"
    args.markdown = args.markdown or f"docs/ablation_{stem}_table{args.table}.md"
    jobs = [(name, ov, seed) for seed in args.seeds for name, ov in VARIANTS[args.table].items()]
    with ThreadPoolExecutor(args.jobs) as pool:
        rows = [r for r in pool.map(lambda j: one(args, *j), jobs) if r is not None]
    if not rows:
        sys.exit("no finished runs to tabulate")
    text = table(args, rows)
    Path(args.markdown).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
