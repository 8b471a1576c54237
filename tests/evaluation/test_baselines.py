import math

import numpy as np
import pytest
import torch

from lrvq.data.batch import DatasetInfo, SceneSet, pack_scenes
from lrvq.evaluation.baselines import (
    ConstantVelocity,
    SampledConstantVelocity,
    get_baseline,
)
from lrvq.metrics import compute_metrics

INFO = DatasetInfo("toy", 0.4, "px", 8, 12, (4.8,))


def _straight_lines(counts, seed=0):
    """Scenes of agents on exact constant-velocity lines (past then future)."""
    rng = np.random.default_rng(seed)
    t = np.arange(-7, 13, dtype=np.float64)[:, None]  # 8 past steps (-7..0), 12 future (1..12)
    past, future = [], []
    for n in counts:
        start = rng.normal(0, 50, (n, 1, 2))
        vel = rng.normal(0, 3, (n, 1, 2))
        traj = start + t[None] * vel
        past.append(traj[:, :8].astype(np.float32))
        future.append(traj[:, 8:].astype(np.float32))
    return pack_scenes(past, future, INFO)


def _noisy_walks(counts, seed=0):
    """Agents that turn and change speed, so sampled CV has something to fit."""
    rng = np.random.default_rng(seed)
    past, future = [], []
    for n in counts:
        heading = rng.uniform(0, 2 * np.pi, (n, 1)) + np.cumsum(rng.normal(0, 0.15, (n, 20)), 1)
        speed = np.exp(rng.normal(1, 0.3, (n, 1)) + np.cumsum(rng.normal(0, 0.05, (n, 20)), 1))
        steps = np.stack([np.cos(heading), np.sin(heading)], -1) * speed[..., None]
        traj = np.cumsum(steps, 1) + rng.normal(0, 30, (n, 1, 2))
        past.append(traj[:, :8].astype(np.float32))
        future.append(traj[:, 8:].astype(np.float32))
    return SceneSet(pack_scenes(past, future, INFO), "fit")


def test_cv_exact_on_straight_lines():
    batch = _straight_lines([3, 1, 2])
    pred = ConstantVelocity().predict(batch)
    assert pred.shape == (3, 3, 1, 12, 2)
    out = compute_metrics(pred, batch, coherent=True)["4.8"]
    assert out["ade"] == pytest.approx(0, abs=1e-3) and out["fde"] == pytest.approx(0, abs=1e-3)


def test_sampled_cv_shapes_seed_and_padding():
    batch = _straight_lines([4, 1, 2])  # padded to A=4
    model = SampledConstantVelocity(sigma_speed=0.2, sigma_heading=0.3)
    a = model.predict(batch, 20, generator=torch.Generator().manual_seed(3))
    b = model.predict(batch, 20, generator=torch.Generator().manual_seed(3))
    c = model.predict(batch, 20, generator=torch.Generator().manual_seed(4))
    assert a.shape == (3, 4, 20, 12, 2) and torch.isfinite(a).all()
    assert torch.equal(a, b) and not torch.equal(a, c)
    # samples differ from each other, and all start from the last observed position's line
    assert a[0, 0].std(0).sum() > 0
    # zero noise reduces to constant velocity
    zero = SampledConstantVelocity(0.0, 0.0).predict(batch, 5, torch.Generator().manual_seed(0))
    cv = ConstantVelocity().predict(batch, 5)
    assert torch.allclose(zero, cv, atol=1e-4)


def test_sampled_cv_fit_gives_positive_sigmas_and_beats_cv():
    fit_set = _noisy_walks([3] * 60, seed=1)
    model = SampledConstantVelocity().fit(fit_set, k=20, seed=0)
    assert math.isfinite(model.sigma_speed) and model.sigma_speed > 0
    assert math.isfinite(model.sigma_heading) and model.sigma_heading > 0
    assert model.params()["fit_agents"] == 180
    test = _noisy_walks([3] * 30, seed=2)
    sampled = compute_metrics(
        model.predict(test.scenes, 20, torch.Generator().manual_seed(0)), test.scenes, coherent=True)["4.8"]
    cv = compute_metrics(ConstantVelocity().predict(test.scenes), test.scenes, coherent=True)["4.8"]
    assert sampled["ade"] < cv["ade"]


def test_get_baseline():
    assert isinstance(get_baseline("cv"), ConstantVelocity)
    assert isinstance(get_baseline("cv-sampled"), SampledConstantVelocity)
    with pytest.raises(ValueError):
        get_baseline("nope")
    with pytest.raises(RuntimeError):
        SampledConstantVelocity().predict(_straight_lines([1]), 2)
