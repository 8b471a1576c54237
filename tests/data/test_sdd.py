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
