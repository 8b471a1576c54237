"""Plot the per-agent ADE/FDE of bench/compare_on_val.py rows against one sampler knob.

    python bench/plot_val_rows.py "G=docs/study/results/sdd_cfg_screen_seed9.json" \\
        "G2=docs/study/results/sdd_cfginit_screen_seed9.json" --x guidance --output docs/study/img/sdd_guidance.png

    python bench/plot_val_rows.py "mean of seeds 0-3=docs/study/results/a_seed0.json,...,docs/study/results/c_seed3.json" \
        --x steps --where temperature=0.8 --output docs/study/img/steps.png

Each ``LABEL=FILE[,FILE...]`` is one line: the rows of those files (one model each), sorted by
the knob ``--x`` (a row key of compare_on_val.py: guidance, temperature, time_weight, steps, ...),
at the horizon ``--horizon`` (default: the files' last). Rows of one line at the same knob value
(e.g. several sampling seeds) are averaged; ``--where KEY=VALUE`` keeps only the rows with that
value (e.g. one temperature of files that hold several). ADE on the left panel, FDE on the right.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def series(files: list[Path], x: str, horizon: str | None,
           where: dict[str, float] | None = None) -> tuple[list[float], list[float], list[float], str, str]:
    """(knob values, ADEs, FDEs, horizon, unit) of the rows of ``files``, sorted by the knob; rows at
    one knob value are averaged, and only rows whose ``where`` keys have those values are kept."""
    points, unit = [], ""
    for f in files:
        for row in json.loads(f.read_text())["rows"]:
            if where and any(k not in row or float(row[k]) != v for k, v in where.items()):
                continue
            if x not in row:
                raise SystemExit(f"{f}: its rows have no {x!r} (keys: {', '.join(sorted(row))})")
            res = row["results"]
            h = horizon or list(res["horizons"])[-1]
            if h not in res["horizons"]:
                raise SystemExit(f"{f}: no horizon {h} (has {', '.join(res['horizons'])})")
            points.append((float(row[x]), res["horizons"][h]["ade"], res["horizons"][h]["fde"]))
            horizon, unit = h, res["unit"]
    if not points:
        raise SystemExit(f"{', '.join(map(str, files))}: no rows" + (f" with {where}" if where else ""))
    groups: dict[float, list[tuple[float, float]]] = {}
    for knob, ade, fde in points:
        groups.setdefault(knob, []).append((ade, fde))
    xs = sorted(groups)
    ade = [sum(a for a, _ in groups[k]) / len(groups[k]) for k in xs]
    fde = [sum(f for _, f in groups[k]) / len(groups[k]) for k in xs]
    return xs, ade, fde, horizon, unit


def parse_where(items: list[str]) -> dict[str, float]:
    """``["temperature=0.8"]`` -> ``{"temperature": 0.8}``."""
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            out[key] = float(value)
        except ValueError:
            key = ""
        if not key:
            raise SystemExit(f"--where {item!r}: give KEY=NUMBER, e.g. temperature=0.8")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("lines", nargs="+", help="LABEL=FILE[,FILE...] (compare_on_val.py --out files)")
    ap.add_argument("--x", default="guidance", help="the row key on the x axis (default: guidance)")
    ap.add_argument("--horizon", default=None, help="horizon in seconds, as in the files (default: the last)")
    ap.add_argument("--where", nargs="+", default=[], metavar="KEY=VALUE",
                    help="keep only rows with these values (e.g. temperature=0.8)")
    ap.add_argument("--title", default=None)
    ap.add_argument("--output", type=Path, required=True, help="PNG to write")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    where = parse_where(args.where)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for spec in args.lines:
        label, sep, paths = spec.partition("=")
        if not sep or not paths:
            ap.error(f"{spec!r}: give LABEL=FILE[,FILE...]")
        xs, ade, fde, horizon, unit = series([Path(p) for p in paths.split(",")], args.x, args.horizon, where)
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
