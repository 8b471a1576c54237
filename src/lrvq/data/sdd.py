"""Stanford Drone Dataset, TrajNet split, from the plain CSVs (never the pickles).

Each ``metaId`` is one 20-step agent-window; windows of one video that start on the same frame
were observed together and form one scene (the social neighbours).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .paths import DataError

VERSION = 2  # 2: each scene's video index (``video``) for carving validation by video
COLUMNS = ["frame", "trackId", "x", "y", "sceneId", "metaId"]


def sdd_file(split: str) -> str:
    """The data-folder path of one split's CSV."""
    return f"sdd/{split}_trajnet.csv"


def read_sdd(path: Path, past_len: int = 8, future_len: int = 12) -> dict[str, np.ndarray]:
    """Flat agent-windows (N, Tp/T, 2) in pixels, agents per scene (``counts``) and each scene's
    video (``video``: index into the sorted video names), scenes sorted by (video name, start
    frame) and agents by ``metaId``."""
    length = past_len + future_len
    try:
        df = pd.read_csv(path, dtype={"sceneId": object})
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError, EOFError) as e:  # EOFError: a truncated .xz
        raise DataError(f"{path}: cannot read as a TrajNet CSV: {e}") from None
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise DataError(f"{path}: line 1: missing column(s) {', '.join(missing)}")
    for column in ("frame", "trackId", "x", "y", "metaId"):
        values = pd.to_numeric(df[column], errors="coerce")
        bad = np.flatnonzero(values.isna().to_numpy() & df[column].notna().to_numpy())
        if len(bad):
            raise DataError(f"{path}: line {bad[0] + 2}: column {column!r} holds {df[column].iloc[bad[0]]!r}, not a number")
        df[column] = values
    df = df.sort_values(["metaId", "frame"], kind="stable")
    meta, first, sizes = np.unique(df["metaId"].to_numpy(), return_index=True, return_counts=True)
    if np.any(sizes != length):
        bad = meta[np.flatnonzero(sizes != length)[0]]
        raise DataError(f"{path}: metaId {bad} has {sizes[sizes != length][0]} rows, expected {length}")
    traj = df[["x", "y"]].to_numpy(np.float32).reshape(-1, length, 2)
    start = df["frame"].to_numpy()[first]
    video = pd.factorize(df["sceneId"].to_numpy()[first], sort=True)[0]
    order = np.lexsort((meta, start, video))
    traj, start, video = traj[order], start[order], video[order]
    new = np.ones(len(order), bool)
    new[1:] = (video[1:] != video[:-1]) | (start[1:] != start[:-1])
    counts = np.diff(np.append(np.flatnonzero(new), len(order)))
    return {"past": traj[:, :past_len], "future": traj[:, past_len:], "counts": counts,
            "video": video[new]}
