"""Would int8 weights speed up the sampler on this CPU? The denoiser's Linear layers in float32
against the same layers quantised to int8 with torch's dynamic quantisation (weights int8 per
tensor, activations quantised on the fly; fbgemm on x86), measured in one process.

Shapes are the shipped SDD denoiser's (d = 64, MLP 128, fused q/k/v 192, 16 codes) on the rows
of one scene group of the sampler (2,048 agent-samples x 12 future tokens = 24,576 rows). Each
pair is timed alternately (``--repeats`` times, medians), so a busy machine slows both alike.
The GEMMs with their bias are about 30% of a denoiser call (docs/study/BENCHMARKS.md, profile), so
this bounds what int8 can give the whole sampler. Writes bench/results/int8_linear.json.

    OMP_NUM_THREADS=1 python bench/int8_linear.py [--threads 1] [--repeats 15]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings
from pathlib import Path

import torch

from lrvq.evaluation.report import machine

ROOT = Path(__file__).resolve().parents[1]
SHAPES = {  # name -> (in, out) of the denoiser's Linear layers
    "attention out / q (64 -> 64)": (64, 64),
    "fused q/k/v (64 -> 192)": (64, 192),
    "MLP up (64 -> 128)": (64, 128),
    "MLP down (128 -> 64)": (128, 64),
    "code head (64 -> 16)": (64, 16),
}


def time_pair(d_in: int, d_out: int, rows: int, repeats: int) -> dict:
    """Median ms of one float32 and one int8 call on the same input, and the int8 error."""
    torch.manual_seed(0)
    fp32 = torch.nn.Sequential(torch.nn.Linear(d_in, d_out)).eval()
    with warnings.catch_warnings():  # torch.ao.quantization is deprecated in favour of torchao
        warnings.simplefilter("ignore")
        int8 = torch.ao.quantization.quantize_dynamic(fp32, {torch.nn.Linear}, dtype=torch.qint8)
    x = torch.randn(rows, d_in)
    times: dict[str, list[float]] = {"fp32": [], "int8": []}
    with torch.inference_mode():
        ref, approx = fp32(x), int8(x)  # also the warm-up
        for _ in range(repeats):
            for name, m in (("fp32", fp32), ("int8", int8)):
                t = time.perf_counter()
                m(x)
                times[name].append(time.perf_counter() - t)
    ms = {k: 1e3 * statistics.median(v) for k, v in times.items()}
    rel = ((ref - approx).norm() / ref.norm()).item()
    return {"fp32_ms": round(ms["fp32"], 3), "int8_ms": round(ms["int8"], 3),
            "speedup": round(ms["fp32"] / ms["int8"], 2), "relative_error": round(rel, 5)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rows", type=int, default=24_576)
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "int8_linear.json"))
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    rows = {name: time_pair(i, o, args.rows, args.repeats) for name, (i, o) in SHAPES.items()}
    fp32, int8 = sum(r["fp32_ms"] for r in rows.values()), sum(r["int8_ms"] for r in rows.values())
    report = {"threads": args.threads, "rows": args.rows, "repeats": args.repeats,
              "machine": {**machine(), "quantized_engine": torch.backends.quantized.engine},
              "layers": rows, "all_layers_speedup": round(fp32 / int8, 2),
              "measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    Path(args.out).write_text(json.dumps(report, indent=2) + "\n")
    for name, r in rows.items():
        print(f"{name:32s} fp32 {r['fp32_ms']:7.2f} ms  int8 {r['int8_ms']:7.2f} ms  "
              f"x{r['speedup']:.2f}  rel. error {r['relative_error']:.4f}")
    print(f"all five layers: x{report['all_layers_speedup']:.2f} -> {args.out}")


if __name__ == "__main__":
    main()
