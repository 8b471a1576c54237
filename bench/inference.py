"""Inference time of a trained forecaster on SDD test scenes, this checkout's sampler against a
previous commit's (default e93f23b, the sampler before the speed-up), measured in ONE run.

The two samplers run in separate worker processes (the previous commit's ``src/`` is taken with
``git archive`` into a temporary folder), alternating old/new ``--repeats`` times so that a
busy machine slows both alike; the report gives the median seconds per agent-trajectory of each
and their ratio, with the ADE20/FDE20 of each on the same scenes (fixed seed). Both samplers run
the same weights, the previous commit's shipped model (the previous code cannot read the newer
configs), so the ADE columns compare samplers, not models; the current shipped model gets one
extra timing row with the new sampler (``current_model``). Settings:
N = 200 -> K = 20 (k-means) at ``--steps`` reverse steps, N = K = 20 at ``--steps``, and
200 -> 20 at 100 steps (on the first ``--scenes-100`` scenes: it is 10x dearer); the previous
sampler runs the first two at its own default (``--baseline-steps``, 10), the new one at
``--steps`` (default: the model's, chosen on validation by bench/steps_sweep.py). Also the
denoiser's FLOPs per agent-guess-step (matmuls, counted by ``torch.utils.flop_counter``) and
the FLOP/s this achieves. The original authors' code on this machine: about 4.6 s per agent
for 200 -> 20 at 100 steps, 0.55 s for 20 samples. Writes bench/results/inference.json.

    python bench/inference.py --checkpoint sdd --threads 2 [--scenes 30] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORIGINAL_S_PER_AGENT = {(200, 100): 1240 / 271, (20, 100): 0.55}


def worker(spec: dict) -> list[dict]:
    """Run every setting of ``spec`` once with whichever ``lrvq`` is on the path; time only the
    evaluation (not the imports or the model and data loading)."""
    import torch

    torch.set_num_threads(spec["threads"])
    try:  # the public API (after it landed) ...
        import lrvq

        load, test = (lambda c: lrvq.load(c).model), lrvq.load_dataset("sdd", "test", data_dir=spec["data_dir"])
    except AttributeError:  # ... or the previous commit's internals
        from lrvq.data import load_dataset
        from lrvq.training.prior_stage import load_forecaster
        from lrvq.checkpoints import resolve_checkpoint

        load, test = (lambda c: load_forecaster(resolve_checkpoint(c))[0]), load_dataset("sdd", "test", data_dir=spec["data_dir"])
    from lrvq.evaluation.report import evaluate_predictor
    from lrvq.models.lrvq import ForecastPredictor

    models: dict = {}
    rows = []
    for run in spec["runs"]:
        model = models.get(run["checkpoint"]) or models.setdefault(run["checkpoint"], load(run["checkpoint"]))
        scenes = test.subset(list(range(min(run["scenes"], len(test)))))
        predictor = ForecastPredictor(model, run["samples"], run["select"], run["steps"])
        start = time.perf_counter()
        r = evaluate_predictor(predictor, scenes, 20, dataset="sdd", batch_size=64, seed=0, progress=False)
        sec = time.perf_counter() - start
        rows.append({**run, "agents": scenes.num_agents, "seconds": sec,
                     "ade20": r["horizons"]["4.8"]["ade"], "fde20": r["horizons"]["4.8"]["fde"]})
    return rows


def previous_sources(commit: str, into: Path) -> Path:
    """``src/`` of ``commit`` (git archive: no worktree, nothing written to the repository)."""
    tar = into / "src.tar"
    with open(tar, "wb") as f:
        subprocess.run(["git", "-C", str(ROOT), "archive", commit, "src"], stdout=f, check=True)
    with tarfile.open(tar) as t:
        t.extractall(into, filter="data")
    return into / "src"


def run_worker(src: Path, spec: dict) -> list[dict]:
    env = {**os.environ, "PYTHONPATH": str(src), "OMP_NUM_THREADS": str(spec["threads"])}
    out = subprocess.run([sys.executable, __file__, "--worker", json.dumps(spec)], env=env,
                         capture_output=True, text=True, cwd=ROOT)
    if out.returncode:
        raise RuntimeError(f"worker on {src} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def denoiser_flops(checkpoint: str, steps: int) -> dict:
    """Matmul FLOPs of one reverse step per agent-guess (this checkout's sampler), counted by
    torch's FlopCounterMode on a real SDD batch."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    import lrvq
    from lrvq.models.blocks import AgentLayout

    model = lrvq.load(checkpoint).model
    batch = next(iter(lrvq.load_dataset("sdd", "test").subset(list(range(8))).batches(8)))
    layout = AgentLayout(batch.agent_mask)
    h = layout.pack(model.vqvae.encode_context(batch.past, layout))
    S = 50
    rep, source = layout.repeat(S, agent_major=True)
    x = torch.full((rep.N, model.vqvae.future_len), model.diffusion.mask_index, dtype=torch.long)
    with torch.no_grad():
        folded = model.denoiser.fold_context(h.index_select(0, source[::S]))
        with FlopCounterMode(display=False) as counter:
            model.denoiser.forward_samples(x, steps, folded, rep)
    return {"flops_per_agent_guess_step": counter.get_total_flops() / rep.N}


def denoiser_flop(run: dict, per_guess_step: float) -> float:
    """Denoiser matmul FLOPs per agent of one run: S guesses x steps, except the first step, which
    runs one row per agent (every guess starts all-[MASK], see ``LRVQ.sample_codes``)."""
    S, steps = run["samples"], run["steps"]
    return per_guess_step * (S * (steps - 1) + 1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default="sdd")
    p.add_argument("--scenes", type=int, default=30, help="first N SDD test scenes")
    p.add_argument("--scenes-100", type=int, default=10, help="first N scenes for the 100-step run")
    p.add_argument("--steps", type=int, nargs="+", default=None,
                   help="reverse steps of the new sampler, one row each (default: the model's)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=3, help="old/new alternations (medians reported)")
    p.add_argument("--baseline", default="e93f23b", help="commit whose sampler is compared")
    p.add_argument("--baseline-steps", type=int, default=10,
                   help="reverse steps of the previous sampler's rows (its shipped default: 10)")
    p.add_argument("--data-dir", default=None)
    p.add_argument("--output", default="bench/results/inference.json")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return
    sys.path.insert(0, str(ROOT / "src"))  # this checkout's lrvq, whatever is installed
    import lrvq
    from lrvq.evaluation.report import machine

    steps = args.steps or [lrvq.load(args.checkpoint).model.sample_steps]
    with tempfile.TemporaryDirectory() as tmp:
        sides = {"previous": previous_sources(args.baseline, Path(tmp)), "new": ROOT / "src"}
        # both samplers run the SAME weights: the previous commit's shipped model (the previous
        # code cannot read newer configs), so the ADE columns compare samplers, not models;
        # the current shipped model gets one extra timing row (new sampler only)
        shared = str(sides["previous"] / "lrvq" / "weights" / f"{args.checkpoint}.safetensors")
        if not Path(shared).is_file():
            shared = args.checkpoint
        runs = [dict(samples=200, select="kmeans", steps=s, scenes=args.scenes, checkpoint=shared) for s in steps]
        runs += [dict(samples=20, select="none", steps=steps[0], scenes=args.scenes, checkpoint=shared),
                 dict(samples=200, select="kmeans", steps=100, scenes=args.scenes_100, checkpoint=shared)]
        current = dict(samples=200, select="kmeans", steps=steps[0], scenes=args.scenes, checkpoint=args.checkpoint)

        def previous(run: dict) -> dict:  # the previous sampler at ITS default steps (100 stays 100)
            return {**run, "steps": run["steps"] if run["steps"] == 100 else args.baseline_steps}

        old_runs = list({json.dumps(previous(r), sort_keys=True): previous(r) for r in runs}.values())
        base = dict(threads=args.threads, data_dir=args.data_dir)
        specs = {"previous": {**base, "runs": old_runs}, "new": {**base, "runs": runs + [current]}}
        times: dict[str, list[list[float]]] = {"previous": [], "new": []}
        last: dict[str, list[dict]] = {}
        load = []
        for i in range(args.repeats):
            order = ["previous", "new"] if i % 2 == 0 else ["new", "previous"]
            for side in order:
                load.append(os.getloadavg()[0])
                rows = run_worker(sides[side], specs[side])
                times[side].append([r["seconds"] for r in rows])
                last[side] = rows
                print(side, [(r["samples"], r["steps"], round(r["seconds"] / r["agents"], 4), round(r["ade20"], 3))
                             for r in rows], flush=True)
    results = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {args.threads} threads, {machine()['cpu']}",
        "date": time.strftime("%Y-%m-%d %H:%M"), "checkpoint": args.checkpoint,
        "compared_on": f"the previous commit's shipped {args.checkpoint} weights (both samplers)",
        "baseline_commit": args.baseline, "repeats": args.repeats,
        "load_average_1min": {"min": min(load), "median": statistics.median(load), "max": max(load)},
        "runs": [],
    }
    flops = denoiser_flops(args.checkpoint, steps[0])
    results.update(flops)
    for j, run in enumerate(runs):
        o = old_runs.index(previous(run))
        old = statistics.median(t[o] for t in times["previous"])
        new = statistics.median(t[j] for t in times["new"])
        agents = last["new"][j]["agents"]
        label = f"{args.baseline}:src/lrvq/weights/{args.checkpoint}.safetensors" if run["checkpoint"] != args.checkpoint else args.checkpoint
        row = {**run, "checkpoint": label, "previous_steps": previous(run)["steps"], "agents": agents,
               "previous_s_per_agent": round(old / agents, 4), "new_s_per_agent": round(new / agents, 4),
               "speedup": round(old / new, 2),
               "previous_ade20_fde20": [round(last["previous"][o][k], 3) for k in ("ade20", "fde20")],
               "new_ade20_fde20": [round(last["new"][j][k], 3) for k in ("ade20", "fde20")],
               "new_denoiser_gflop_per_s": round(denoiser_flop(run, flops["flops_per_agent_guess_step"]) * agents / new / 1e9, 1)}
        original = ORIGINAL_S_PER_AGENT.get((run["samples"], run["steps"]))
        if original:
            row["speedup_vs_original"] = round(original * agents / new, 1)
        results["runs"].append(row)
        print(row)
    new = statistics.median(t[len(runs)] for t in times["new"])
    agents = last["new"][len(runs)]["agents"]
    results["current_model"] = {**current, "agents": agents, "new_s_per_agent": round(new / agents, 4),
                                "new_ade20_fde20": [round(last["new"][len(runs)][k], 3) for k in ("ade20", "fde20")]}
    print("current shipped model, new sampler:", results["current_model"])
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(results, indent=2) + "\n")
    print(f"written {args.output}")


if __name__ == "__main__":
    main()
