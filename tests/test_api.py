"""The public API: lrvq.load, Forecaster.predict on scenes and plain arrays, lrvq.evaluate, Results.

The shipped models make these tests run without any dataset: ``sdd`` (pixels) for plain
arrays, ``ethucy-eth`` (metres, 8 past + 12 future steps of 0.4 s) for the synthetic scenes.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import lrvq
from tests.synthetic import INFO, scenes

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(k=4, samples=8, steps=2)  # cheap sampling settings


@pytest.fixture(scope="module")
def sdd():
    return lrvq.load("sdd")


@pytest.fixture(scope="module")
def eth():
    return lrvq.load("ethucy-eth")


def _walks(b, a, seed=0, scale=50.0):
    """Random-walk pasts (b, a, 8, 2) at the SDD scale (pixels)."""
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(size=(b, a, 8, 2)) * scale / 20, axis=2).astype(np.float32) + 300


def test_load_imports_no_training_code():
    code = ("import sys, lrvq; f = lrvq.load('sdd'); "
            "print(sorted(m for m in sys.modules if m.startswith('lrvq.training') or m == 'lrvq.cli'))")
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_load_names_what_it_loaded(sdd, tmp_path):
    assert (sdd.dataset, sdd.unit, sdd.past_len, sdd.future_len) == ("sdd", "px", 8, 12)
    assert "sdd" in repr(sdd) and not sdd.model.training
    with pytest.raises(FileNotFoundError, match="no file or folder .*nothing exists, and it is not the name of a shipped model"):
        lrvq.load(tmp_path / "nothing")


def test_predict_on_a_padded_array_gives_shape_unit_and_nan_padding(sdd):
    past = _walks(2, 3)
    mask = np.array([[True, True, True], [True, True, False]])
    f = sdd.predict(past, mask=mask, select="kmeans", **SMALL)
    assert isinstance(f, lrvq.Forecast)
    assert f.positions.shape == (2, 3, 4, 12, 2) and f.unit == "px" and f.step_seconds == 0.4
    assert np.isfinite(f.positions[mask]).all() and np.isnan(f.positions[~mask]).all()
    assert (f.mask == mask).all() and f.scene(1).shape == (2, 4, 12, 2)
    # forecasts start near each agent's last observed position, in pixels
    first_step = f.positions[mask][:, :, 0]
    assert (np.linalg.norm(first_step - past[mask][:, None, -1], axis=-1) < 100).all()


def test_forecast_plot_draws_the_scene_and_its_modes(sdd, tmp_path):
    """``Forecast.plot`` (and ``lrvq.plot``): a figure of the pasts it forecast from, in the
    model's unit with SDD's y pointing down; the modes view only for scene-coherent forecasts."""
    past = _walks(2, 3)
    f = sdd.predict(past, select="kmeans-scene", **SMALL)
    assert f.past.shape == past.shape and f.future is None and f.dataset == "sdd"
    fig = f.plot(1)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x (px)" and "pointing down" in ax.get_ylabel()
    (x0, x1), (y1, y0) = ax.get_xlim(), ax.get_ylim()
    assert ((past[1][..., 0] > x0) & (past[1][..., 0] < x1) & (past[1][..., 1] > y0) & (past[1][..., 1] < y1)).all()
    assert len(lrvq.plot(f, 0, modes=True).axes) >= SMALL["k"]
    assert lrvq.plot(f, 0, tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="not scene-coherent"):
        sdd.predict(past, select="kmeans", **SMALL).plot(0, modes=True)
    with pytest.raises(ValueError, match="outside 0..1"):
        f.plot(2)


def test_list_padded_and_nan_padded_inputs_give_the_same_forecasts(sdd):
    past = _walks(2, 3, seed=1)
    mask = np.array([[True, True, True], [True, False, False]])
    padded = sdd.predict(past, mask=mask, **SMALL).positions
    listed = sdd.predict([past[0], past[1, :1]], **SMALL).positions
    nan_padded = np.where(mask[..., None, None], past, np.nan)
    from_nan = sdd.predict(nan_padded, **SMALL).positions
    np.testing.assert_array_equal(padded[mask], listed[mask])
    np.testing.assert_array_equal(padded[mask], from_nan[mask])
    assert sdd.predict(past[0], **SMALL).positions.shape == (1, 3, 4, 12, 2)  # one scene (A, Tp, 2)
    # the same seed gives the same forecasts, another seed others
    np.testing.assert_array_equal(padded, sdd.predict(past, mask=mask, **SMALL).positions)
    assert not np.allclose(padded[mask], sdd.predict(past, mask=mask, seed=1, **SMALL).positions[mask])


def test_coherence_follows_the_select_mode(sdd):
    past = _walks(1, 2)
    assert sdd.predict(past, k=3, select="none", steps=2).coherent is True
    assert sdd.predict(past, select="kmeans", **SMALL).coherent is False
    assert sdd.predict(past, select="uniform", **SMALL).coherent is True  # one index set per scene
    assert sdd.predict(past, select="kmeans-scene", **SMALL).coherent is True


def test_evaluate_selections_one_draw_equals_each_alone(sdd):
    import lrvq

    scenes = lrvq.load_dataset("sdd", "test").subset(range(4))
    runs = lrvq.evaluate_selections(sdd, scenes, k=3, samples=6, selects=("kmeans", "kmeans-scene"), steps=2)
    assert [r.extra["select"] for r in runs] == ["kmeans", "kmeans-scene"]
    assert runs[0].horizons["4.8"]["joint_ade"] is None and runs[0].extra["coherent"] is False
    alone = lrvq.evaluate(sdd, scenes, k=3, samples=6, select="kmeans-scene", steps=2)
    assert alone.horizons == runs[1].horizons and alone.horizons["4.8"]["joint_ade"] is not None


def test_predict_rejects_bad_input_with_clear_errors(sdd):
    past = _walks(1, 2)
    with pytest.raises(ValueError, match="6 steps; this model needs 8"):
        sdd.predict(past[:, :, :6], **SMALL)
    bad = past.copy()
    bad[0, 1, 3, 0] = np.inf
    with pytest.raises(ValueError, match="scene 0, agent 1: past has NaN"):
        sdd.predict(bad, mask=np.ones((1, 2), bool), **SMALL)
    with pytest.raises(ValueError, match="mask must be"):
        sdd.predict(past, mask=np.ones((1, 3), bool), **SMALL)
    with pytest.raises(ValueError, match="scene 1: past must be"):
        sdd.predict([past[0], past[0, 0]], **SMALL)
    with pytest.raises(ValueError, match="unknown method 'best'"):
        sdd.predict(past, select="best", **SMALL)
    with pytest.raises(ValueError, match="in 'm'"):
        sdd.predict(scenes(2), **SMALL)  # metres into a pixel model


def test_evaluate_scores_exactly_what_predict_forecasts(eth):
    sset = scenes(10)
    f = eth.predict(sset, seed=3, **SMALL)
    r = lrvq.evaluate(eth, sset, seed=3, **SMALL)
    mask = sset.scenes.agent_mask.numpy()
    err = np.linalg.norm(f.positions - sset.scenes.future.numpy()[:, :, None], axis=-1)  # (B, A, K, T)
    ade = err.mean(-1).min(-1)[mask].mean()
    fde = err[..., -1].min(-1)[mask].mean()
    assert r.horizons["4.8"]["ade"] == pytest.approx(ade, rel=1e-5)
    assert r.horizons["4.8"]["fde"] == pytest.approx(fde, rel=1e-5)
    assert (r.k, r.num_scenes, r.num_agents, r.unit) == (4, 10, sset.num_agents, "m")
    assert r.method == "lrvq 8->4 kmeans" and r.extra["checkpoint"] == "ethucy-eth"
    assert r.summary is None


def test_evaluate_with_diagnostics_adds_prior_and_reconstruction(eth):
    r = lrvq.evaluate(eth, scenes(4), k=3, select="none", steps=2, diagnostics=True)
    assert r.method == "lrvq N=K=3" and r.extra["params"]["select"] == "none"
    assert 0.0 <= r.extra["prior"]["acc"] <= 1.0 and r.extra["reconstruction"]["recon_ade"] > 0
    assert "prior code accuracy" in r.summary


def _as_dataset(sset, name, unit):
    """The synthetic scenes relabelled as another dataset's (same shapes, so only the label differs)."""
    import dataclasses

    from lrvq.data.batch import SceneSet

    info = dataclasses.replace(sset.info, name=name, unit=unit)
    return SceneSet(dataclasses.replace(sset.scenes, info=info), sset.split)


def test_evaluate_refuses_another_datasets_scenes(eth):
    sset = scenes(4)
    # SDD's shapes (8 past, 12 future) fit the eth model: only the dataset check stops it
    with pytest.raises(ValueError, match=r"trained on ethucy:eth \(unit m\), not on sdd \(unit px\).*allow_other_dataset"):
        lrvq.evaluate(eth, _as_dataset(sset, "sdd", "px"), **SMALL)
    with pytest.raises(ValueError, match="not on sdd"):
        lrvq.evaluate_selections(eth, _as_dataset(sset, "sdd", "px"), selects=("kmeans",), **SMALL)
    # a known dataset of the same unit is refused too (another scene layout, rate or task)
    with pytest.raises(ValueError, match="not on nba-cle"):
        lrvq.evaluate(eth, _as_dataset(sset, "nba-cle", "m"), **SMALL)
    # scenes of no known dataset: refused only in another unit
    with pytest.raises(ValueError, match="not on mine"):
        lrvq.evaluate(eth, _as_dataset(sset, "mine", "px"), **SMALL)
    ok = lrvq.evaluate(eth, _as_dataset(sset, "mine", "m"), **SMALL)
    same_family = lrvq.evaluate(eth, _as_dataset(sset, "ethucy:hotel", "m"), **SMALL)
    assert ok.horizons == same_family.horizons == lrvq.evaluate(eth, sset, **SMALL).horizons
    with pytest.warns(UserWarning, match="not on sdd"):
        allowed = lrvq.evaluate(eth, _as_dataset(sset, "sdd", "px"), allow_other_dataset=True, **SMALL)
    assert allowed.num_agents == ok.num_agents


def test_baselines_behind_the_same_call():
    sset = scenes(12)
    cv = lrvq.evaluate("cv", sset, k=20)
    assert cv.k == 1 and cv.method == "cv" and cv.dataset == INFO.name
    sampled = lrvq.evaluate("cv-sampled", sset, k=5, fit=scenes(30, seed=1))
    assert sampled.k == 5 and sampled.extra["params"]["sigma_speed"] > 0
    # five perturbed samples do at least as well as the one constant-velocity guess they perturb
    assert sampled.horizons["4.8"]["ade"] < cv.horizons["4.8"]["ade"] * 1.5
    with pytest.raises(ValueError, match=r"unknown baseline 'sdd'.*lrvq.load\('sdd'\)"):
        lrvq.evaluate("sdd", sset)
    with pytest.raises(TypeError, match="SceneSet"):
        lrvq.evaluate("cv", np.zeros((1, 2, 8, 2)))


def test_results_table_and_json_round_trip(tmp_path):
    r = lrvq.evaluate("cv", scenes(6))
    table = r.table()
    assert "2.0 s" in table and "4.8 s" in table and "cv joint" in table and str(r) == table
    path = r.to_json(tmp_path / "r.json")
    record = json.loads(path.read_text())
    assert list(record)[:4] == ["dataset", "split", "method", "k"]
    back = lrvq.Results.from_json(path)
    assert back == r
    with pytest.raises(ValueError, match="unknown fields"):
        lrvq.Results.from_dict({**record, "oops": 1})


def test_load_dataset_is_public():
    s = lrvq.load_dataset("sdd", "test").subset(range(3))
    assert len(s) == 3 and s.info.unit == "px"


def test_a_default_learned_reducer_of_fixed_k_gives_way_to_kmeans_for_another_k(tiny_runs):
    """A file whose reducer makes K forecasts (design attend) defaults to it at that K; asked for
    another k by default it reduces by k-means with a warning, and by name it is an error."""
    import pytest

    from lrvq.config import Config

    fc = lrvq.load(tiny_runs.root / "prior" / "best.safetensors")
    fc.model.attach_reducer(Config.load(None, ["reducer.design=attend", "reducer.k=4", "reducer.min_samples=4",
                                               "reducer.d_model=8", "reducer.heads=2"]).reducer)
    fc.default_select = "learned"
    assert fc.sampler_defaults(None, None, 4) == (200, "learned")
    with pytest.warns(UserWarning, match="makes K=4 forecasts, not k=3: reducing by kmeans"):
        assert fc.sampler_defaults(None, None, 3) == (200, "kmeans")
    with pytest.raises(ValueError, match="makes K=4 forecasts, got k=3"):
        fc.predict(tiny_runs.val, k=3, samples=6, select="learned", steps=2)


def test_warnings_of_the_api_name_the_callers_line():
    """Round three: not torch's no_grad wrapper, not an lrvq helper: the line that called lrvq."""
    import warnings

    model = lrvq.load("sdd")  # its default reducer makes K = 20: asked for 3, it warns and uses k-means
    scenes = lrvq.load_dataset("sdd", "test").subset([0])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.predict(scenes, k=3, samples=6, steps=2)
    (w,) = [w for w in caught if "learned reducer makes K=20" in str(w.message)]
    assert w.filename == __file__
