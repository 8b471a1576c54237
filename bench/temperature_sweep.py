"""Sampling temperature of the code prior, swept on the validation split (never on test).

Each reverse step divides the denoiser's x0 logits by T before the posterior (T = 1: the paper's
sampler; T < 1 sharper, T > 1 flatter code distributions). The shipped model, N -> K per-agent
k-means, its default reverse steps, one seed:

    python bench/temperature_sweep.py sdd --val-by video --temps 0.5 0.65 0.8 1.0 1.25 1.5 2.0 \\
        --out runs/sdd_temperature_val.json

Rows are appended to ``--out`` as they finish (a killed sweep keeps its rows; rerun the
missing temperatures). The temperature is the model attribute ``LRVQ.sample_temperature``.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", help="shipped name, .safetensors file or run folder")
    ap.add_argument("--dataset", default=None, help="dataset spec (default: the model argument, right for a shipped name)")
    ap.add_argument("--val-by", default="scene", choices=("scene", "video"))
    ap.add_argument("--scenes", type=int, default=100000, help="first N validation scenes (default: all)")
    ap.add_argument("--temps", type=float, nargs="+", default=[0.8, 1.0, 1.25])
    ap.add_argument("--steps", type=int, default=None, help="reverse steps (default: the model's)")
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if any(t <= 0 for t in args.temps):
        ap.error("--temps must be positive")
    torch.set_num_threads(args.threads)
    model = lrvq.load(args.model)
    val = lrvq.load_dataset(args.dataset or args.model, "val", val_by=args.val_by)
    val = val.subset(range(min(args.scenes, len(val))))
    record = {"dataset": args.dataset or args.model, "split": "val", "val_by": args.val_by, "scenes": len(val),
              "samples": args.samples, "select": "kmeans", "model": args.model, "rows": []}
    for temp in args.temps:
        model.model.sample_temperature = temp
        t0 = time.time()
        r = lrvq.evaluate(model, val, samples=args.samples, select="kmeans", steps=args.steps, seed=args.seed)
        h = r.horizons[max(r.horizons, key=float)]
        print(f"T = {temp}: ADE20/FDE20 {h['ade']:.3f}/{h['fde']:.3f} {r.unit} ({time.time() - t0:.0f} s)", flush=True)
        record["rows"].append({"temperature": temp, "seed": args.seed, "steps": args.steps or model.model.sample_steps,
                               "seconds": round(time.time() - t0, 1), "results": r.to_dict()})
        if args.out:
            args.out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
