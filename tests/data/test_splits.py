import numpy as np
import pytest

from lrvq.data import DataError, load_dataset
from lrvq.data.splits import carve_val, carve_val_by_group


def test_carve_is_deterministic_disjoint_and_complete():
    fit, val = carve_val(1000, 0.1, 0)
    fit2, val2 = carve_val(1000, 0.1, 0)
    assert np.array_equal(val, val2) and np.array_equal(fit, fit2)
    assert len(val) == 100
    assert not set(fit) & set(val)
    assert np.array_equal(np.sort(np.concatenate([fit, val])), np.arange(1000))
    assert not np.array_equal(carve_val(1000, 0.1, 1)[1], val)


def test_carve_edge_cases():
    assert len(carve_val(5, 0.0)[1]) == 0
    assert len(carve_val(5, 0.01)[1]) == 1  # at least one scene
    assert len(carve_val(1, 0.5)[1]) == 0  # never all of them
    with pytest.raises(DataError):
        carve_val(10, 1.0)


def _scene_keys(s):
    """Identify scenes by content, independent of padding."""
    b = s.scenes
    return {(int(i), float(b.past[k][b.agent_mask[k]].sum())) for k, i in enumerate(b.scene_ids)}


def test_fit_and_val_partition_train_by_whole_scenes(tmp_path, write_sdd):

    write_sdd(tmp_path, "train", n_scenes=40)
    train = load_dataset("sdd", "train", data_dir=tmp_path)
    fit = load_dataset("sdd", "fit", data_dir=tmp_path, val_fraction=0.25, split_seed=3)
    val = load_dataset("sdd", "val", data_dir=tmp_path, val_fraction=0.25, split_seed=3)
    assert (fit.split, val.split) == ("fit", "val")
    assert len(val) == 10 and len(fit) == 30
    assert not _scene_keys(fit) & _scene_keys(val)
    assert _scene_keys(fit) | _scene_keys(val) == _scene_keys(train)
    assert fit.num_agents + val.num_agents == train.num_agents
    again = load_dataset("sdd", "val", data_dir=tmp_path, val_fraction=0.25, split_seed=3)
    other = load_dataset("sdd", "val", data_dir=tmp_path, val_fraction=0.25, split_seed=4)
    assert np.array_equal(again.scenes.scene_ids, val.scenes.scene_ids)
    assert not np.array_equal(other.scenes.scene_ids, val.scenes.scene_ids)


def test_unknown_split(tmp_path):
    with pytest.raises(DataError, match="unknown split"):
        load_dataset("sdd", "dev", data_dir=tmp_path)


def test_carve_by_group_keeps_whole_groups_and_is_deterministic():
    groups = np.repeat(np.arange(12), np.arange(1, 13))  # 12 groups of 1..12 scenes (78 scenes)
    fit, val = carve_val_by_group(groups, 0.2, 0)
    assert np.array_equal(np.sort(np.concatenate([fit, val])), np.arange(len(groups)))
    assert not set(groups[fit]) & set(groups[val])  # no group on both sides
    assert len(val) >= round(0.2 * len(groups))  # whole groups until the target is reached
    smallest_over = len(val) - np.bincount(groups[val]).max()  # one group fewer falls short
    assert smallest_over < round(0.2 * len(groups))
    fit2, val2 = carve_val_by_group(groups, 0.2, 0)
    assert np.array_equal(val, val2)
    assert any(not np.array_equal(carve_val_by_group(groups, 0.2, s)[1], val) for s in (1, 2, 3))


def test_carve_by_group_edge_cases():
    assert len(carve_val_by_group(np.array([0, 0, 1, 1]), 0.0)[1]) == 0
    assert len(carve_val_by_group(np.array([0, 0, 0]), 0.5)[1]) == 0  # one group: never all of it
    fit, val = carve_val_by_group(np.array([0, 1, 1, 1]), 0.9, 0)  # never every group
    assert len(fit) > 0 and len(val) > 0
    with pytest.raises(DataError):
        carve_val_by_group(np.array([0, 1]), 1.0)


def test_val_by_video_holds_out_whole_sdd_videos(tmp_path, write_sdd):
    # the synthetic videos differ by agent count (vid_k has k + 1 agents per scene), so the
    # agents per scene say which video a scene came from
    write_sdd(tmp_path, "train", n_scenes=30)
    train = load_dataset("sdd", "train", data_dir=tmp_path)
    fit = load_dataset("sdd", "fit", data_dir=tmp_path, val_fraction=0.3, val_by="video")
    val = load_dataset("sdd", "val", data_dir=tmp_path, val_fraction=0.3, val_by="video")
    videos = lambda s: set(s.scenes.agent_mask.sum(1).tolist())  # noqa: E731
    assert len(videos(val)) == 1 and not videos(fit) & videos(val)
    assert len(fit) + len(val) == len(train) and len(val) == 10
    assert _scene_keys(fit) | _scene_keys(val) == _scene_keys(train)
    by_scene = load_dataset("sdd", "val", data_dir=tmp_path, val_fraction=0.3)
    assert len(videos(by_scene)) > 1  # the default still carves scenes from every video


def test_val_by_video_is_refused_where_scenes_have_no_video(tmp_path):
    csv = tmp_path / "tracks.csv"
    csv.write_text("scene,frame,agent_id,x,y\n")
    with pytest.raises(DataError, match="val_by='video' needs"):
        load_dataset(f"csv:{csv}", "val", val_by="video")
    nba = tmp_path / "nba" / "nba5hz_cle_train.npz"  # a sports file without game_id
    nba.parent.mkdir()
    np.savez(nba, traj=np.zeros((4, 30, 11, 2), np.int16))
    with pytest.raises(DataError, match=r"nba5hz_cle_train.npz: no 'game_id' array"):
        load_dataset("nba-cle", "fit", data_dir=tmp_path, val_by="video")
    assert len(load_dataset("nba-cle", "fit", data_dir=tmp_path, val_fraction=0.25)) == 3  # by scene still works
    with pytest.raises(DataError, match="unknown val_by"):
        load_dataset("sdd", "val", data_dir=tmp_path, val_by="game")


def test_subset_takes_scene_indices_and_slices_and_refuses_the_rest(write_sdd, tmp_path):
    """Round three: the API's checks match the CLI's; never a torch message, never a coercion."""
    import torch

    write_sdd(tmp_path, "test", n_scenes=6)
    s = load_dataset("sdd", "test", data_dir=tmp_path)
    assert len(s.subset([0, 2])) == 2 and len(s.subset(range(3))) == 3 and len(s.subset(np.array([5]))) == 1
    assert len(s.subset(slice(0, 3))) == 3 and len(s.subset(slice(None, None, -2))) == 3
    assert len(s.subset(torch.tensor([1, 4]))) == 2
    for bad, message in (("01", "not str"), (3, "not int"), ([0.0, 1.0], "float64 values"), ([True, False], "bools"),
                         ([-1], "index -1 is out of range"), ([6], "index 6 is out of range: this set has 6 scenes"),
                         ([], "subset of no scenes"), (torch.tensor([0], device="meta"), "not a tensor on meta"),
                         ([[0, 1]], "shape")):
        with pytest.raises(ValueError, match=message):
            s.subset(bad)


def test_evaluating_no_scenes_is_an_error(write_sdd, tmp_path):
    import lrvq

    write_sdd(tmp_path, "train", n_scenes=6)
    empty = load_dataset("sdd", "val", data_dir=tmp_path, val_fraction=0.0)
    assert len(empty) == 0
    with pytest.raises(ValueError, match="nothing to evaluate: the val split of sdd has no scenes"):
        lrvq.evaluate("cv", empty)
