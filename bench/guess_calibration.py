"""How far the truth lies from a forecaster's guesses, against how far one guess lies from the others.

If the prior were calibrated, the true future would be one more draw from it: its distance to
the nearest of the other guesses (and to the nearest of their K k-means centroids) would match a
held-out guess's. A gap says the guesses miss the truth in a way no guess-only reduction can see,
which is what a trained reducer may learn. Reads the guesses a reducer run drew
(``<run>/guesses``, ``lrvq train reducer``), so it costs no sampling:

    python bench/guess_calibration.py sdd runs/sdd-attend-e150 --split val --out docs/results/sdd_guess_calibration.json

Distances are ADE over the whole future (the data's unit): ``truth_nearest`` the truth to the
nearest of guesses 2..N, ``guess_nearest`` guess 1 to the nearest of guesses 2..N, and the same to
the K k-means centroids of guesses 2..N (``*_kmeans``); averaged over the split's cached agents.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import torch  # noqa: E402

from lrvq.config import Config  # noqa: E402
from lrvq.sampling import select  # noqa: E402
from lrvq.training.reducer_stage import GuessBank, ReducerStage  # noqa: E402


def calibration(bank: GuessBank, k: int = 20, seed: int = 0) -> dict[str, float]:
    sums = {"truth_nearest": 0.0, "guess_nearest": 0.0, "truth_kmeans": 0.0, "guess_kmeans": 0.0}
    for batch in bank.scenes.batches(64):
        g, y = bank.for_batch(batch)[batch.agent_mask], batch.future[batch.agent_mask]  # (P, N, T, 2), (P, T, 2)

        def nearest(a, c):  # ADE of each of a (P, T, 2) to the nearest of c (P, M, T, 2)
            return (a[:, None] - c).norm(dim=-1).mean(-1).min(-1).values.sum()

        rest = g[:, 1:]
        cent = select(rest[None], k, "kmeans", torch.Generator().manual_seed(seed))[0]
        sums["truth_nearest"] += float(nearest(y, rest))
        sums["guess_nearest"] += float(nearest(g[:, 0], rest))
        sums["truth_kmeans"] += float(nearest(y, cent))
        sums["guess_kmeans"] += float(nearest(g[:, 0], cent))
    n = max(bank.scenes.num_agents, 1)
    return {key: v / n for key, v in sums.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", help="the forecaster the run drew its guesses from (as given to lrvq train reducer)")
    ap.add_argument("run", help="the reducer run folder holding guesses/")
    ap.add_argument("--split", choices=("fit", "val"), default="val")
    ap.add_argument("--agents", type=int, default=100000, help="at most this many agents (whole scenes, in order)")
    ap.add_argument("--data-dir", default=None)
    ap.add_argument("--config", default=None, help="the reducer config the run used (its guesses' settings)")
    ap.add_argument("overrides", nargs="*", default=[])
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = Config.load(args.config, args.overrides)
    cfg.data.data_dir = args.data_dir
    stage = ReducerStage(cfg, args.model)
    stage.prepare(*stage.datasets(), args.run)  # reads the cached guesses back (draws any missing)
    bank = stage.fit_bank if args.split == "fit" else stage.val_bank
    counts = bank.scenes.scenes.agent_mask.sum(1).cumsum(0)
    scenes = int((counts <= args.agents).sum()) or 1
    sub = bank.scenes.subset(range(scenes))
    out = {"model": args.model, "split": args.split, "agents": sub.num_agents, "unit": stage.info.unit,
           **calibration(GuessBank(sub, bank.guesses[: sub.num_agents]))}
    print(json.dumps(out))
    if args.out:
        args.out.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
