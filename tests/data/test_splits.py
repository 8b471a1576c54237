import numpy as np
import pytest

from lrvq.data import DataError, load_dataset
from lrvq.data.splits import carve_val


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
