
import pytest

from lrvq.data import DataError, resolve_data_dir
from lrvq.data.paths import REPO_ROOT, cache_dir


def test_flag_beats_env(tmp_path, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    monkeypatch.setenv("LRVQ_DATA", str(b))
    assert resolve_data_dir(str(a)) == a.resolve()
    assert resolve_data_dir(None) == b.resolve()


def test_missing_explicit_folder_is_an_error(tmp_path, monkeypatch):
    with pytest.raises(DataError, match="nope"):
        resolve_data_dir(str(tmp_path / "nope"))
    monkeypatch.setenv("LRVQ_DATA", str(tmp_path / "gone"))
    with pytest.raises(DataError, match=r"gone.*LRVQ_DATA"):
        resolve_data_dir(None)


def test_shared_data_next_to_cwd(tmp_path, monkeypatch):
    monkeypatch.delenv("LRVQ_DATA", raising=False)
    (tmp_path / "shared" / "data").mkdir(parents=True)
    work = tmp_path / "repo"
    work.mkdir()
    monkeypatch.chdir(work)
    assert resolve_data_dir(None) == (tmp_path / "shared" / "data").resolve()


def test_found_from_anywhere_via_repo_root(tmp_path, monkeypatch):
    monkeypatch.delenv("LRVQ_DATA", raising=False)
    monkeypatch.chdir(tmp_path)
    expected = REPO_ROOT.parent / "shared" / "data"
    if not expected.is_dir():
        pytest.skip("no shared/data next to the repository")
    assert resolve_data_dir(None) == expected


def test_cache_dir_env(tmp_path, monkeypatch):
    monkeypatch.setenv("LRVQ_CACHE", str(tmp_path / "c"))
    assert cache_dir() == (tmp_path / "c").resolve()
    monkeypatch.delenv("LRVQ_CACHE")
    assert cache_dir() == REPO_ROOT / ".cache" / "lrvq"
