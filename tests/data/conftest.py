"""Data-test fixtures (the private cache and ``real_data`` come from tests/conftest.py)."""

from __future__ import annotations

import pytest


@pytest.fixture
def write_sdd():
    """Writer of a synthetic TrajNet CSV: ``n_scenes`` scenes of 1-3 agents, in shuffled order."""
    import numpy as np
    import pandas as pd

    def write(root, split, n_scenes=6, seed=0):
        rng = np.random.default_rng(seed)
        rows, meta = [], 0
        for s in range(n_scenes):
            video, start = f"vid_{s % 3}", 12 * 20 * s
            for a in range(1 + s % 3):
                frames = start + 12 * np.arange(20)
                xy = rng.normal(size=2) * 100 + np.cumsum(rng.normal(size=(20, 2)), 0)
                for f, (x, y) in zip(frames, xy):
                    rows.append((f, 100 + a, x, y, video, meta))
                meta += 1
        df = pd.DataFrame(rows, columns=["frame", "trackId", "x", "y", "sceneId", "metaId"])
        df = df.sample(frac=1.0, random_state=seed)  # the reader must sort
        (root / "sdd").mkdir(parents=True, exist_ok=True)
        path = root / "sdd" / f"{split}_trajnet.csv"
        df.to_csv(path, index=False)
        return path

    return write
