"""Carving a validation split out of a training split, by whole scenes.

Whole scenes (never single agents) go to validation so that no social context leaks between
"fit" and "val". The carve depends only on the number of scenes, ``val_fraction`` and
``split_seed``, so it is reproducible across machines.
"""

from __future__ import annotations

import numpy as np

from .paths import DataError

SPLITS = ("train", "val", "fit", "test")


def carve_val(num_scenes: int, val_fraction: float = 0.1, split_seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Sorted scene indices ``(fit, val)``: disjoint, together ``range(num_scenes)``.

    ``round(val_fraction * num_scenes)`` scenes go to val, at least one when the fraction is
    positive and there are two or more scenes, and never all of them.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise DataError(f"val_fraction must be in [0, 1), got {val_fraction}")
    n_val = int(round(val_fraction * num_scenes))
    if val_fraction > 0 and num_scenes >= 2:
        n_val = min(max(n_val, 1), num_scenes - 1)
    perm = np.random.default_rng(split_seed).permutation(num_scenes)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def check_split(split: str) -> str:
    if split not in SPLITS:
        raise DataError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
    return split
