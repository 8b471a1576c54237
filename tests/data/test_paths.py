import pytest

from lrvq.data import DataError
from lrvq.data.paths import cache_dir, data_home, explicit_data_dir, search_folders


def test_flag_beats_env(tmp_path, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    monkeypatch.setenv("LRVQ_DATA", str(b))
    assert explicit_data_dir(str(a))[0] == a.resolve()
    assert explicit_data_dir(None) == (b.resolve(), "$LRVQ_DATA")
    monkeypatch.delenv("LRVQ_DATA")
    assert explicit_data_dir(None) is None


def test_missing_or_non_folder_explicit_folder_is_an_error(tmp_path, monkeypatch):
    with pytest.raises(DataError, match="nope.*does not exist"):
        explicit_data_dir(str(tmp_path / "nope"))
    monkeypatch.setenv("LRVQ_DATA", str(tmp_path / "gone"))
    with pytest.raises(DataError, match=r"gone.*LRVQ_DATA"):
        explicit_data_dir(None)
    (tmp_path / "file").write_text("x")
    monkeypatch.setenv("LRVQ_DATA", str(tmp_path / "file"))
    with pytest.raises(DataError, match=r"file \(from \$LRVQ_DATA\) is not a folder"):
        explicit_data_dir(None)


def test_search_looks_up_from_the_working_folder_then_the_data_home(tmp_path, monkeypatch):
    work = tmp_path / "repo"
    work.mkdir()
    monkeypatch.chdir(work)
    folders = search_folders()
    assert folders[:2] == [work.resolve() / "shared" / "data", tmp_path.resolve() / "shared" / "data"]
    assert folders[-1] == data_home()


def test_cache_dir_is_the_env_or_the_user_cache_never_the_package(tmp_path, monkeypatch):
    from lrvq.resources import package_dir

    monkeypatch.setenv("LRVQ_CACHE", str(tmp_path / "c"))
    assert cache_dir() == (tmp_path / "c").resolve()
    monkeypatch.delenv("LRVQ_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "lrvq"
    package = package_dir().resolve()
    assert package not in cache_dir().resolve().parents and package.parent not in cache_dir().resolve().parents
