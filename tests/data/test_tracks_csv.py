import os
import re

import pytest
import torch

from lrvq.data import DataError, load_dataset, load_tracks_csv
from lrvq.data.paths import cache_dir


def good_lines(n_frames=25, agents=("a", "b"), step=10, scene=None):
    head = "frame,agent_id,x,y" + (",scene" if scene else "")
    rows = [head]
    for f in range(0, n_frames * step, step):
        for i, a in enumerate(agents):
            rows.append(f"{f},{a},{f / step},{i + 1}" + (f",{scene}" if scene else ""))
    return rows


def write(tmp_path, lines, name="tracks.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def test_windows_and_meta(tmp_path):
    path = write(tmp_path, good_lines())
    scenes, meta = load_tracks_csv(path)
    assert len(scenes) == 6 and scenes.num_agents == 12  # 25 frames -> starts 0..5
    assert meta.frame_step == 10
    assert meta.start_frame.tolist() == [0, 10, 20, 30, 40, 50]
    assert meta.agent_ids.tolist()[0] == ["a", "b"]
    assert meta.frames(2, 3).tolist() == [20, 30, 40]
    b = scenes.scenes
    # coordinates are relative to each window's float64 origin; absolute = relative + origin
    o = torch.from_numpy(meta.origin[2]).float()
    assert (b.past[2, 1, 0] + o).tolist() == [2.0, 2.0] and (b.future[2, 0, -1] + o).tolist() == [21.0, 1.0]
    info = scenes.info
    assert (info.past_len, info.future_len, info.unit, info.step_seconds) == (8, 12, "m", 0.4)


def test_options_scenes_and_padding(tmp_path):
    lines = good_lines(12, ("a", "b"), scene="s1") + good_lines(10, ("c",), scene="s2")[1:]
    path = write(tmp_path, lines)
    scenes, meta = load_tracks_csv(path, past_len=4, future_len=6, step_seconds=0.1, unit="px")
    assert scenes.info.past_len == 4 and scenes.info.unit == "px"
    assert meta.scene.tolist() == ["s1"] * 3 + ["s2"]
    assert meta.agent_ids.tolist()[-1] == ["c", ""]  # padding slot
    assert len(load_tracks_csv(path, past_len=4, future_len=6, min_agents=2).scenes) == 3
    # a frame_step of 20 halves the rate: a and b have 6 frames on that grid, too few for 10
    with pytest.raises(DataError, match="not on the frame_step=20 grid"):
        load_tracks_csv(path, frame_step=20)


def test_splits_of_a_csv(tmp_path):
    path = write(tmp_path, good_lines(40))
    spec = f"csv:{path}"
    assert len(load_dataset(spec, "train")) == len(load_dataset(spec, "test")) == 21
    fit, val = load_dataset(spec, "fit"), load_dataset(spec, "val")
    assert len(fit) + len(val) == 21 and len(val) == 2
    assert not set(fit.scenes.scene_ids.tolist()) & set(val.scenes.scene_ids.tolist())


def check(tmp_path, lines, line, column, what, **options):
    """The error names the file, the line and the column, and nothing is cached."""
    path = write(tmp_path, lines)
    with pytest.raises(DataError) as e:
        load_tracks_csv(path, **options)
    msg = str(e.value)
    assert str(path) in msg
    if line is not None:
        assert re.search(rf"\bline {line}\b", msg), msg
    if column is not None:
        assert column in msg, msg
    assert re.search(what, msg), msg
    assert not cache_dir().exists() or not os.listdir(cache_dir())
    return msg


def test_missing_column(tmp_path):
    check(tmp_path, ["frame,id,x,y", "0,1,0,0"], 1, "'agent_id'", "missing column")


def test_non_numeric(tmp_path):
    lines = good_lines()
    lines[5] = "20,a,abc,1"
    check(tmp_path, lines, 6, "'x'", "'abc' is not a number")


def test_empty_cell(tmp_path):
    lines = good_lines()
    lines[3] = "10,a,1"
    check(tmp_path, lines, 4, "'y'", "empty value")


def test_nan(tmp_path):
    lines = good_lines()
    lines[7] = "30,a,NaN,1"
    check(tmp_path, lines, 8, "'x'", "is NaN")


def test_inf(tmp_path):
    lines = good_lines()
    lines[9] = "40,a,1,-inf"
    check(tmp_path, lines, 10, "'y'", "infinite")


def test_non_integer_frame(tmp_path):
    lines = good_lines()
    lines[2] = "0.5,b,1,2"
    check(tmp_path, lines, 3, "'frame'", "not an integer")


def test_duplicate_row(tmp_path):
    lines = good_lines()
    lines.insert(9, lines[4])  # a second copy of line 5, now on line 10
    msg = check(tmp_path, lines, 10, "agent_id, frame", "duplicate row for agent_id 'b'")
    assert "first at line 5" in msg


def test_duplicate_allowed_across_scenes(tmp_path):
    lines = good_lines(20, ("a",), scene="s1") + good_lines(20, ("a",), scene="s2")[1:]
    assert load_tracks_csv(write(tmp_path, lines)).scenes.num_agents == 2


def test_off_grid_frame(tmp_path):
    lines = good_lines()
    lines[9] = "45,a,1,1"  # agent a: ... 30, 45, 50 with frame_step 10
    check(tmp_path, lines, 10, "'frame'", "frame 45 of agent_id 'a' is not on the frame_step=10 grid",
          frame_step=10)


def test_off_grid_frame_inferred_step(tmp_path):
    lines = good_lines()
    lines[9] = "47,a,1,1"  # gaps 10, 17, 3 -> inferred step 3; 10 does not fit it
    msg = check(tmp_path, lines, None, "'frame'", "not on the frame_step=3 grid")
    assert "inferred" in msg and "line 12" in msg  # 47 -> 50, the 3-frame gap, ends on line 12


def test_no_window_long_enough(tmp_path):
    check(tmp_path, good_lines(19), None, None, r"no window long enough.*20 consecutive.*longest track run is 19")


@pytest.mark.parametrize("step", [0, -10, 1.5, True, float("inf"), 10**20])
def test_bad_frame_step_option(tmp_path, step):
    """Round three: an overflowing step is one error naming the option, not an OverflowError."""
    check(tmp_path, good_lines(), None, None, "frame_step must be a positive integer below 2\\^53", frame_step=step)


def test_blank_lines_keep_line_numbers(tmp_path):
    lines = good_lines()
    lines.insert(3, "")
    lines[8] = "30,b,zz,2"
    check(tmp_path, lines, 9, "'x'", "'zz' is not a number")


def test_header_only_and_missing_file(tmp_path):
    check(tmp_path, ["frame,agent_id,x,y"], None, None, "no data rows")
    with pytest.raises(DataError, match="not found"):
        load_tracks_csv(tmp_path / "absent.csv")


def test_cache_rebuilt_after_fix(tmp_path):
    path = write(tmp_path, good_lines(20))
    assert len(load_tracks_csv(path).scenes) == 1
    path.write_text("\n".join(good_lines(21)) + "\n")
    os.utime(path, ns=(1, 1))  # a new mtime even on coarse clocks
    assert len(load_tracks_csv(path).scenes) == 2
