"""bench/kmeans_time_weight.py: one draw reduced under every time weight, spread over k-means seeds."""

import importlib.util
import sys
from pathlib import Path

import pytest

import lrvq
from lrvq.sampling import select

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "bench"))


@pytest.fixture(scope="module")
def probe():
    spec = importlib.util.spec_from_file_location("kmeans_time_weight", ROOT / "bench" / "kmeans_time_weight.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def counted(probe, monkeypatch, nba_cle_data):
    """nba-cle and two held-out-game windows, with every draw of guesses and every reduction
    (its time weight and restarts) recorded."""
    model = lrvq.load("nba-cle")
    val = lrvq.load_dataset("nba-cle", "val", val_by="video").subset(range(2))
    draws, reductions = [], []
    sample = model.model.sample
    monkeypatch.setattr(model.model, "sample", lambda *a, **kw: draws.append(1) or sample(*a, **kw))
    monkeypatch.setattr(probe, "select", lambda *a, **kw: reductions.append((kw["time_weight"], kw["restarts"]))
                        or select(*a, **kw))
    return model, val, draws, reductions


def test_one_draw_is_reduced_under_each_weight_and_seed(probe, counted):
    """The guesses are drawn once per batch and shared by every (W, k-means seed): the W = 0 rows
    are the paper's k-means of that draw, a weight changes the forecasts, and the summary's
    changes are against W = 0."""
    model, val, draws, reductions = counted
    runs = probe.sweep(model, val, [0.0, 2.0], kmeans_seeds=2, seed=5, samples=30, batch_size=8, progress=False)
    assert len(draws) == 1 and sorted(w for w, _ in reductions) == [0.0, 0.0, 2.0, 2.0]
    assert runs[(0.0, 1)][0] != runs[(2.0, 1)][0]
    rows = probe.summarise(runs)
    assert [(r["time_weight"], r["restarts"]) for r in rows] == [(0.0, 1), (2.0, 1)] and rows[0]["ade_change_pct"] == 0.0
    assert rows[1]["fde_change_pct"] == pytest.approx(100 * (rows[1]["fde"] / rows[0]["fde"] - 1))
    assert all(r["ade_sd"] >= 0 and r["horizon"] == "4.0" for r in rows)


def test_restarts_are_a_second_axis_of_the_same_draw(probe, counted):
    """--restarts R reduces the same draw with the lowest-inertia of R k-means runs: one draw for
    every (W, R), the R = 1 rows equal a sweep without restarts, and the change is against W = 0, R = 1."""
    model, val, draws, reductions = counted
    runs = probe.sweep(model, val, [0.0], kmeans_seeds=2, seed=5, samples=30, batch_size=8, progress=False,
                       restarts=[1, 5])
    assert len(draws) == 1 and sorted(r for _, r in reductions) == [1, 1, 5, 5]
    plain = probe.sweep(model, val, [0.0], kmeans_seeds=2, seed=5, samples=30, batch_size=8, progress=False)
    assert runs[(0.0, 1)] == plain[(0.0, 1)]
    rows = probe.summarise(runs)
    assert [r["restarts"] for r in rows] == [1, 5] and rows[0]["fde_change_pct"] == 0.0
