"""forecast_csv: tracks CSV in, one row per (agent-window, sample, step) out."""

import numpy as np
import pandas as pd
import pytest
import torch

from lrvq.data import DataError
from lrvq.evaluation.predict import forecast_csv
from lrvq.models.lrvq import LRVQ
from lrvq.models.vqvae import VQVAE
from tests.synthetic import INFO, tiny_config

torch.set_num_threads(1)

STEP, K, T = 10, 3, INFO.future_len
COLUMNS = ["scene", "agent_id", "obs_end_frame", "sample", "step", "frame", "x", "y", "coherent"]


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LRVQ_CACHE", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    cfg = tiny_config()
    return LRVQ(VQVAE(cfg.model, INFO.past_len, INFO.future_len, INFO.scale), cfg.prior, 1.0).eval()


# (scene, agent_id, first frame, number of frames): scene "a" ends at frame 130, "b" at 230;
# agent 3 of "a" leaves at frame 90, so it is not in "a"'s latest window (frames 60..130).
TRACKS = [("a", "1", 0, 14), ("a", "2", 0, 14), ("a", "3", 0, 10), ("b", "1", 100, 14), ("b", "7", 110, 13)]


def _write(path, tracks=TRACKS, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for scene, agent, first, n in tracks:
        xy = rng.normal(size=2) * 5 + np.cumsum(rng.normal(size=(n, 2)) * 0.3, 0)
        rows += [(first + STEP * i, agent, x, y, scene) for i, (x, y) in enumerate(xy)]
    df = pd.DataFrame(rows, columns=["frame", "agent_id", "x", "y", "scene"])
    df.sample(frac=1.0, random_state=seed).to_csv(path, index=False)  # any row order
    return df


def _check_rows(table):
    assert list(table.columns) == COLUMNS
    assert (table["frame"] == table["obs_end_frame"] + table["step"] * STEP).all()
    assert np.isfinite(table[["x", "y"]].to_numpy()).all()
    groups = table.groupby(["scene", "agent_id", "obs_end_frame"])
    for _, g in groups:
        assert len(g) == K * T
        assert sorted(set(zip(g["sample"], g["step"]))) == [(s, t) for s in range(K) for t in range(1, T + 1)]
    return groups.ngroups


def test_latest_window_of_each_scene(tmp_path, model):
    _write(tmp_path / "tracks.csv")
    out = tmp_path / "out" / "forecast.csv"
    table = forecast_csv(model, tmp_path / "tracks.csv", out, k=K, num_samples=6, steps=2, progress=False)
    assert _check_rows(table) == 4
    assert len(table) == 4 * K * T
    keys = set(zip(table["scene"].astype(str), table["agent_id"].astype(str), table["obs_end_frame"]))
    assert keys == {("a", "1", 130), ("a", "2", 130), ("b", "1", 230), ("b", "7", 230)}
    back = pd.read_csv(out, dtype={"scene": str, "agent_id": str})
    assert list(back.columns) == COLUMNS and len(back) == len(table)
    assert np.allclose(back[["x", "y"]].to_numpy(), table[["x", "y"]].to_numpy(), atol=1e-4)
    again = forecast_csv(model, tmp_path / "tracks.csv", tmp_path / "again.csv", k=K, num_samples=6, steps=2,
                         progress=False)
    pd.testing.assert_frame_equal(table, again)  # seeded


def test_all_windows_gives_every_window(tmp_path, model):
    _write(tmp_path / "tracks.csv")
    table = forecast_csv(model, tmp_path / "tracks.csv", tmp_path / "all.csv", k=K, num_samples=6,
                         select="uniform", steps=2, all_windows=True, batch_size=4, progress=False)
    # "a": windows start at 0..60 (7), agent 3 in the first 3 -> 17 agent-windows;
    # "b": starts 100..160 (7), agent 7 (from frame 110) in all but the first -> 13
    assert _check_rows(table) == 17 + 13
    a3 = table[(table["scene"].astype(str) == "a") & (table["agent_id"].astype(str) == "3")]
    assert sorted(a3["obs_end_frame"].unique()) == [70, 80, 90]
    b1 = table[(table["scene"].astype(str) == "b") & (table["agent_id"].astype(str) == "1")]
    assert sorted(b1["obs_end_frame"].unique()) == list(range(170, 231, 10))


def test_bad_csv_names_the_line_and_writes_nothing(tmp_path, model):
    df = _write(tmp_path / "tracks.csv")
    df = df.sort_values(["scene", "agent_id", "frame"]).reset_index(drop=True)
    df["x"] = df["x"].astype(object)
    df.loc[5, "x"] = "nan"
    df.to_csv(tmp_path / "bad.csv", index=False)
    out = tmp_path / "out.csv"
    with pytest.raises(DataError, match=r"line 7, column 'x'.*NaN"):
        forecast_csv(model, tmp_path / "bad.csv", out, k=K, num_samples=6, steps=2, progress=False)
    assert not out.exists() and list(tmp_path.glob("*.tmp")) == []


def test_too_short_tracks_are_a_data_error(tmp_path, model):
    _write(tmp_path / "short.csv", [("a", "1", 0, 5)])
    with pytest.raises(DataError, match="no window long enough"):
        forecast_csv(model, tmp_path / "short.csv", tmp_path / "o.csv", k=K, num_samples=6, progress=False)
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("select, coherent", [("kmeans", False), ("kmeans-scene", True), ("uniform", True)])
def test_coherent_column_says_whether_a_sample_index_is_one_scene_future(tmp_path, model, select, coherent):
    _write(tmp_path / "tracks.csv")
    table = forecast_csv(model, tmp_path / "tracks.csv", tmp_path / "out.csv", k=K, num_samples=6,
                         select=select, steps=2, progress=False)
    assert (table["coherent"] == coherent).all()
    assert (pd.read_csv(tmp_path / "out.csv")["coherent"] == coherent).all()


def test_the_shipped_example_scene_gives_forecasts_for_each_of_its_agents(tmp_path):
    """The bundled example sdd_nexus_3 (the README's predict example) with the shipped SDD model: every
    one of its four pedestrians gets K forecasts of 12 steps, starting near where it was last seen
    and moving on the way it walked (all four walk towards +x)."""
    import lrvq
    from lrvq.resources import example_file

    example = example_file("sdd_nexus_3")
    tracks = pd.read_csv(example, dtype={"agent_id": str})
    assert len(tracks) <= 300 and set(tracks.columns) == {"scene", "frame", "agent_id", "x", "y"}
    out = forecast_csv(lrvq.load("sdd").model, example, tmp_path / "f.csv", k=4, num_samples=8, steps=2, seed=0,
                       progress=False)
    assert sorted(out.agent_id.unique()) == sorted(tracks.agent_id.unique())
    assert len(out) == tracks.agent_id.nunique() * 4 * 12
    last = tracks.sort_values("frame").groupby("agent_id").last()
    first_step = out[out.step == out.step.min()].groupby("agent_id")[["x", "y"]].mean()
    assert (np.hypot(*(first_step - last[["x", "y"]]).to_numpy().T) < 40).all()
    final = out[out.step == out.step.max()].groupby("agent_id").x.median()
    assert (final > last.x).all()
