"""Plot the per-agent ADE/FDE of bench/compare_on_val.py rows against one sampler knob.

    python bench/plot_val_rows.py "G=docs/results/sdd_cfg_screen_seed9.json" \\
        "G2=docs/results/sdd_cfginit_screen_seed9.json" --x guidance --output docs/img/sdd_guidance.png

Each ``LABEL=FILE[,FILE...]`` is one line: the rows of those files (one model each), sorted by
the knob ``--x`` (a row key of compare_on_val.py: guidance, temperature, time_weight, steps, ...),
at the horizon ``--horizon`` (default: the files' last). ADE on the left panel, FDE on the right.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def series(files: list[Path], x: str, horizon: str | None) -> tuple[list[float], list[float], list[float], str, str]:
    """(knob values, ADEs, FDEs, horizon, unit) of the rows of ``files``, sorted by the knob."""
    points, unit = [], ""
    for f in files:
        for row in json.loads(f.read_text())["rows"]:
            if x not in row:
                raise SystemExit(f"{f}: its rows have no {x!r} (keys: {', '.join(sorted(row))})")
            res = row["results"]
            h = horizon or list(res["horizons"])[-1]
            if h not in res["horizons"]:
                raise SystemExit(f"{f}: no horizon {h} (has {', '.join(res['horizons'])})")
            points.append((float(row[x]), res["horizons"][h]["ade"], res["horizons"][h]["fde"]))
            horizon, unit = h, res["unit"]
    points.sort()
    return [p[0] for p in points], [p[1] for p in points], [p[2] for p in points], horizon, unit


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("lines", nargs="+", help="LABEL=FILE[,FILE...] (compare_on_val.py --out files)")
    ap.add_argument("--x", default="guidance", help="the row key on the x axis (default: guidance)")
    ap.add_argument("--horizon", default=None, help="horizon in seconds, as in the files (default: the last)")
    ap.add_argument("--title", default=None)
    ap.add_argument("--output", type=Path, required=True, help="PNG to write")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for spec in args.lines:
        label, sep, paths = spec.partition("=")
        if not sep or not paths:
            ap.error(f"{spec!r}: give LABEL=FILE[,FILE...]")
        xs, ade, fde, horizon, unit = series([Path(p) for p in paths.split(",")], args.x, args.horizon)
        axes[0].plot(xs, ade, "o-", label=label)
        axes[1].plot(xs, fde, "o-", label=label)
    for ax, name in zip(axes, ("ADE", "FDE")):
        ax.set_xlabel(args.x)
        ax.set_ylabel(f"per-agent min{name} ({unit}, {horizon} s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    if args.title:
        fig.suptitle(args.title)
    fig.tight_layout()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.output.with_name(args.output.name + ".tmp.png")
    fig.savefig(tmp, dpi=120)  # written whole, then moved: no half-written figure on a failure
    tmp.replace(args.output)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
