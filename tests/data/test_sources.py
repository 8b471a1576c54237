"""One rule for where each dataset is read from; list, verify and export."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
import torch

from lrvq import resources
from lrvq.data import DataError, load_dataset
from lrvq.data.sources import (
    data_source,
    describe_sources,
    export_dataset,
    verify_embedded,
    verify_folder,
)


def _same(a, b) -> bool:
    return all(torch.equal(getattr(a.scenes, f), getattr(b.scenes, f)) for f in ("past", "future", "agent_mask"))


@pytest.fixture
def no_data(tmp_path, monkeypatch):
    """No explicit folder and nothing the folder search could find."""
    monkeypatch.delenv("LRVQ_DATA", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data-home"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return work


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """SDD and ETH/UCY written out of the package as plain files (``lrvq data export``)."""
    root = tmp_path_factory.mktemp("exported")
    export_dataset("sdd", root)
    export_dataset("ethucy", root)
    return root


def test_embedded_datasets_come_from_the_package_and_the_others_from_the_search(no_data, tmp_path):
    assert data_source("sdd").kind == "embedded" and data_source("ethucy").kind == "embedded"
    with pytest.raises(DataError) as e:
        data_source("nfl")
    message = str(e.value)
    for part in ("nfl: not found", "nfl/nfl_train.npz", "nfl/nfl_test.npz", str(no_data / "shared" / "data"),
                 str(tmp_path / "data-home" / "lrvq"), "README.md, section Datasets > NFL and nba-cle", "--data-dir"):
        assert part in message, part
    home = tmp_path / "data-home" / "lrvq" / "nba"
    home.mkdir(parents=True)
    for split in ("train", "test"):
        (home / f"nba5hz_cle_{split}.npz").write_bytes(b"")
    assert data_source("nba-cle").root == home.parent  # found in the data home


def test_an_explicit_folder_wins_and_never_falls_back(no_data, tmp_path, monkeypatch):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match=r"empty/sdd/test_trajnet.csv not found.*--data-dir.*leave it unset"):
        load_dataset("sdd", "test", data_dir=str(empty))
    monkeypatch.setenv("LRVQ_DATA", str(empty))
    with pytest.raises(DataError, match=r"empty/ethucy/eth/test.*\$LRVQ_DATA|no ETH/UCY files found in .*empty"):
        load_dataset("ethucy:eth", "test")
    with pytest.raises(DataError, match=r"empty/nfl/nfl_test.npz not found"):
        load_dataset("nfl", "test")


def test_windows_are_the_same_from_the_package_and_from_a_folder(no_data, exported):
    """The numbers do not depend on the source: every split of SDD and ETH/UCY (a held-out
    location included) read from the package equals the exported plain files read with data_dir."""
    for spec, splits in (("sdd", ("train", "test")), ("ethucy:eth", ("train", "val", "test")),
                         ("ethucy:univ", ("test",)), ("ethucy:zara2", ("val",))):
        for split in splits:
            assert _same(load_dataset(spec, split), load_dataset(spec, split, data_dir=str(exported))), (spec, split)
    a = load_dataset("ethucy:eth", "test", hold_out="zara")
    assert len(a) > 0 and _same(a, load_dataset("ethucy:eth", "test", hold_out="zara", data_dir=str(exported)))


def test_a_damaged_install_fails_where_the_file_is_parsed(no_data, tmp_path, monkeypatch):
    import lzma

    copy = tmp_path / "embedded"
    shutil.copytree(resources.embedded_dir(), copy)
    damaged = copy / "ethucy" / "biwi_eth.txt.xz"
    damaged.write_bytes(lzma.compress(lzma.decompress(damaged.read_bytes()) + b"1.0\t2.0\t3.0\t4.0\n"))
    monkeypatch.setattr(resources, "embedded_dir", lambda: copy)
    with pytest.raises(resources.DamagedInstall, match=r"biwi_eth.txt.xz fails its checksum.*reinstall"):
        load_dataset("ethucy:eth", "test")
    problems = verify_embedded()
    assert len(problems) == 1 and "biwi_eth.txt.xz" in problems[0]
    assert len(load_dataset("sdd", "test")) == 1999  # the other files still read


def test_export_writes_plain_files_with_their_sums_and_never_replaces_other_content(no_data, tmp_path):
    target = tmp_path / "out"
    written = export_dataset("ethucy:hotel", target)
    assert len(written) == 16 and (target / "ethucy" / "hotel" / "test" / "biwi_hotel.txt").is_file()
    assert verify_folder(target) == (15, [])
    assert export_dataset("ethucy:hotel", target) == []  # the same bytes are kept
    export_dataset("ethucy:eth", target)
    assert verify_folder(target)[0] == 30  # the sums of both folders
    victim = target / "ethucy" / "eth" / "test" / "biwi_eth.txt"
    victim.write_text("mine\n")
    with pytest.raises(DataError, match=r"biwi_eth.txt already exists with other content"):
        export_dataset("ethucy", target)
    assert victim.read_text() == "mine\n"
    assert not (target / "ethucy" / "univ").exists()  # nothing written before the refusal
    checked, problems = verify_folder(target)
    assert len(problems) == 1 and "biwi_eth.txt: sha256 differs" in problems[0]
    with pytest.raises(DataError, match=r"'nfl' is not embedded"):
        export_dataset("nfl", target)
    export_dataset("examples", tmp_path / "ex")
    assert (tmp_path / "ex" / "sdd_nexus_3.csv").read_bytes() == resources.example_file("sdd_nexus_3").read_bytes()


def test_list_says_where_each_dataset_comes_from(no_data, exported):
    rows = {r["dataset"]: r for r in describe_sources()}
    assert rows["sdd"]["source"] == "embedded in lrvq" and "CC BY-NC-SA 3.0" in rows["sdd"]["terms"]
    assert rows["nfl"]["source"].startswith("not found") and "MB" in rows["ethucy"]["size"]
    rows = {r["dataset"]: r for r in describe_sources(str(exported))}
    assert rows["sdd"]["source"].startswith(str(exported)) and rows["nfl"]["size"].endswith("(files missing)")


def test_the_command_line(no_data, tmp_path):
    """data list / verify / export, and a missing external dataset: exit 2, one line, no traceback."""
    def lrvq(*args):
        return subprocess.run([sys.executable, "-m", "lrvq.cli", *args], capture_output=True, text=True)

    p = lrvq("data", "list")
    assert p.returncode == 0 and "embedded in lrvq" in p.stdout and "nba-cle" in p.stdout
    p = lrvq("data", "verify")
    assert p.returncode == 0 and "76 files of ethucy, sdd match" in p.stdout
    p = lrvq("data", "export", "sdd", str(tmp_path / "d"))
    assert p.returncode == 0 and (tmp_path / "d" / "sdd" / "SHA256SUMS").is_file()
    p = lrvq("data", "verify", "--data-dir", str(tmp_path / "d"))
    assert p.returncode == 0 and "2 files listed in its SHA256SUMS match" in p.stdout
    p = lrvq("evaluate", "--checkpoint", "nfl", "--limit", "5", "--no-progress")
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1].startswith("lrvq: error: nfl: not found")
