import numpy as np
import pytest

from lrvq.data import DataError, dataset_info, load_dataset


def write_nba(path, n=4, seed=0):
    rng = np.random.default_rng(seed)
    traj = rng.integers(0, 9400, size=(n, 30, 11, 2)).astype(np.int16)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, traj=traj, scale_ft=np.float32(0.01), dt_s=np.float32(0.2),
                        obs_len=np.int32(10), pred_len=np.int32(20))
    return traj


def write_nfl(path, n=5, seed=0):
    rng = np.random.default_rng(seed)
    traj = rng.uniform(0, 100, size=(n, 24, 23, 2)).astype(np.float32)
    source = np.arange(n, dtype=np.int8) % 3
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, traj=traj, source=source)
    return traj, source


def test_nba_layout_and_units(tmp_path):
    traj = write_nba(tmp_path / "nba" / "nba_test.npz")
    s = load_dataset("nba", "test", data_dir=tmp_path)
    assert s.scenes.past.shape == (4, 11, 10, 2) and s.scenes.future.shape == (4, 11, 20, 2)
    metres = traj.astype(np.float64) * 0.01 / (94 / 28)
    assert np.allclose(s.scenes.past[1, 10, 3].numpy(), metres[1, 3, 10], atol=1e-5)
    assert np.allclose(s.scenes.future[2, 0, 19].numpy(), metres[2, 29, 0], atol=1e-5)
    assert s.scenes.agent_mask.all()


def test_nba_missing_benchmark_says_not_built(tmp_path):
    with pytest.raises(DataError) as e:
        load_dataset("nba", "train", data_dir=tmp_path)
    msg = str(e.value)
    assert str(tmp_path / "nba" / "nba_train.npz") in msg and "not built" in msg and "README" in msg


def test_nba_bad_shape(tmp_path):
    path = tmp_path / "nba" / "nba5hz_cle_test.npz"
    path.parent.mkdir(parents=True)
    np.savez(path, traj=np.zeros((2, 29, 11, 2), np.int16))
    with pytest.raises(DataError, match=r"nba5hz_cle_test.npz.*shape"):
        load_dataset("nba-cle", "test", data_dir=tmp_path)


def test_nfl_units_and_2017_filter(tmp_path):
    traj, source = write_nfl(tmp_path / "nfl" / "nfl_test.npz")
    s = load_dataset("nfl", "test", data_dir=tmp_path)
    assert s.scenes.past.shape == (5, 23, 8, 2) and s.scenes.future.shape == (5, 23, 16, 2)
    assert np.allclose(s.scenes.future[3, 22, 0].numpy(), traj[3, 8, 22] * 0.9144, atol=1e-4)
    only = load_dataset("nfl", "test", data_dir=tmp_path, nfl_2017_only=True)
    assert len(only) == int((source == 0).sum())
    assert np.allclose(only.scenes.past[1].numpy(), s.scenes.past[3].numpy())  # plays 0 and 3


def test_infos():
    nfl, nba = dataset_info("nfl"), dataset_info("nba-cle")
    assert (nfl.step_seconds, nfl.unit, nfl.past_len, nfl.future_len, nfl.horizons, nfl.scale) == (
        0.2, "m", 8, 16, (1.0, 2.0, 3.2), 25.0)
    assert (nba.step_seconds, nba.past_len, nba.future_len, nba.horizons, nba.scale) == (
        0.2, 10, 20, (1.0, 2.0, 3.0, 4.0), 5.0)


def test_real_nfl(real_data):
    if not (real_data / "nfl" / "nfl_test.npz").is_file():
        pytest.skip("NFL absent")
    assert (len(load_dataset("nfl", "train")), len(load_dataset("nfl", "test"))) == (1016, 255)
    assert len(load_dataset("nfl", "test", nfl_2017_only=True)) == 30
    b = load_dataset("nfl", "test").scenes  # README: CV 3.2 s ADE/FDE 3.319 / 7.461 m
    import torch

    p, f = b.past.double(), b.future.double()
    k = torch.arange(1, 17, dtype=torch.float64)[None, None, :, None]
    err = (p[:, :, -1:] + k * (p[:, :, -1:] - p[:, :, -2:-1]) - f).norm(dim=-1)
    assert abs(err.mean().item() - 3.319) < 1e-3 and abs(err[..., -1].mean().item() - 7.461) < 1e-3


def test_real_nba_cle(real_data):
    if not (real_data / "nba" / "nba5hz_cle_test.npz").is_file():
        pytest.skip("NBA CLE absent")
    assert (len(load_dataset("nba-cle", "train")), len(load_dataset("nba-cle", "test"))) == (1547, 884)
