"""Stage-1 training throughput: forward + backward + AdamW step, whole epochs of real batches.

Measures the training loop the way the original authors' code is timed (one SDD epoch of
8,494 agent-trajectories, batch 256 scenes, d_model 64, low-rank r = 8, 2 threads) and the
same for the NBA sizes (batch 64 scenes of 11 agents, 10 + 20 steps; real nba-cle windows, or
synthetic ones of that shape when absent). Writes bench/results/train_throughput.json.

    python bench/train_throughput.py [--threads 2] [--epochs 3] [--data-dir DIR]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from lrvq import Config, load_dataset
from lrvq.data import DataError, SceneSet, bucketed_order, dataset_info, pack_scenes, rotate_scenes
from lrvq.training import VQVAEStage

ORIGINAL_SDD_AGENTS_PER_S = 8494 / 23.4  # authors' code, this machine, SDD settings


def epoch_throughput(cfg: Config, scenes: SceneSet, epochs: int) -> dict:
    stage = VQVAEStage(cfg, scenes.info)
    model = stage.model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.train.lr, betas=cfg.train.betas, foreach=True)
    counts = scenes.scenes.agent_mask.sum(1)
    times = []
    for epoch in range(epochs + 1):  # epoch 0 warms up
        gen = torch.Generator().manual_seed(epoch)
        start = time.perf_counter()
        for chunk in bucketed_order(torch.arange(len(scenes)), counts, cfg.train.batch_size, gen):
            batch = rotate_scenes(scenes.scenes.select(chunk), cfg.train.rotation_deg, gen)
            loss, _ = stage.train_loss(model, batch, progress=0.5)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        if epoch:
            times.append(time.perf_counter() - start)
    sec = statistics.median(times)
    return {"epoch_seconds_median": round(sec, 3), "epoch_seconds": [round(t, 3) for t in times],
            "scenes": len(scenes), "agents": scenes.num_agents,
            "scenes_per_s": round(len(scenes) / sec, 1), "agents_per_s": round(scenes.num_agents / sec, 1)}


def nba_scenes(data_dir: str | None) -> tuple[SceneSet, str]:
    try:
        return load_dataset("nba-cle", "train", data_dir=data_dir), "nba-cle train (real)"
    except DataError:
        info = dataset_info("nba")
        rng = np.random.default_rng(0)
        xy = np.cumsum(rng.normal(size=(1547, 11, 30, 2)) * 0.3, axis=2).astype(np.float32)
        return SceneSet(pack_scenes(xy[:, :, :10], xy[:, :, 10:], info), "synthetic"), "synthetic, NBA shape"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--epochs", type=int, default=3, help="timed epochs per setting (median reported)")
    p.add_argument("--data-dir", default=None)
    p.add_argument("--output", default="bench/results/train_throughput.json")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    results = {"machine": f"{platform.machine()}, {torch.get_num_threads()} threads, torch {torch.__version__}",
               "date": time.strftime("%Y-%m-%d"), "settings": {}}
    sdd = load_dataset("sdd", "train", data_dir=args.data_dir)
    cfg = Config.load("configs/sdd.yaml", ["train.batch_size=256", "model.rank=8"])
    r = epoch_throughput(cfg, sdd, args.epochs)
    r["ratio_to_original"] = round(r["agents_per_s"] / ORIGINAL_SDD_AGENTS_PER_S, 2)
    r["original_agents_per_s"] = round(ORIGINAL_SDD_AGENTS_PER_S, 1)
    results["settings"]["sdd: batch 256, d 64, low-rank r 8"] = r
    print("sdd", r)
    nba, source = nba_scenes(args.data_dir)
    cfg = Config.load("configs/nba.yaml", ["train.batch_size=64"])
    r = epoch_throughput(cfg, nba, args.epochs)
    r["data"] = source
    results["settings"]["nba: batch 64, d 64, low-rank r 8"] = r
    print("nba", r)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(results, indent=2) + "\n")
    print(f"written {args.output}")


if __name__ == "__main__":
    main()
