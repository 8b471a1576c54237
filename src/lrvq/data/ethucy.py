"""ETH/UCY text files and the sliding-window rule shared with user CSV tracks.

Social-GAN rule, per file: sort the distinct frames, take every run of ``length`` consecutive
distinct frames (stride 1), keep the pedestrians that have a row in all of them, and keep the run
if at least ``min_agents`` pedestrians qualify. Each kept run is one scene.

The windowing is vectorised over rows: with rows sorted by (group, agent, time) and unique,
an agent covers the window starting at row ``i`` exactly when row ``i + length - 1`` belongs to
the same agent and its time is ``span`` later. No per-pedestrian or per-run loop is needed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .paths import DataError
from .sources import Source

VERSION = 3  # 3: rows checked (finite, frame grid, duplicates); 2: each scene's recording (``video``: index of its file) for carving validation by video
SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
FOLDERS = ("train", "val", "test")
# The places the recordings were filmed at: zara1 and zara2 are two recordings of one street, and
# uni_examples was filmed where univ's students001/003 were. Holding out a location (``hold_out``)
# is the benchmark's leave-one-scene-out inside a folder's training data.
LOCATIONS = {
    "eth": ("biwi_eth",),
    "hotel": ("biwi_hotel",),
    "univ": ("students001", "students003", "uni_examples"),
    "zara": ("crowds_zara01", "crowds_zara02", "crowds_zara03"),
}


@dataclass
class Windows:
    """Agent-windows grouped into scenes, agents of a scene contiguous.

    rows:     (N,) index of each window's first row (rows sorted by group, agent, time)
    counts:   (B,) agents per scene
    group:    (B,) group code of each scene (file or csv scene)
    start_t:  (B,) time value (frame rank or frame number) of each scene's first step
    """

    rows: np.ndarray
    counts: np.ndarray
    group: np.ndarray
    start_t: np.ndarray


def cut_windows(
    group: np.ndarray, agent: np.ndarray, t: np.ndarray, length: int, span: int, min_agents: int
) -> Windows:
    """Find all windows of ``length`` rows spanning ``span`` time units, grouped by start time.

    Inputs must be sorted by (group, agent, t) without duplicate (group, agent, t). Scenes come
    out ordered by (group, start time), agents inside a scene by agent code.
    """
    n = len(t)
    if n < length:
        empty = np.zeros(0, np.int64)
        return Windows(empty, empty, empty, empty)
    i = np.arange(n - length + 1)
    j = i + length - 1
    ok = (agent[j] == agent[i]) & (group[j] == group[i]) & (t[j] - t[i] == span)
    rows = i[ok]
    rows = rows[np.lexsort((agent[rows], t[rows], group[rows]))]
    g, s = group[rows], t[rows]
    new = np.ones(len(rows), bool)
    new[1:] = (g[1:] != g[:-1]) | (s[1:] != s[:-1])
    first = np.flatnonzero(new)
    counts = np.diff(np.append(first, len(rows)))
    keep_scene = counts >= min_agents
    keep_row = np.repeat(keep_scene, counts)
    return Windows(rows[keep_row], counts[keep_scene], g[first][keep_scene], s[first][keep_scene])


def gather(xy: np.ndarray, rows: np.ndarray, length: int) -> np.ndarray:
    """(N, length, 2) float32 positions of the windows starting at ``rows``."""
    return xy[rows[:, None] + np.arange(length)].astype(np.float32)


def read_ethucy_file(path: Path) -> pd.DataFrame:
    """One ``frame ped x y`` file (tab separated, no header) as a float DataFrame, checked by
    :func:`check_rows`."""
    try:
        df = pd.read_csv(path, sep=r"\s+", header=None, names=["frame", "ped", "x", "y"])
        df = df.astype(np.float64)
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError, EOFError) as e:  # EOFError: a truncated .xz
        raise DataError(f"{path}: cannot read as 'frame ped x y' text: {e}") from None
    check_rows(path, df)
    return df


def check_rows(path: Path, df: pd.DataFrame) -> None:
    """The rules of an ETH/UCY file, each failure naming the file, the line and the rule: four
    finite numbers per row; whole frames on the file's annotation grid (its most common gap between
    distinct frames, 10 in every benchmark file, from its most common phase); one row per
    (pedestrian, frame)."""
    values = df.to_numpy(np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise DataError(f"{path}: line {row + 1}: {df.columns[col]!r} is missing, NaN or infinite; every row is "
                        f"four finite numbers 'frame ped x y'")
    frame = values[:, 0]
    whole = frame == np.round(frame)
    if not whole.all():
        row = np.flatnonzero(~whole)[0]
        raise DataError(f"{path}: line {row + 1}: frame {frame[row]:g} is not a whole number")
    distinct = np.unique(frame)
    if len(distinct) > 2:
        gaps, counts = np.unique(np.diff(distinct), return_counts=True)
        step = gaps[np.argmax(counts)]
        phase, counts = np.unique(frame % step, return_counts=True)
        off = np.flatnonzero(frame % step != phase[np.argmax(counts)])
        if len(off):
            raise DataError(f"{path}: line {off[0] + 1}: frame {frame[off[0]]:g} is off the file's frame grid "
                            f"(annotations every {step:g} frames)")
    dup = np.flatnonzero(df.duplicated(["frame", "ped"]).to_numpy())
    if len(dup):
        raise DataError(f"{path}: line {dup[0] + 1}: a second row for pedestrian {values[dup[0], 1]:g} in "
                        f"frame {frame[dup[0]]:g} (one row per pedestrian and frame)")


def ethucy_files(where: Source, scene: str, folder: str) -> list[Path]:
    """The files of one leave-one-out folder and split, sorted by name (``where``: the package or a
    data folder, see :mod:`lrvq.data.sources`)."""
    if scene not in SCENES:
        raise DataError(f"unknown ETH/UCY scene {scene!r}; known: {', '.join(SCENES)}")
    files = where.listdir(f"ethucy/{scene}/{folder}")
    if not files:
        raise DataError(f"no ETH/UCY files found in {where.root / 'ethucy' / scene / folder}")
    return files


def recording(path: Path) -> str:
    """The recording a file holds: ``crowds_zara01_train.txt`` (or its embedded
    ``crowds_zara01_train.txt.xz``) -> ``crowds_zara01``."""
    stem = Path(path).name.removesuffix(".xz").removesuffix(".txt")
    for part in ("_train", "_val"):
        if stem.endswith(part):
            return stem[: -len(part)]
    return stem


def ethucy_recordings(where: Source, scene: str, folder: str, hold_out: str = "") -> list[tuple[Path, ...]]:
    """The recordings to window for one folder and split, each as the files that hold it.

    Without ``hold_out``: every file of ``<scene>/<folder>/`` on its own. With a location
    (``LOCATIONS``) that the folder trains on: "train" and "val" lose its recordings, and "test" is
    them, each whole (its ``_train`` and ``_val`` files joined, as a test file is a whole recording):
    a held-out scene for cross-validation that never reads the folder's own test/.
    """
    if not hold_out:
        return [(f,) for f in ethucy_files(where, scene, folder)]
    if hold_out not in LOCATIONS:
        raise DataError(f"unknown ETH/UCY location hold_out={hold_out!r}; known: {', '.join(LOCATIONS)}")
    train = ethucy_files(where, scene, "train")
    trained_on = sorted({loc for f in train for loc, recs in LOCATIONS.items() if recording(f) in recs})
    if hold_out not in trained_on:
        raise DataError(f"hold_out={hold_out!r}: ethucy:{scene} does not train on that location "
                        f"(its training locations: {', '.join(trained_on)})")
    held = set(LOCATIONS[hold_out])
    if folder != "test":
        return [(f,) for f in ethucy_files(where, scene, folder) if recording(f) not in held]
    val = {recording(f): f for f in where.listdir(f"ethucy/{scene}/val")}
    return [(f, val[recording(f)]) if recording(f) in val else (f,) for f in train if recording(f) in held]


def window_ethucy(files: list[Path | tuple[Path, ...]], past_len: int = 8, future_len: int = 12, min_agents: int = 2,
                  frame_stride: int = 1):
    """Social-GAN windows of all ``files`` (runs never cross files): flat arrays and counts.

    ``video`` gives each scene the index of its file in ``files``: every file is one recording
    (biwi_hotel, crowds_zara01, students001, ...), so validation can hold out whole recordings.
    An entry of ``files`` may be a tuple of files of one recording (its train and val parts),
    read as one.
    ``frame_stride`` S > 1 keeps every S-th distinct frame (each of the S phases in turn), so a
    step spans S annotation steps: real tracks whose people move S times as far per step, the
    same recordings seen at a coarser rate (a validation for speeds the training never saw).
    """
    if isinstance(frame_stride, bool) or not isinstance(frame_stride, int) or frame_stride < 1:
        raise DataError(f"frame_stride must be an integer >= 1, got {frame_stride!r}")
    length = past_len + future_len
    parts, counts, video = [], [], []
    for k, entry in enumerate(files):
        parts_of_recording = entry if isinstance(entry, tuple) else (entry,)
        where = " + ".join(str(p) for p in parts_of_recording)
        df = pd.concat([read_ethucy_file(p) for p in parts_of_recording], ignore_index=True)
        frame = df["frame"].to_numpy()
        ped = df["ped"].to_numpy()
        xy = df[["x", "y"]].to_numpy()
        rank = np.unique(frame, return_inverse=True)[1].reshape(-1)
        order = np.lexsort((rank, ped))
        rank, ped, xy = rank[order], ped[order], xy[order]
        if np.any((ped[1:] == ped[:-1]) & (rank[1:] == rank[:-1])):
            raise DataError(f"{where}: a pedestrian has two rows in one frame")
        for phase in range(frame_stride):  # rows stay sorted by (ped, rank) within a phase
            keep = rank % frame_stride == phase
            p, r, q = ped[keep], rank[keep] // frame_stride, xy[keep]
            w = cut_windows(np.zeros(len(p), np.int64), p, r, length, length - 1, min_agents)
            parts.append(gather(q, w.rows, length))
            counts.append(w.counts)
            video.append(np.full(len(w.counts), k, np.int64))
    traj = np.concatenate(parts) if parts else np.zeros((0, length, 2), np.float32)
    return {
        "past": traj[:, :past_len],
        "future": traj[:, past_len:],
        "counts": np.concatenate(counts).astype(np.int64),
        "video": np.concatenate(video) if video else np.zeros(0, np.int64),
    }
