import numpy as np
import pytest

from lrvq.data import DataError, dataset_info, load_dataset
from lrvq.config import HOLD_OUT_LOCATIONS
from lrvq.data.ethucy import LOCATIONS, cut_windows, window_ethucy


def write_tracks(path, tracks):
    """tracks: {ped: (first_frame_index, n_frames)} on a 10-frame grid; x = frame index."""
    lines = []
    for ped, (first, n) in tracks.items():
        for k in range(first, first + n):
            lines.append((10 * k, float(ped), float(k), float(ped)))
    lines.sort()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{f:.1f}\t{p:.1f}\t{x}\t{y}\n" for f, p, x, y in lines))
    return path


def test_social_gan_rule(tmp_path):
    # ped 1: frames 0-24 (6 windows); ped 2: frames 3-22 (exactly 1 window, start 3); ped 3: 19 frames
    f = write_tracks(tmp_path / "a.txt", {1: (0, 25), 2: (3, 20), 3: (0, 19)})
    one = window_ethucy([f], min_agents=1)
    assert one["counts"].tolist() == [1, 1, 1, 2, 1, 1]  # starts 0..5; start 3 has peds 1 and 2
    two = window_ethucy([f], min_agents=2)
    assert two["counts"].tolist() == [2]
    assert np.array_equal(two["past"][:, 0, 0], [3.0, 3.0])  # both windows start at frame index 3
    assert np.array_equal(two["past"][:, 0, 1], [1.0, 2.0])  # agents ordered by id
    assert np.array_equal(two["future"][0, :, 0], np.arange(11, 23))


def test_windows_use_distinct_frames_not_frame_numbers(tmp_path):
    # a gap where nobody is annotated still counts as consecutive distinct frames
    f = tmp_path / "gap.txt"
    rows = [(fr, p) for fr in list(range(0, 100, 10)) + list(range(500, 600, 10)) for p in (1, 2)]
    f.write_text("".join(f"{fr}\t{p}\t0\t0\n" for fr, p in rows))
    assert window_ethucy([f])["counts"].tolist() == [2]


def test_runs_never_cross_files(tmp_path):
    a = write_tracks(tmp_path / "a.txt", {1: (0, 10), 2: (0, 10)})
    b = write_tracks(tmp_path / "b.txt", {1: (10, 10), 2: (10, 10)})
    assert len(window_ethucy([a, b])["counts"]) == 0


def test_frame_stride_windows_every_other_frame_of_each_phase(tmp_path):
    """frame_stride 2: windows of 20 steps over every second distinct frame, each phase (even and
    odd frames) in turn; a step spans two annotation steps, so the dataset's step and horizon double."""
    f = write_tracks(tmp_path / "a.txt", {1: (0, 42), 2: (0, 42)})  # 42 frames: 21 per phase, 2 windows each
    two = window_ethucy([f], frame_stride=2)
    assert two["counts"].tolist() == [2, 2, 2, 2]
    assert two["past"][:, 0, 0].tolist() == [0.0, 0.0, 2.0, 2.0, 1.0, 1.0, 3.0, 3.0]  # even phase, then odd
    assert np.array_equal(two["future"][0, :, 0], np.arange(16, 40, 2))  # x = frame index: steps of 2
    assert np.array_equal(window_ethucy([f], frame_stride=1)["past"], window_ethucy([f])["past"])
    for bad in (0, -1, 1.5, True):
        with pytest.raises(DataError, match="frame_stride must be an integer >= 1"):
            window_ethucy([f], frame_stride=bad)
    info = dataset_info("ethucy:eth", frame_stride=2)
    assert (info.step_seconds, info.horizons, info.future_len) == (0.8, (9.6,), 12)
    write_tracks(tmp_path / "ethucy" / "eth" / "val" / "a_val.txt", {1: (0, 42), 2: (0, 42)})
    val = load_dataset("ethucy:eth", "val", data_dir=tmp_path, frame_stride=2)
    assert len(val) == 4 and val.info.step_seconds == 0.8
    assert len(load_dataset("ethucy:eth", "val", data_dir=tmp_path)) == 23  # stride 1 (cached apart)


def test_no_window_gives_an_empty_set(tmp_path):
    write_tracks(tmp_path / "ethucy" / "zara1" / "test" / "x.txt", {1: (0, 5)})
    s = load_dataset("ethucy:zara1", "test", data_dir=tmp_path)
    assert len(s) == 0 and s.num_agents == 0


def test_cut_windows_unsorted_groups():
    group = np.array([0, 0, 0, 1, 1, 1])
    agent = np.array([0, 0, 0, 0, 0, 0])
    t = np.array([0, 1, 2, 3, 4, 5])
    w = cut_windows(group, agent, t, 3, 2, 1)
    assert w.rows.tolist() == [0, 3] and w.counts.tolist() == [1, 1]


def test_folders_map_to_splits(tmp_path):
    root = tmp_path / "ethucy" / "eth"
    write_tracks(root / "train" / "x_train.txt", {1: (0, 22), 2: (0, 22)})  # 3 scenes
    write_tracks(root / "val" / "x_val.txt", {1: (0, 21), 2: (0, 21)})  # 2 scenes
    write_tracks(root / "test" / "x.txt", {1: (0, 20), 2: (0, 20), 3: (5, 20)})  # 1 scene with >= 2 peds
    n = {s: len(load_dataset("ethucy:eth", s, data_dir=tmp_path)) for s in ("train", "fit", "val", "test")}
    assert n == {"train": 3, "fit": 3, "val": 2, "test": 1}
    assert len(load_dataset("ethucy:eth", "test", data_dir=tmp_path, min_agents=1)) == 2  # starts 0 and 5
    assert dataset_info("ethucy:eth").name == "ethucy:eth"
    with pytest.raises(DataError, match=r"no ETH/UCY files found in .*hotel/test"):
        load_dataset("ethucy:hotel", "test", data_dir=tmp_path)


def test_val_by_video_holds_out_whole_recordings(tmp_path):
    # three recordings with 2, 3 and 4 pedestrians per window, so a scene's agent count says
    # which file it came from; 5, 4 and 3 windows each
    root = tmp_path / "ethucy" / "eth"
    for k, (n_ped, frames) in enumerate([(2, 24), (3, 23), (4, 22)]):
        write_tracks(root / "train" / f"rec{k}_train.txt", {p: (0, frames) for p in range(1, n_ped + 1)})
    write_tracks(root / "val" / "rec0_val.txt", {1: (0, 21), 2: (0, 21)})
    opts = dict(data_dir=tmp_path, val_fraction=0.3, val_by="video")
    fit, val = (load_dataset("ethucy:eth", s, **opts) for s in ("fit", "val"))
    per_scene = lambda s: set(s.scenes.agent_mask.sum(1).tolist())  # noqa: E731
    assert per_scene(val) and per_scene(fit) and not per_scene(fit) & per_scene(val)
    windows = {2: 5, 3: 4, 4: 3}  # every window of a held-out recording is in val
    assert len(val) == sum(windows[n] for n in per_scene(val)) >= 4  # at least 30% of 12
    assert len(fit) + len(val) == 12 == len(load_dataset("ethucy:eth", "train", **opts))
    # the default keeps the provided val/ folder (2 windows) and trains on all of train/
    assert len(load_dataset("ethucy:eth", "val", data_dir=tmp_path)) == 2
    assert len(load_dataset("ethucy:eth", "fit", data_dir=tmp_path)) == 12


def test_hold_out_a_location_is_leave_one_scene_out_inside_training(tmp_path):
    # eth's folder trains on hotel (2 peds per window) and zara (3 and 4 peds per window)
    root = tmp_path / "ethucy" / "eth"
    write_tracks(root / "train" / "biwi_hotel_train.txt", {1: (0, 22), 2: (0, 22)})  # 3 windows
    write_tracks(root / "val" / "biwi_hotel_val.txt", {1: (30, 21), 2: (30, 21)})  # 2
    write_tracks(root / "train" / "crowds_zara01_train.txt", {p: (0, 23) for p in (1, 2, 3)})  # 4
    write_tracks(root / "val" / "crowds_zara01_val.txt", {p: (30, 21) for p in (1, 2, 3)})  # 2
    write_tracks(root / "train" / "crowds_zara02_train.txt", {p: (0, 24) for p in (1, 2, 3, 4)})  # 5, no val file
    write_tracks(root / "test" / "biwi_eth.txt", {1: (0, 20), 2: (0, 20)})
    load = lambda split, **kw: load_dataset("ethucy:eth", split, data_dir=tmp_path, **kw)  # noqa: E731
    agents = lambda s: sorted(set(s.scenes.agent_mask.sum(1).tolist()))  # noqa: E731
    zara = {s: load(s, hold_out="zara") for s in ("train", "fit", "val", "test")}
    assert agents(zara["fit"]) == agents(zara["val"]) == [2] and agents(zara["test"]) == [3, 4]
    # train/val keep hotel only; test is zara read whole: crowds_zara01's two parts joined
    # (23 + 21 distinct frames, 25 windows, some across the join, not 4 + 2) and crowds_zara02 (5)
    assert [len(zara[s]) for s in ("train", "fit", "val", "test")] == [3, 3, 2, 25 + 5]
    hotel = load("test", hold_out="hotel")
    assert agents(hotel) == [2] and len(hotel) == 22 + 21 - 19
    assert len(load("fit", hold_out="hotel")) == 4 + 5 and len(load("val", hold_out="hotel")) == 2
    assert len(load("test")) == 1  # without hold_out, test/ as before
    with pytest.raises(DataError, match="ethucy:eth does not train on that location .*hotel, zara"):
        load("fit", hold_out="univ")
    with pytest.raises(DataError, match="unknown ETH/UCY location hold_out='zara1'"):
        load("fit", hold_out="zara1")
    with pytest.raises(DataError, match="unknown option"):
        load_dataset("sdd", "fit", hold_out="zara")
    assert tuple(LOCATIONS) == HOLD_OUT_LOCATIONS  # what the config and the CLI accept


README = {  # folder: (train, val, test >= 2, test >= 1) pedestrian-windows
    "eth": (29809, 5349, 181, 364),
    "hotel": (29152, 5136, 1053, 1197),
    "univ": (9231, 2708, 24334, 24334),
    "zara1": (28010, 5118, 2253, 2356),
    "zara2": (25507, 4173, 5833, 5910),
}


@pytest.mark.parametrize("scene", sorted(README))
def test_real_counts(scene):
    got = tuple(load_dataset(f"ethucy:{scene}", s).num_agents for s in ("train", "val", "test"))
    got += (load_dataset(f"ethucy:{scene}", "test", min_agents=1).num_agents,)
    assert got == README[scene]


def test_real_eth_constant_velocity():
    import torch

    b = load_dataset("ethucy:eth", "test").scenes
    p, f = b.past[b.agent_mask].double(), b.future[b.agent_mask].double()
    k = torch.arange(1, 13, dtype=torch.float64)[None, :, None]
    err = (p[:, -1:] + k * (p[:, -1:] - p[:, -2:-1]) - f).norm(dim=-1)
    assert round(err.mean().item(), 3) == 0.995 and round(err[:, -1].mean().item(), 3) == 2.234


def test_real_locations_each_held_out_once():
    locations = ("hotel", "univ", "zara")  # eth's training locations
    train = {loc: load_dataset("ethucy:eth", "train", hold_out=loc).num_agents for loc in locations}
    val = {loc: load_dataset("ethucy:eth", "val", hold_out=loc).num_agents for loc in locations}
    # each recording is left out of exactly one of the three folds
    assert sum(train.values()) == 2 * README["eth"][0] and sum(val.values()) == 2 * README["eth"][1]
    for loc in locations:  # a whole recording has at least the windows of its two parts
        held = load_dataset("ethucy:eth", "test", hold_out=loc).num_agents
        assert held >= README["eth"][0] - train[loc] + README["eth"][1] - val[loc]


@pytest.mark.parametrize("line, message", [
    ("30.0\t1.0\tnan\t1.0", r"line 4: 'x' is missing, NaN or infinite"),
    ("30.0\t1.0\t2.0", r"line 4: 'y' is missing, NaN or infinite"),
    ("35.0\t9.0\t2.0\t1.0", r"line 4: frame 35 is off the file's frame grid \(annotations every 10 frames\)"),
    ("30.5\t9.0\t2.0\t1.0", r"line 4: frame 30.5 is not a whole number"),
    ("0.0\t1.0\t5.0\t5.0", r"line 4: a second row for pedestrian 1 in frame 0"),
])
def test_every_row_rule_names_the_file_line_and_rule(tmp_path, line, message):
    """Round three: a NaN, a short row, an off-grid frame or a repeated (pedestrian, frame) row is
    refused where the file is read, naming the file, the line and the rule."""
    rows = ["0.0\t1.0\t0.0\t1.0", "10.0\t1.0\t1.0\t1.0", "20.0\t1.0\t2.0\t1.0", line, "40.0\t1.0\t4.0\t1.0"]
    f = tmp_path / "ethucy" / "eth" / "test" / "bad.txt"
    f.parent.mkdir(parents=True)
    f.write_text("\n".join(rows) + "\n")
    with pytest.raises(DataError, match=r"bad.txt: " + message):
        load_dataset("ethucy:eth", "test", data_dir=tmp_path)
