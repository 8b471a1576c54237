import math

import numpy as np
import pytest
import torch

from lrvq.data import DatasetInfo, SceneSet, load_dataset, pack_scenes
from lrvq.data.stats import describe, scene_step_length

INFO = DatasetInfo("toy", 0.5, "m", 2, 2, (1.0,))


def test_counts_and_speeds():
    # scene 0: one agent moving 1 m per step; scene 1: two agents, one still, one 2 m per step
    walk = lambda v: np.stack([np.arange(4) * v, np.zeros(4)], 1).astype(np.float32)  # noqa: E731
    trajs = [np.stack([walk(1.0)]), np.stack([walk(0.0), walk(2.0)])]
    s = SceneSet(pack_scenes([t[:, :2] for t in trajs], [t[:, 2:] for t in trajs], INFO), "test")
    d = describe(s)
    assert (d["scenes"], d["agents"]) == (2, 3)
    assert d["agents_per_scene"] == {"mean": 1.5, "min": 1, "max": 2}
    # 9 steps: 3 at 2 m/s, 3 at 0, 3 at 4 m/s (unit per second = per step / 0.5 s)
    assert d["speed"]["mean"] == pytest.approx(2.0)
    assert d["speed"]["p50"] == pytest.approx(2.0) and d["speed"]["max"] == pytest.approx(4.0)
    assert d["unit"] == "m" and d["split"] == "test"
    # per scene, the agents' mean observed step (pasts only, unit per step): 1 and (0 + 2) / 2
    assert d["scene_step"] == {"p50": 1.0, "p90": 1.0, "p99": 1.0, "max": 1.0}
    b = s.scenes
    assert scene_step_length(b.past, b.agent_mask).tolist() == [1.0, 1.0]
    assert scene_step_length(b.past, b.agent_mask & torch.tensor([[True, False], [False, True]])).tolist() == [1.0, 2.0]


def test_empty_set():
    empty = np.zeros((0, 1, 2, 2), np.float32)
    s = SceneSet(pack_scenes(empty, empty, INFO), "val")
    d = describe(s)
    assert d["scenes"] == 0 and d["agents"] == 0 and math.isnan(d["speed"]["mean"])
    assert math.isnan(d["scene_step"]["p50"])


def test_real_sdd():
    d = describe(load_dataset("sdd", "test"))
    assert (d["scenes"], d["agents"], d["agents_per_scene"]["max"]) == (1999, 2829, 14)
    assert 20 < d["speed"]["mean"] < 35  # px/s of pedestrians seen from a drone
