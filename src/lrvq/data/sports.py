"""Team-sport sets (NFL, NBA) stored as fixed-size npz arrays: every scene has all its agents.

Each scene also carries its game (``video``, the npz's ``game_id``) so that validation can hold
out whole games (``val_by="video"``): nba-cle's windows start every 10 frames and are 30 long, so
neighbouring windows of one game share frames and a validation carved by single windows overlaps
training windows (docs/TRAINING.md, "Training": model selection).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .paths import DataError, require_file

VERSION = 3  # 2: each scene's game (``video``) for carving validation by game; 3: finite positions checked
YARD_M = 0.9144
NBA_FT_PER_LED_M = 94 / 28  # LED's metres: court length 94 ft mapped to 28 m
NBA_LED_HINT = (
    "the LED-comparable NBA benchmark is not built (the raw SportVU logs are not available); "
    "see docs/DATASETS.md, or use 'nba-cle'"
)


def _load(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: cannot read as npz: {e}") from None


def _check_traj(path: Path, traj: np.ndarray, steps: int, agents: int | None) -> None:
    if traj.ndim != 4 or traj.shape[1] != steps or traj.shape[3] != 2 or (
        agents is not None and traj.shape[2] != agents
    ):
        want = f"(N, {steps}, {agents if agents else 'A'}, 2)"
        raise DataError(f"{path}: 'traj' has shape {traj.shape}, expected {want}")
    if traj.dtype.kind not in "iuf":
        raise DataError(f"{path}: 'traj' holds {traj.dtype}, not numbers")
    bad = ~np.isfinite(traj)
    if bad.any():
        n, t, a, c = np.argwhere(bad)[0]
        raise DataError(f"{path}: 'traj'[{n}, {t}, {a}, {c}] (scene {n}, step {t}, agent {a}) is NaN or infinite; "
                        "every position must be finite")


def _games(path: Path, z: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    """``{"video": game of each scene}`` from the file's ``game_id``; empty when it has none
    (then only ``val_by="scene"`` can carve its validation)."""
    if "game_id" not in z:
        return {}
    games = np.asarray(z["game_id"])
    if games.shape != (n,):
        raise DataError(f"{path}: 'game_id' has shape {games.shape}, expected ({n},), one per scene")
    return {"video": games.astype(np.int64)}


def read_nfl(path: Path, past_len: int = 8, future_len: int = 16, nfl_2017_only: bool = False):
    """(N, 23, T, 2) metres; ``nfl_2017_only`` keeps the Big Data Bowl 2017 plays (source 0)."""
    z = _load(require_file(path))
    if "traj" not in z:
        raise DataError(f"{path}: no 'traj' array")
    traj = z["traj"]
    _check_traj(path, traj, past_len + future_len, 23)
    if nfl_2017_only:
        if "source" not in z:
            raise DataError(f"{path}: nfl_2017_only needs a 'source' array")
        keep = z["source"] == 0
        traj, z = traj[keep], {k: v[keep] if k == "game_id" else v for k, v in z.items()}
    traj = (traj.astype(np.float64) * YARD_M).astype(np.float32).transpose(0, 2, 1, 3)
    return {"past": traj[:, :, :past_len], "future": traj[:, :, past_len:], **_games(path, z, len(traj))}


def read_nba(path: Path, past_len: int = 10, future_len: int = 20):
    """(N, 11, T, 2) LED metres from int16 hundredths of a foot (ball is agent 10)."""
    z = _load(require_file(path))
    if "traj" not in z:
        raise DataError(f"{path}: no 'traj' array")
    traj = z["traj"]
    _check_traj(path, traj, past_len + future_len, 11)
    scale = float(z["scale_ft"]) if "scale_ft" in z else 0.01
    traj = (traj.astype(np.float64) * scale / NBA_FT_PER_LED_M).astype(np.float32)
    traj = traj.transpose(0, 2, 1, 3)
    return {"past": traj[:, :, :past_len], "future": traj[:, :, past_len:], **_games(path, z, len(traj))}
