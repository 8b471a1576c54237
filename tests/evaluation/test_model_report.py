"""evaluation/model_report.py: a checkpoint's split is cut the way the checkpoint was trained."""

from lrvq import data as lrvq_data
from lrvq.evaluation.model_report import load_split
from tests.data.test_ethucy import write_tracks


def test_a_cross_validation_checkpoint_is_scored_on_its_held_out_location(tmp_path):
    root = tmp_path / "ethucy" / "eth"
    write_tracks(root / "train" / "biwi_hotel_train.txt", {1: (0, 22), 2: (0, 22)})  # 3 windows
    write_tracks(root / "train" / "crowds_zara01_train.txt", {p: (0, 23) for p in (1, 2, 3)})  # 4
    write_tracks(root / "test" / "biwi_eth.txt", {1: (0, 20), 2: (0, 20)})  # 1
    write_tracks(tmp_path / "ethucy" / "hotel" / "test" / "biwi_hotel.txt", {1: (0, 21), 2: (0, 21)})  # 2
    meta = {"config": {"data": {"dataset": "ethucy:eth", "hold_out": "zara"}}, "info": {"name": "ethucy:eth"}}
    _, held = load_split(meta, data_dir=str(tmp_path))
    assert len(held) == 4 and set(held.scenes.agent_mask.sum(1).tolist()) == {3}
    _, fit = load_split(meta, split="fit", data_dir=str(tmp_path))
    assert len(fit) == 3
    _, other = load_split(meta, dataset="ethucy:hotel", data_dir=str(tmp_path))  # not its folder: no hold_out
    assert len(other) == 2
    meta["config"]["data"]["hold_out"] = ""
    assert len(load_split(meta, data_dir=str(tmp_path))[1]) == 1  # the folder's own test/


def test_on_another_dataset_the_callers_split_settings_apply(tmp_path, monkeypatch):
    """Round three: a model carved by video (SDD) evaluated on a CSV with --val-by scene is not a
    dead end: the checkpoint's own val_by applies on its own dataset only."""
    seen = {}
    monkeypatch.setattr(lrvq_data, "load_dataset", lambda spec, split, **kw: seen.update(kw) or _FakeSet())
    meta = {"config": {"data": {"dataset": "sdd", "val_by": "video", "val_fraction": 0.2, "split_seed": 3}},
            "info": {"name": "sdd", "unit": "px"}}
    load_split(meta, dataset="sdd", split="val")
    assert (seen["val_by"], seen["val_fraction"], seen["split_seed"]) == ("video", 0.2, 3)
    load_split(meta, dataset="csv:x.csv", split="val", allow_other_dataset=True, val_by="scene", val_fraction=0.5)
    assert (seen["val_by"], seen["val_fraction"], seen["split_seed"]) == ("scene", 0.5, 0)


class _FakeSet:
    def __len__(self):
        return 0
