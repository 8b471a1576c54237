import numpy as np
import pytest

from lrvq.data import DataError, dataset_info, load_dataset


def write_nba(path, n=4, seed=0, games=None):
    rng = np.random.default_rng(seed)
    traj = rng.integers(0, 9400, size=(n, 30, 11, 2)).astype(np.int16)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {} if games is None else {"game_id": np.asarray(games, np.int32)}
    np.savez_compressed(path, traj=traj, scale_ft=np.float32(0.01), dt_s=np.float32(0.2),
                        obs_len=np.int32(10), pred_len=np.int32(20), **extra)
    return traj


def write_nfl(path, n=5, seed=0, games=None):
    rng = np.random.default_rng(seed)
    traj = rng.uniform(0, 100, size=(n, 24, 23, 2)).astype(np.float32)
    source = np.arange(n, dtype=np.int8) % 3
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {} if games is None else {"game_id": np.asarray(games, np.int64)}
    np.savez_compressed(path, traj=traj, source=source, **extra)
    return traj, source


def _first_x(scenes):
    """Each scene's first agent's first x: identifies a synthetic scene."""
    return set(np.round(scenes.scenes.past[:, 0, 0, 0].numpy(), 4).tolist())


def test_val_by_video_holds_out_whole_games(tmp_path):
    games = [1, 1, 1, 2, 2, 3, 3, 3, 3, 4]
    write_nba(tmp_path / "nba" / "nba5hz_cle_train.npz", n=10, games=games)
    kw = dict(data_dir=tmp_path, val_fraction=0.2, val_by="video")
    train = load_dataset("nba-cle", "train", data_dir=tmp_path)
    fit, val = load_dataset("nba-cle", "fit", **kw), load_dataset("nba-cle", "val", **kw)
    x = train.scenes.past[:, 0, 0, 0].numpy().round(4)
    game_of = dict(zip(x.tolist(), games))
    fit_games, val_games = ({game_of[v] for v in _first_x(s)} for s in (fit, val))
    assert val_games and not fit_games & val_games  # whole games on each side
    assert len(fit) + len(val) == 10 and _first_x(fit) | _first_x(val) == _first_x(train)
    # NFL: the 2017 filter keeps each play's game with it
    write_nfl(tmp_path / "nfl" / "nfl_train.npz", n=9, games=[7, 7, 7, 8, 8, 8, 9, 9, 9])
    only = load_dataset("nfl", "val", data_dir=tmp_path, val_fraction=0.3, val_by="video", nfl_2017_only=True)
    assert len(only) == 1  # plays 0, 3, 6 are the 2017 ones, one per game: one game held out


def test_nba_game_id_of_the_wrong_length(tmp_path):
    write_nba(tmp_path / "nba" / "nba5hz_cle_train.npz", n=4, games=[1, 2, 3])
    with pytest.raises(DataError, match=r"nba5hz_cle_train.npz: 'game_id' has shape \(3,\), expected \(4,\)"):
        load_dataset("nba-cle", "train", data_dir=tmp_path)


def test_real_nba_cle_scene_carve_leaks_and_game_carve_does_not(nba_cle_data):
    """nba-cle's windows (30 frames, one every 10) overlap their neighbours: a validation carved
    by window puts frames of nearly every val window, its future included, into fit windows."""
    path = nba_cle_data / "nba" / "nba5hz_cle_train.npz"
    from lrvq.data.splits import carve_val, carve_val_by_group

    z = np.load(path)
    game, segment, offset = z["game_id"], z["segment_id"], z["offset_in_segment"]

    def shares_future(fit, val):  # val windows whose future frames (10..29) lie in a fit window
        starts = {}
        for i in fit:
            starts.setdefault((game[i], segment[i]), []).append(offset[i])
        return sum(any(f < offset[i] + 30 and f + 30 > offset[i] + 10 for f in starts.get((game[i], segment[i]), ()))
                   for i in val)

    fit, val = carve_val(len(game), 0.1, 0)
    assert shares_future(fit, val) > 0.9 * len(val)
    fit, val = carve_val_by_group(game, 0.1, 0)
    assert shares_future(fit, val) == 0 and not set(game[fit]) & set(game[val])
    assert len(load_dataset("nba-cle", "val", val_by="video")) == len(val)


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
    assert str(tmp_path / "nba" / "nba_train.npz") in msg and "not built" in msg and "docs/DATASETS.md" in msg


def test_nba_bad_shape(tmp_path):
    path = tmp_path / "nba" / "nba5hz_cle_test.npz"
    path.parent.mkdir(parents=True)
    np.savez(path, traj=np.zeros((2, 29, 11, 2), np.int16))
    with pytest.raises(DataError, match=r"nba5hz_cle_test.npz.*shape"):
        load_dataset("nba-cle", "test", data_dir=tmp_path)


def test_a_nan_position_names_the_array_and_index(tmp_path):
    """Round three: a NaN in an NFL file is refused where it is read, never scored."""
    traj = np.zeros((3, 24, 23, 2), np.float32)
    traj[2, 11, 5, 1] = np.nan
    (tmp_path / "nfl").mkdir()
    np.savez(tmp_path / "nfl" / "nfl_test.npz", traj=traj)
    with pytest.raises(DataError, match=r"nfl_test.npz: 'traj'\[2, 11, 5, 1\] \(scene 2, step 11, agent 5\) is NaN"):
        load_dataset("nfl", "test", data_dir=tmp_path)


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


def test_real_nfl(nfl_data):
    assert (len(load_dataset("nfl", "train")), len(load_dataset("nfl", "test"))) == (1016, 255)
    assert len(load_dataset("nfl", "test", nfl_2017_only=True)) == 30
    b = load_dataset("nfl", "test").scenes  # README: CV 3.2 s ADE/FDE 3.319 / 7.461 m
    import torch

    p, f = b.past.double(), b.future.double()
    k = torch.arange(1, 17, dtype=torch.float64)[None, None, :, None]
    err = (p[:, :, -1:] + k * (p[:, :, -1:] - p[:, :, -2:-1]) - f).norm(dim=-1)
    assert abs(err.mean().item() - 3.319) < 1e-3 and abs(err[..., -1].mean().item() - 7.461) < 1e-3


def test_real_nba_cle(nba_cle_data):
    assert (len(load_dataset("nba-cle", "train")), len(load_dataset("nba-cle", "test"))) == (1547, 884)
