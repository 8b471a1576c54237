"""The reducer design study's table, from the runs' logs (docs/logs/<run>/reducer/log.jsonl).

Each row: a run of ``lrvq train reducer`` (its command in docs/logs/README.md), at its best
validation epoch (lowest minADE + minFDE of ``learned``), against per-agent k-means of the same
cached validation guesses; and, for runs trained with ``reducer.scene=true``, ``learned-scene``
against ``kmeans-scene`` (joint minADE/minFDE). All on the validation split, full horizon.

    python bench/reducer_designs.py sdd-reducer-refine sdd-reducer-attend-e150 ... > table.md
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

LOGS = Path(__file__).resolve().parents[1] / "docs" / "logs"


def best_row(run: str) -> tuple[dict, int]:
    rows = [json.loads(x) for x in (LOGS / run / "reducer" / "log.jsonl").read_text().splitlines() if x.strip()]
    scored = [r for r in rows if "val_score" in r]
    return min(scored, key=lambda r: r["val_score"]), len(rows)


def pct(a: float, b: float) -> str:
    return f"{100 * (a / b - 1):+.1f}%"


def table(runs: list[str]) -> list[str]:
    lines = ["| run | epochs (best) | learned ADE / FDE | k-means ADE / FDE | learned vs k-means | "
             "learned-scene joint ADE / FDE | kmeans-scene joint | learned-scene vs kmeans-scene |",
             "|---|---|---|---|---|---|---|---|"]
    for run in runs:
        r, epochs = best_row(run)
        a, f, ka, kf = r["val_ade"], r["val_fde"], r["val_kmeans_ade"], r["val_kmeans_fde"]
        joint = "val_joint_ade" in r
        lines.append(
            f"| `{run}` | {epochs} ({r['epoch']}) | {a:.3f} / {f:.3f} | {ka:.3f} / {kf:.3f} | {pct(a, ka)} / {pct(f, kf)} | "
            + (f"{r['val_joint_ade']:.3f} / {r['val_joint_fde']:.3f} | {r['val_kmeans_scene_joint_ade']:.3f} / "
               f"{r['val_kmeans_scene_joint_fde']:.3f} | {pct(r['val_joint_ade'], r['val_kmeans_scene_joint_ade'])} / "
               f"{pct(r['val_joint_fde'], r['val_kmeans_scene_joint_fde'])} |" if joint else "- | - | - |"))
    return lines


if __name__ == "__main__":
    print("\n".join(table(sys.argv[1:])))
