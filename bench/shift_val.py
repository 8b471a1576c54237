"""Validation reweighted to a target split's speeds (covariate shift; no target futures used).

The ETH/UCY leave-one-scene-out validation split comes from the training scenes, whose people
walk slower than the held-out scene's (mean observed speed: eth 0.52 m per step, the other
scenes 0.19-0.39). Plain validation then scores a model on the wrong mix of speeds. This script
weights each validation agent by ``p_target(speed) / p_val(speed)``, the ratio of the two
histograms of the mean observed speed over the past (importance-weighted validation, Sugiyama
et al., JMLR 2007). Only the target split's **pasts** are read (inputs a forecaster sees at
test time anyway); its futures are never used.

For each model: per-agent minADE/minFDE (200 -> 20 k-means) on the validation scenes that hold
an agent of non-zero weight, their plain and weighted means, and for the second and later
models a paired bootstrap over scenes of the weighted difference to the first model. Where the
target has speeds that no validation agent has, no weighting can score them: the script says
how much of the target falls there (``target_mass_without_val_support``):

    python bench/shift_val.py ethucy-eth runs/ethucy-eth-scale/prior/best.safetensors \\
        --dataset ethucy:eth --out docs/study/results/ethucy-eth_scale_shift_val.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

import lrvq  # noqa: E402
from lrvq.data import SceneSet  # noqa: E402
from lrvq.metrics import agent_errors  # noqa: E402


def past_speeds(scenes: SceneSet) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, A) mean step length over each agent's past, and the (B, A) agent mask."""
    b = scenes.scenes
    return (b.past[:, :, 1:] - b.past[:, :, :-1]).norm(dim=-1).mean(-1), b.agent_mask


def speed_weights(val_speed: torch.Tensor, target_speed: torch.Tensor, bins: int, max_weight: float):
    """Per-agent weights p_target / p_val over equal-width speed bins (the last one open), capped."""
    top = float(torch.quantile(torch.cat([val_speed, target_speed]), 0.99))
    edges = torch.linspace(0, top, bins + 1)[1:-1]
    vb, tb = torch.bucketize(val_speed, edges), torch.bucketize(target_speed, edges)
    p_val = torch.bincount(vb, minlength=bins).double() / len(vb)
    p_tgt = torch.bincount(tb, minlength=bins).double() / len(tb)
    ratio = torch.where(p_val > 0, p_tgt / p_val.clamp_min(1e-12), torch.zeros_like(p_val)).clamp(max=max_weight)
    # target mass in bins that validation does not cover: no weighting can score it
    unsupported = float(p_tgt[p_val == 0].sum())
    return ratio[vb], {"edges": edges.tolist(), "p_val": p_val.tolist(), "p_target": p_tgt.tolist(),
                       "weights": ratio.tolist(), "target_mass_without_val_support": unsupported}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="+", help="shipped names, .safetensors files or run folders; the first is the reference")
    ap.add_argument("--dataset", default="ethucy:eth")
    ap.add_argument("--target-split", default="test", help="split whose observed pasts set the speed mix")
    ap.add_argument("--bins", type=int, default=10)
    ap.add_argument("--max-weight", type=float, default=20.0)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--boot", type=int, default=2000, help="bootstrap resamples of the scenes")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    val = lrvq.load_dataset(args.dataset, "val")
    target = lrvq.load_dataset(args.dataset, args.target_split)
    vs, vm = past_speeds(val)
    ts, tm = past_speeds(target)
    w_agents, hist = speed_weights(vs[vm], ts[tm], args.bins, args.max_weight)
    weights = torch.zeros(vs.shape, dtype=torch.float64)
    weights[vm] = w_agents
    keep = torch.nonzero((weights > 0).any(1)).flatten()
    sub = val.subset(keep.tolist())
    w = weights[keep]  # (B', A)
    mask = sub.scenes.agent_mask
    ess = float(w[mask].sum() ** 2 / (w[mask] ** 2).sum())
    print(f"{args.dataset}: {int(mask.sum())} of {int(vm.sum())} val agents have weight > 0 "
          f"({len(sub)} scenes); effective sample size {ess:.0f}; target {args.target_split} pasts: "
          f"{int(tm.sum())} agents, mean speed {ts[tm].mean():.3f} against val {vs[vm].mean():.3f}; "
          f"{hist['target_mass_without_val_support']:.0%} of the target's agents fall in speed bins with no "
          "validation agent (the weighting cannot score them)", flush=True)

    steps_t = sub.info.future_len
    rows, per_scene = [], {}
    for name in args.models:
        model = lrvq.load(name)
        predictor = model.predictor(args.samples, "kmeans", args.steps)
        gen = torch.Generator().manual_seed(0)
        ade, fde = torch.zeros(mask.shape, dtype=torch.float64), torch.zeros(mask.shape, dtype=torch.float64)
        t0, start = time.time(), 0
        bar = tqdm(total=int(mask.sum()), desc=str(name), unit="agent", leave=False)
        for batch in sub.batches(64):
            pred = predictor.predict(batch, 20, generator=gen)
            err = agent_errors(pred, batch.future, batch.agent_mask, steps_t, coherent=False)
            n = batch.num_scenes
            a = err["ade"].shape[1]
            ade[start:start + n, :a], fde[start:start + n, :a] = err["ade"].double(), err["fde"].double()
            start += n
            bar.update(int(batch.agent_mask.sum()))
        bar.close()
        m = mask.double()
        res = {"model": str(name), "steps": args.steps, "seconds": round(time.time() - t0, 1),
               "plain_ade": float((ade * m).sum() / m.sum()), "plain_fde": float((fde * m).sum() / m.sum()),
               "weighted_ade": float((ade * w).sum() / w.sum()), "weighted_fde": float((fde * w).sum() / w.sum())}
        per_scene[str(name)] = ((ade * w).sum(1), (fde * w).sum(1))
        if rows:  # paired bootstrap over scenes of the weighted difference to the reference
            ref = per_scene[rows[0]["model"]]
            ws = w.sum(1)
            rng = np.random.default_rng(0)
            idx = torch.from_numpy(rng.integers(0, len(ws), (args.boot, len(ws))))
            for key, i in (("ade", 0), ("fde", 1)):
                d = (per_scene[str(name)][i] - ref[i])[idx].sum(1) / ws[idx].sum(1)
                lo, hi = torch.quantile(d, torch.tensor([0.025, 0.975], dtype=torch.float64)).tolist()
                res[f"weighted_{key}_diff_ci95"] = [lo, hi]
        rows.append(res)
        print(json.dumps(res), flush=True)
    if args.out:
        args.out.write_text(json.dumps({
            "dataset": args.dataset, "split": "val", "target_split_pasts": args.target_split,
            "val_scenes_used": len(sub), "val_agents_used": int(mask.sum()), "effective_sample_size": round(ess, 1),
            "samples": args.samples, "select": "kmeans", "k": 20, "horizon_steps": steps_t,
            "histogram": hist, "rows": rows,
            "protocol": "per-agent minADE/minFDE over K=20 at the last step, weighted by p_target/p_val of the "
                        "agent's mean observed past speed (equal-width bins, capped); target futures unused",
        }, indent=1) + "\n")


if __name__ == "__main__":
    main()
