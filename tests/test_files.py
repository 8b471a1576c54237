"""The safe output writer and the run-folder lock (lrvq.files), on targets made in tmp folders only."""

import os
import stat
import subprocess
import sys

import pytest

from lrvq.files import OutputError, RunFolderLocked, atomic_write, check_output, lock_run_folder, portable_path


def _write(text):
    return lambda tmp: open(tmp, "w").write(text)


def test_fifo_is_refused_and_kept(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="FIFO"):
        atomic_write(fifo, _write("x"))
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


@pytest.mark.skipif(os.geteuid() != 0, reason="making a device node needs root")
def test_device_node_is_refused_and_kept(tmp_path):
    node = tmp_path / "null"
    os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    with pytest.raises(OutputError, match="device node"):
        atomic_write(node, _write("x"))
    assert stat.S_ISCHR(os.lstat(node).st_mode)


def test_symlink_is_written_through(tmp_path):
    target = tmp_path / "real.txt"
    target.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(target)
    atomic_write(link, _write("new"))
    assert link.is_symlink() and target.read_text() == "new"


def test_symlink_to_a_fifo_is_refused(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    link = tmp_path / "link"
    link.symlink_to(fifo)
    with pytest.raises(OutputError, match="a link to .*FIFO"):
        check_output(link)


def test_output_equal_to_an_input_is_refused(tmp_path):
    src = tmp_path / "in.csv"
    src.write_text("data")
    with pytest.raises(OutputError, match="would replace .*, a file this command reads"):
        atomic_write(tmp_path / "." / "in.csv", _write("x"), inputs=[src])
    assert src.read_text() == "data"


def test_directory_and_parent_file_are_refused_before_anything_is_made(tmp_path):
    with pytest.raises(OutputError, match="is a directory"):
        check_output(tmp_path)
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        check_output(f / "sub" / "out.json")
    assert not (tmp_path / "new").exists()
    check_output(tmp_path / "new" / "deeper" / "out.json")  # creatable: fine, and nothing made
    assert not (tmp_path / "new").exists()


def test_run_folder_lock_refuses_a_second_process(tmp_path):
    run = tmp_path / "run"
    with lock_run_folder(run):
        with lock_run_folder(run):  # re-entrant in one process (fit holds it around train)
            pass
        code = "from lrvq.files import lock_run_folder\nwith lock_run_folder(%r): pass" % str(run)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
        assert r.returncode != 0 and "RunFolderLocked" in r.stderr
    r = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert r.returncode == 0  # released


def test_lock_error_type_is_a_user_error():
    from lrvq.cli import _user_errors

    assert RunFolderLocked in _user_errors() and KeyError not in _user_errors()


def test_portable_path_is_relative_inside_the_working_folder_only(tmp_path, monkeypatch):
    inside = tmp_path / "work" / "runs" / "a.safetensors"
    inside.parent.mkdir(parents=True)
    inside.write_bytes(b"x")
    outside = tmp_path / "elsewhere.safetensors"
    outside.write_bytes(b"x")
    monkeypatch.chdir(tmp_path / "work")
    assert portable_path(inside) == os.path.join("runs", "a.safetensors")  # absolute -> relative
    assert portable_path("./runs/a.safetensors") == os.path.join("runs", "a.safetensors")
    assert portable_path(outside) == str(outside)  # cannot be made relative: kept as given
    assert portable_path("sdd") == "sdd"  # a shipped model's name, not a file here


def test_a_hard_link_to_an_input_is_the_same_file(tmp_path):
    src = tmp_path / "in.csv"
    src.write_text("data")
    os.link(src, tmp_path / "hard.csv")
    with pytest.raises(OutputError, match="would replace .*, a file this command reads"):
        check_output(tmp_path / "hard.csv", inputs=[src])


def test_an_output_equal_to_an_input_that_does_not_exist_yet_is_refused(tmp_path):
    """Two outputs of one command (``-o x --progress-file x``): neither exists yet."""
    with pytest.raises(OutputError, match="would replace .*, a file this command reads"):
        check_output(tmp_path / "x.json", inputs=[tmp_path / "sub" / ".." / "x.json"])


def test_a_kill_9_temporary_file_is_removed_by_the_next_write_there(tmp_path):
    """U6: the writer is killed mid-write; the next write into the folder removes its .tmp, and
    a live process's temporary file is left alone."""
    writer = subprocess.Popen(
        [sys.executable, "-c", "import time; from lrvq.files import atomic_write\n"
         f"atomic_write({str(tmp_path / 'big.bin')!r}, lambda tmp: (open(tmp, 'wb').write(b'x' * 1000), "
         "print('writing', flush=True), time.sleep(60)))"],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert writer.stdout.readline().strip() == "writing"
    writer.kill()
    writer.wait()
    stale = [p.name for p in tmp_path.iterdir()]
    assert len(stale) == 1 and stale[0].startswith(".big.bin.") and stale[0].endswith(".tmp")
    live = tmp_path / f".other.csv.{os.getppid()}.abc123.tmp"  # a running process's (our parent's) write
    live.write_text("in progress")
    atomic_write(tmp_path / "next.txt", _write("x"))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["next.txt", live.name])


def test_a_failed_write_is_one_output_error_and_leaves_nothing(tmp_path):
    def full(tmp):
        open(tmp, "w").write("part")
        raise OSError(28, "No space left on device")

    with pytest.raises(OutputError, match=r"out\.txt: cannot write it \(No space left on device\); nothing was written"):
        atomic_write(tmp_path / "out.txt", full)
    assert list(tmp_path.iterdir()) == []


def test_a_run_folder_may_not_replace_an_input(tmp_path):
    from lrvq.files import check_run_folder

    (tmp_path / "best.safetensors").write_text("stage 1")
    with pytest.raises(OutputError, match=r"run file .*best\.safetensors would replace .*, a file this command reads"):
        check_run_folder(tmp_path, [tmp_path / "best.safetensors"])
    check_run_folder(tmp_path / "other", [tmp_path / "best.safetensors"])


def test_json_is_always_standard_and_says_where_a_value_was_not_finite(tmp_path):
    """Round three: one writer; no NaN or Infinity tokens, which are not JSON."""
    import json
    import math

    from lrvq.files import finite_json, write_json_atomic

    path = write_json_atomic(tmp_path / "r.json", {"horizons": {"4.8": {"ade": math.nan, "fde": 1.5}},
                                                   "rows": [math.inf, 2]})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert back["horizons"]["4.8"] == {"ade": None, "fde": 1.5} and back["rows"] == [None, 2]
    assert back["non_finite"]["keys"] == ["horizons.4.8.ade", "rows[0]"]
    assert json.loads(finite_json({"a": 1.0})) == {"a": 1.0}  # nothing to say: no note
