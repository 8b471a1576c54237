"""User tracks from a CSV file: ``frame, agent_id, x, y`` (optional ``scene``), header required.

Every check reports the file, the 1-based line (the header is line 1) and the column, so a user
can fix the file by hand. Windows follow the ETH/UCY rule on the frame grid: ``past_len +
future_len`` frames ``frame_step`` apart, agents present in all of them, stride one step, one
scene per (scene value, start frame).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from lrvq import checks

from .ethucy import cut_windows
from .paths import DataError

VERSION = 3  # 2: windows re-centred in float64 (``origin``); 3: sorted scene/agent order
MAX_FRAME = 2**53  # frames are parsed as float64: larger integers are not exact
FLOAT64_TOLERANCE = 1e-3  # coordinates whose float64 spacing exceeds this (in the unit) are refused
REQUIRED = ("frame", "agent_id", "x", "y")
NAN_WORDS = {"nan", "-nan", "+nan", "na", "n/a", "null", "none"}


def check_tracks_file(path: Path) -> None:
    """A readable regular file, or an error that says what the path is instead."""
    if path.is_dir():
        raise DataError(f"tracks file {path} is a directory, expected a CSV file")
    if not path.exists():
        raise DataError(f"tracks file {path} not found")
    if not path.is_file():
        raise DataError(f"tracks file {path} is not a regular file (a FIFO or device?)")


def _read_text_table(path: Path) -> pd.DataFrame:
    """All cells as stripped strings; row ``i`` is line ``i + 2`` (blank lines are kept as rows)."""
    check_tracks_file(path)
    try:
        df = pd.read_csv(
            path, dtype=str, keep_default_na=False, skip_blank_lines=False, skipinitialspace=True
        )
    except pd.errors.EmptyDataError:
        raise DataError(f"{path}: line 1: empty file, expected a header {','.join(REQUIRED)}") from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as e:
        raise DataError(f"{path}: cannot parse as CSV: {e}") from None
    df.columns = [str(c).strip() for c in df.columns]
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        raise DataError(
            f"{path}: line 1: missing column(s) {', '.join(repr(c) for c in missing)} "
            f"(header has {', '.join(repr(c) for c in df.columns)}; "
            f"required: {', '.join(REQUIRED)}, optional: scene)"
        )
    df = df.fillna("").apply(lambda col: col.str.strip())
    df.index = np.arange(len(df)) + 2  # line numbers
    blank = (df == "").all(axis=1)
    return df[~blank]


def _numbers(df: pd.DataFrame, column: str) -> tuple[np.ndarray, list]:
    """Column as float64 plus the (line, column, message) of its first bad cell, if any."""
    text = df[column]
    values = pd.to_numeric(text, errors="coerce").to_numpy(np.float64)
    problems = []
    bad = ~np.isfinite(values)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        cell, line = text.iloc[k], int(df.index[k])
        if np.isinf(values[k]):
            why = f"value {cell!r} is infinite"
        elif cell.lower() in NAN_WORDS:
            why = f"value {cell!r} is NaN"
        elif cell == "":
            why = "empty value, expected a number"
        else:
            why = f"value {cell!r} is not a number"
        problems.append((line, column, why))
    return values, problems


def _fail(path: Path, problems: list) -> None:
    """Raise for the earliest problem in file order."""
    if problems:
        line, column, why = min(problems, key=lambda p: (p[0], REQUIRED.index(p[1])))
        raise DataError(f"{path}: line {line}, column {column!r}: {why}")


def _whole_step(value) -> bool:
    """A frame step: a whole number in (0, 2^53), not a bool (inf, NaN and text are not)."""
    try:
        return not isinstance(value, bool) and int(value) == value and 0 < value < MAX_FRAME
    except (TypeError, ValueError, OverflowError):
        return False


def parse_tracks_csv(path: Path, frame_step: int | None = None) -> dict:
    """Validated rows sorted by (scene, agent, frame), with labels, line numbers and frame step."""
    path = Path(path)
    df = _read_text_table(path)
    if len(df) == 0:
        raise DataError(f"{path}: no data rows after the header")
    (frame, p1), (x, p2), (y, p3) = (_numbers(df, c) for c in ("frame", "x", "y"))
    problems = p1 + p2 + p3
    huge = np.isfinite(frame) & (np.abs(frame) >= MAX_FRAME)
    if huge.any():
        k = int(np.flatnonzero(huge)[0])
        problems.append((int(df.index[k]), "frame", f"frame {df['frame'].iloc[k]!r} is too large "
                         f"(frame numbers must be below 2^53 to be exact)"))
    frac = np.isfinite(frame) & (frame != np.round(frame)) & ~huge
    if frac.any():
        k = int(np.flatnonzero(frac)[0])
        problems.append((int(df.index[k]), "frame", f"frame {df['frame'].iloc[k]!r} is not an integer"))
    empty_id = (df["agent_id"] == "").to_numpy()
    if empty_id.any():
        problems.append((int(df.index[np.flatnonzero(empty_id)[0]]), "agent_id", "empty agent_id"))
    _fail(path, problems)

    lines = df.index.to_numpy()
    scene = df["scene"].to_numpy(str) if "scene" in df.columns else np.full(len(df), "", dtype=str)
    agent_id = df["agent_id"].to_numpy(str)
    frame = frame.astype(np.int64)
    key_cols = ("scene, " if "scene" in df.columns else "") + "agent_id, frame"

    later = pd.DataFrame({"s": scene, "a": agent_id, "f": frame}).duplicated().to_numpy()
    if later.any():
        k = int(np.flatnonzero(later)[0])  # rows are in file order: the earliest repeat
        same = np.flatnonzero((scene == scene[k]) & (agent_id == agent_id[k]) & (frame == frame[k]))
        raise DataError(
            f"{path}: line {lines[k]}, columns {key_cols}: duplicate row for agent_id "
            f"{str(agent_id[k])!r} at frame {frame[k]}" + (f" in scene {str(scene[k])!r}" if scene[k] else "")
            + f" (first at line {lines[same[0]]})"
        )

    # codes in sorted order, not file order: windows, and agents within a window, come out the
    # same whatever the row order of the file (so do seeded forecasts)
    scene_code = pd.factorize(scene, sort=True)[0]
    agent_code = pd.MultiIndex.from_arrays([scene, agent_id]).factorize(sort=True)[0]
    order = np.lexsort((frame, agent_code))  # agent codes already separate scenes
    rows = {
        "scene_code": scene_code[order], "agent_code": agent_code[order], "frame": frame[order],
        "xy": np.stack([x, y], 1)[order], "line": lines[order], "scene": scene[order],
        "agent_id": agent_id[order],
    }
    same_agent = rows["agent_code"][1:] == rows["agent_code"][:-1]
    gaps = np.diff(rows["frame"])[same_agent]
    how = ""
    if frame_step is None:
        if gaps.size == 0:
            raise DataError(f"{path}: cannot infer frame_step: no agent has two rows; pass frame_step")
        frame_step = int(gaps.min())
        where = rows["line"][1:][same_agent][np.argmin(gaps)]
        how = f"; frame_step was inferred as the smallest gap in a track, at line {where}"
    elif not _whole_step(frame_step):
        raise DataError(f"{path}: frame_step must be a positive integer below 2^53, got {frame_step!r}")
    frame_step = int(frame_step)
    off = np.flatnonzero(same_agent)[gaps % frame_step != 0] + 1
    if off.size:
        k = off[np.argmin(rows["line"][off])]
        raise DataError(
            f"{path}: line {rows['line'][k]}, column 'frame': frame {rows['frame'][k]} of agent_id "
            f"{str(rows['agent_id'][k])!r} is not on the frame_step={frame_step} grid of that agent "
            f"(its previous frame is {rows['frame'][k - 1]}){how}"
        )
    rows["frame_step"], rows["frame_step_note"] = frame_step, how
    return rows


def window_tracks_csv(
    path: Path,
    frame_step: int | None = None,
    past_len: int = 8,
    future_len: int = 12,
    min_agents: int = 1,
) -> dict[str, np.ndarray]:
    """Flat windows plus metadata (scene label, start frame, agent id) as plain arrays."""
    path = Path(path)
    for name, v, low in (("past_len", past_len, 1), ("future_len", future_len, 0), ("min_agents", min_agents, 1)):
        if int(v) != v or v < low:  # future_len 0: past-only windows, for forecasting
            raise DataError(f"{path}: {name} must be an integer >= {low}, got {v!r}")
    rows = parse_tracks_csv(path, frame_step)
    step, length = rows["frame_step"], past_len + future_len
    w = cut_windows(rows["scene_code"], rows["agent_code"], rows["frame"], length, (length - 1) * step, min_agents)
    if len(w.counts) == 0:
        code, f = rows["agent_code"], rows["frame"]
        brk = np.ones(len(f), bool)
        brk[1:] = (code[1:] != code[:-1]) | (np.diff(f) != step)
        longest = int(np.bincount(np.cumsum(brk)).max())
        raise DataError(
            f"{path}: no window long enough: need {length} consecutive frames (past_len {past_len} + "
            f"future_len {future_len}) at frame_step {step} for at least {min_agents} agent(s) at "
            f"once; the longest track run is {longest} frames{rows['frame_step_note']}"
        )
    _check_precision(path, rows)
    tracks = _track_summary(rows, step)
    traj = rows["xy"][w.rows[:, None] + np.arange(length)]  # float64: re-centred before the cast
    first = np.cumsum(w.counts) - w.counts
    # Re-centre each window in float64 on its first agent's last observed position, before
    # anything is cast to float32: UTM-like coordinates (5e6 m) would otherwise be quantised
    # to 0.5 m. Forecasts add the origin back in float64 (``TrackMeta.origin``).
    origin = traj[first, past_len - 1].astype(np.float64)
    traj = traj - np.repeat(origin, w.counts, axis=0)[:, None, :]
    span = float(np.abs(traj).max()) if traj.size else 0.0
    if span > 1e6:
        checks.warn(f"{path}: agents of one window are up to {span:.3g} apart; float32 keeps only "
                      f"~{np.spacing(np.float32(span)):.2g} of precision at that distance")
    traj = traj.astype(np.float32)
    return {
        "past": traj[:, :past_len],
        "future": traj[:, past_len:],
        "origin": origin,
        "counts": w.counts.astype(np.int64),
        "scene": rows["scene"][w.rows[first]],
        "start_frame": w.start_t.astype(np.int64),
        "agent_id": rows["agent_id"][w.rows],
        "frame_step": np.array(step, np.int64),
        **tracks,
    }


def _check_precision(path: Path, rows: dict) -> None:
    """Refuse coordinates so large that even float64 cannot resolve FLOAT64_TOLERANCE."""
    size = np.abs(rows["xy"])
    k = np.unravel_index(int(np.argmax(size)), size.shape)
    if np.spacing(size[k]) > FLOAT64_TOLERANCE:
        column = "xy"[k[1]]
        raise DataError(
            f"{path}: line {rows['line'][k[0]]}, column {column!r}: coordinate {rows['xy'][k]:.6g} is too "
            f"large to forecast (float64 resolves only {np.spacing(size[k]):.2g} there); subtract an "
            "offset from the coordinates first")


def _track_summary(rows: dict, step: int) -> dict[str, np.ndarray]:
    """One entry per agent track (``track_*`` arrays): its scene, id, number of rows, last
    frame and the length of its final unbroken run at ``step``, so a forecast can say which
    agents it skipped and why."""
    code, frame = rows["agent_code"], rows["frame"]
    brk = np.ones(len(frame), bool)
    brk[1:] = (code[1:] != code[:-1]) | (np.diff(frame) != step)
    run_id = np.cumsum(brk) - 1
    run_len = np.bincount(run_id)
    last = np.flatnonzero(np.r_[code[1:] != code[:-1], True])  # last row of each track
    return {
        "track_scene": rows["scene"][last],
        "track_agent": rows["agent_id"][last],
        "track_rows": np.bincount(code)[code[last]].astype(np.int64),
        "track_last_frame": frame[last].astype(np.int64),
        "track_final_run": run_len[run_id[last]].astype(np.int64),
    }
