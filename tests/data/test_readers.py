import pytest

from lrvq.data import KNOWN_SPECS, DataError, dataset_info, load_dataset


def test_unknown_spec_lists_known():
    for bad in ("kitti", "ethucy:mars", "csv:", "sdd:extra"):
        with pytest.raises(DataError) as e:
            dataset_info(bad)
        assert all(k in str(e.value) for k in ("sdd", "ethucy", "nfl", "nba-cle", "csv:<path>"))


def test_unknown_option(tmp_path):
    with pytest.raises(DataError, match=r"unknown option.*min_agents.*'sdd'"):
        load_dataset("sdd", "test", data_dir=tmp_path, min_agents=3)


def test_infos_and_names():
    assert dataset_info("ethucy:zara1").name == "ethucy:zara1"
    assert dataset_info("ETHUCY:Univ").name == "ethucy:univ"
    assert dataset_info("ethucy:eth").horizons == (4.8,) and dataset_info("ethucy:eth").scale == 2.0
    info = dataset_info("csv:x.csv", future_len=10, step_seconds=0.1)
    assert info.future_len == 10 and info.horizons == (1.0,) and info.horizon_steps(1.0) == 10
    assert len(KNOWN_SPECS) == 6


def test_agents_packed_to_front_and_order_deterministic(tmp_path, write_sdd):
    write_sdd(tmp_path, "train", n_scenes=12)
    a = load_dataset("sdd", "val", data_dir=tmp_path, val_fraction=0.5)
    m = a.scenes.agent_mask
    assert all(m[i, : int(m[i].sum())].all() for i in range(len(a)))  # real agents first
    b = load_dataset("sdd", "val", data_dir=tmp_path, val_fraction=0.5)
    assert a.scenes.past.equal(b.scenes.past) and a.scenes.scene_ids.equal(b.scenes.scene_ids)
