import numpy as np
import pandas as pd
import pytest
import torch

from lrvq.data import DataError, dataset_info, load_dataset
from lrvq.data.sdd import read_sdd


def constant_velocity(scenes):
    """ADE/FDE of p7 + k (p7 - p6) over all real agents."""
    b = scenes.scenes
    p, f = b.past[b.agent_mask].double(), b.future[b.agent_mask].double()
    k = torch.arange(1, f.shape[1] + 1, dtype=torch.float64)[None, :, None]
    err = (p[:, -1:] + k * (p[:, -1:] - p[:, -2:-1]) - f).norm(dim=-1)
    return err.mean().item(), err[:, -1].mean().item()


def test_synthetic_windows_and_scenes(tmp_path, write_sdd):
    path = write_sdd(tmp_path, "test", n_scenes=6)
    a = read_sdd(path)
    assert a["past"].shape == (12, 8, 2) and a["future"].shape == (12, 12, 2)
    assert a["counts"].tolist() == [1, 1, 2, 2, 3, 3]  # sorted by (video, start frame)
    df = pd.read_csv(path).sort_values(["metaId", "frame"])
    m0 = df[df.metaId == 0][["x", "y"]].to_numpy(np.float32)
    assert np.array_equal(a["past"][0], m0[:8]) and np.array_equal(a["future"][0], m0[8:])
    s = load_dataset("sdd", "test", data_dir=tmp_path)
    assert len(s) == 6 and s.num_agents == 12 and s.split == "test"
    assert s.scenes.agent_mask[:, 0].all()  # agents packed to the front


def test_bad_window_length(tmp_path, write_sdd):
    path = write_sdd(tmp_path, "test", n_scenes=2)
    df = pd.read_csv(path)
    df.iloc[1:].to_csv(path, index=False)
    with pytest.raises(DataError, match=r"metaId \d+ has 19 rows"):
        read_sdd(path)


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match="test_trajnet.csv"):
        load_dataset("sdd", "test", data_dir=tmp_path)


def test_info():
    info = dataset_info("sdd")
    assert (info.step_seconds, info.unit, info.past_len, info.future_len) == (0.4, "px", 8, 12)
    assert info.horizons == (4.8,) and info.scale == 50.0


def test_real_counts_and_constant_velocity():
    train, test = load_dataset("sdd", "train"), load_dataset("sdd", "test")
    assert (train.num_agents, len(train)) == (8494, 5401)
    assert (test.num_agents, len(test)) == (2829, 1999)
    assert train.scenes.agent_mask.sum(1).max() == 21 and test.scenes.agent_mask.sum(1).max() == 14
    ade, fde = constant_velocity(test)
    assert round(ade, 2) == 19.74 and round(fde, 2) == 40.05


@pytest.mark.parametrize("body, message", [
    ('1,2,"3\n', r"test_trajnet.csv: cannot read as a TrajNet CSV"),
    ("1,2,3,4,s,0\n1,2,abc,4,s,0\n", r"test_trajnet.csv: line 3: column 'x' holds 'abc', not a number"),
])
def test_a_malformed_csv_in_a_data_folder_names_the_file_and_line(tmp_path, body, message):
    (tmp_path / "sdd").mkdir()
    (tmp_path / "sdd" / "test_trajnet.csv").write_text("frame,trackId,x,y,sceneId,metaId\n" + body)
    with pytest.raises(DataError, match=message):
        load_dataset("sdd", "test", data_dir=tmp_path)


def _edited(write_sdd, tmp_path, edit):
    """A synthetic TrajNet CSV with ``edit(df)`` applied to its rows (in file order)."""
    path = write_sdd(tmp_path, "test")
    df = pd.read_csv(path, dtype={"sceneId": object})
    df = edit(df)
    df.to_csv(path, index=False)
    return df


@pytest.mark.parametrize("edit, message", [
    (lambda df: df.assign(x=df.x.where(df.index != 5)), r"line 7: column 'x' is empty, NaN or infinite"),
    (lambda df: df.assign(y=df.y.where(df.index != 3, np.inf)), r"line 5: column 'y' is empty, NaN or infinite"),
    (lambda df: df.assign(frame=df.frame.where(df.index != 2, -12)), r"line 4: frame -12 is off the frame grid"),
    (lambda df: df.assign(frame=df.frame.where(df.index != 2, df.frame + 1)), r"line 4: frame \d+ is off the frame grid"),
    (lambda df: pd.concat([df, df.iloc[[4]]], ignore_index=True), r"line \d+: a second row for metaId \d+, frame \d+"),
    (lambda df: df.drop(index=4).reset_index(drop=True), r"line \d+: metaId \d+ has 19 rows, expected 20"),
    (lambda df: df.assign(trackId=df.trackId.where(df.index != 6, 999)), r"line \d+: metaId \d+: its rows name more than one trackId"),
])
def test_every_row_rule_names_the_file_line_and_rule(write_sdd, tmp_path, edit, message):
    """Round three: NaN (a future row too), off-grid or duplicate frames, short windows and mixed
    tracks are refused where the file is read, never scored."""
    _edited(write_sdd, tmp_path, edit)
    with pytest.raises(DataError, match=r"test_trajnet.csv: " + message):
        load_dataset("sdd", "test", data_dir=tmp_path)


def test_a_window_whose_frames_jump_is_refused(write_sdd, tmp_path):
    def jump(df):  # one window's last step 24 frames after its 19th: on the grid, but not a window
        meta = df.metaId.iloc[0]
        last = df[df.metaId == meta].frame.idxmax()
        return df.assign(frame=df.frame.where(df.index != last, df.frame + 12))
    _edited(write_sdd, tmp_path, jump)
    with pytest.raises(DataError, match=r"metaId \d+: its frames are not 12 apart"):
        load_dataset("sdd", "test", data_dir=tmp_path)
