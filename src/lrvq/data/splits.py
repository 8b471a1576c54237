"""Carving a validation split out of a training split, by whole scenes or whole videos.

Whole scenes (never single agents) go to validation so that no social context leaks between
"fit" and "val". The carve depends only on the number of scenes (or the scenes' video labels),
``val_fraction`` and ``split_seed``, so it is reproducible across machines.

``val_by="video"`` holds out whole videos instead (SDD videos, ETH/UCY recordings, NBA and NFL
games): SDD's test split is made of other videos, an ETH/UCY test scene is a recording absent
from training and the sports test splits are other games, so a validation split of unseen
videos measures what test measures (generalisation to a new camera, place, scale or game),
where scenes carved from the training videos (or ETH/UCY's val/ folder, cut from the same
recordings as train/) do not. Where windows overlap in time (nba-cle: 30 frames every 10),
carving by scene even puts frames of a validation window, its future included, into training
windows.
"""

from __future__ import annotations

import numpy as np

from .paths import DataError

SPLITS = ("train", "val", "fit", "test")
VAL_BY = ("scene", "video")


def _check_fraction(val_fraction: float) -> None:
    if not 0.0 <= val_fraction < 1.0:
        raise DataError(f"val_fraction must be in [0, 1), got {val_fraction}")


def carve_val(num_scenes: int, val_fraction: float = 0.1, split_seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Sorted scene indices ``(fit, val)``: disjoint, together ``range(num_scenes)``.

    ``round(val_fraction * num_scenes)`` scenes go to val, at least one when the fraction is
    positive and there are two or more scenes, and never all of them.
    """
    _check_fraction(val_fraction)
    n_val = int(round(val_fraction * num_scenes))
    if val_fraction > 0 and num_scenes >= 2:
        n_val = min(max(n_val, 1), num_scenes - 1)
    perm = np.random.default_rng(split_seed).permutation(num_scenes)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def carve_val_by_group(groups: np.ndarray, val_fraction: float = 0.1,
                       split_seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Sorted scene indices ``(fit, val)`` with whole groups (videos) on each side.

    ``groups[i]`` labels scene ``i``. Groups are taken in a seeded random order until val holds
    at least ``round(val_fraction * num_scenes)`` scenes; at least one group goes to val when
    the fraction is positive and there are two or more groups, and never all of them.
    """
    _check_fraction(val_fraction)
    groups = np.asarray(groups)
    names, sizes = np.unique(groups, return_counts=True)
    if val_fraction == 0 or len(names) < 2:
        return np.arange(len(groups)), np.arange(0)
    perm = np.random.default_rng(split_seed).permutation(len(names))
    order, sizes = names[perm], sizes[perm]
    target = max(int(round(val_fraction * len(groups))), 1)
    n_groups = min(int(np.searchsorted(np.cumsum(sizes), target)) + 1, len(names) - 1)
    is_val = np.isin(groups, order[:n_groups])
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def check_val_by(val_by: str) -> str:
    if val_by not in VAL_BY:
        raise DataError(f"unknown val_by {val_by!r}; known: {', '.join(VAL_BY)}")
    return val_by


def check_split(split: str) -> str:
    if split not in SPLITS:
        raise DataError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
    return split
