"""Stanford Drone Dataset, TrajNet split, from the plain CSVs (never the pickles).

Each ``metaId`` is one 20-step agent-window; windows of one video that start on the same frame
were observed together and form one scene (the social neighbours).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .paths import DataError

VERSION = 3  # 2: each scene's video index (``video``) for carving validation by video; 3: rows checked
COLUMNS = ["frame", "trackId", "x", "y", "sceneId", "metaId"]
FRAME_STEP = 12  # video frames (30 fps) between two annotations of a TrajNet window: 0.4 s


def sdd_file(split: str) -> str:
    """The data-folder path of one split's CSV."""
    return f"sdd/{split}_trajnet.csv"


def _line(df: pd.DataFrame, positions) -> int:
    """The file line of the first of the rows at ``positions`` (``df``'s index is the row order
    of the file, its header being line 1)."""
    return int(df.index[np.asarray(positions)].min()) + 2


def check_rows(path: Path, df: pd.DataFrame, length: int) -> pd.DataFrame:
    """The rules of a TrajNet CSV, each failure naming the file, the line and the rule: finite
    values; frames whole, not negative and on the annotation grid (every ``FRAME_STEP``-th video
    frame); one row per (metaId, frame); ``length`` rows per metaId, ``FRAME_STEP`` frames apart,
    of one track of one video. Returns the rows sorted by (metaId, frame)."""
    numbers = df[["frame", "trackId", "x", "y", "metaId"]]
    bad = ~np.isfinite(numbers.to_numpy(np.float64))
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise DataError(f"{path}: line {_line(df, [row])}: column {numbers.columns[col]!r} is empty, NaN or "
                        f"infinite; every value must be a finite number")
    if df["sceneId"].isna().any():
        raise DataError(f"{path}: line {_line(df, np.flatnonzero(df['sceneId'].isna()))}: column 'sceneId' is empty")
    frame = df["frame"].to_numpy(np.float64)
    off = np.flatnonzero((frame < 0) | (frame % FRAME_STEP != 0))
    if len(off):
        raise DataError(f"{path}: line {_line(df, off)}: frame {frame[off[0]]:g} is off the frame grid (TrajNet frames "
                        f"are whole, not negative, and multiples of {FRAME_STEP})")
    dup = np.flatnonzero(df.duplicated(["metaId", "frame"], keep="first").to_numpy())
    if len(dup):
        raise DataError(f"{path}: line {_line(df, dup)}: a second row for metaId {df['metaId'].iloc[dup[0]]:g}, "
                        f"frame {frame[dup[0]]:g} (one row per window and frame)")
    order = df.sort_values(["metaId", "frame"], kind="stable")
    meta = order["metaId"].to_numpy()
    sizes = order.groupby("metaId", sort=True).size()
    if (sizes != length).any():
        bad_meta = sizes.index[np.flatnonzero((sizes != length).to_numpy())[0]]
        rows = np.flatnonzero(df["metaId"].to_numpy() == bad_meta)
        raise DataError(f"{path}: line {_line(df, rows)}: metaId {bad_meta:g} has {int(sizes[bad_meta])} rows, "
                        f"expected {length} (a window of {length} steps)")
    same = meta[1:] == meta[:-1]
    gaps = np.diff(order["frame"].to_numpy(np.float64))
    for column, bad in (("frame", same & (gaps != FRAME_STEP)),
                        ("trackId", same & (order["trackId"].to_numpy()[1:] != order["trackId"].to_numpy()[:-1])),
                        ("sceneId", same & (order["sceneId"].to_numpy()[1:] != order["sceneId"].to_numpy()[:-1]))):
        if bad.any():
            i = np.flatnonzero(bad)[0] + 1
            rule = (f"its frames are not {FRAME_STEP} apart" if column == "frame"
                    else f"its rows name more than one {column}")
            raise DataError(f"{path}: line {int(order.index[i]) + 2}: metaId {meta[i]:g}: {rule}")
    return order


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
    df = check_rows(path, df, length)
    meta, first, sizes = np.unique(df["metaId"].to_numpy(), return_index=True, return_counts=True)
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
