import os
import time

import numpy as np
import torch
import pytest

from lrvq.data import load_dataset
from lrvq.data.cache import cached_arrays, entry_path
from lrvq.data.paths import cache_dir


def test_hit_skips_build_and_change_rebuilds(tmp_path):
    src = tmp_path / "src.txt"
    src.write_text("1")
    calls = []

    def build():
        calls.append(1)
        return {"a": np.arange(int(src.read_text()))}

    first = cached_arrays("toy", "train", {"k": 1}, 1, [src], build)
    second = cached_arrays("toy", "train", {"k": 1}, 1, [src], build)
    assert len(calls) == 1 and np.array_equal(first["a"], second["a"])
    src.write_text("22")  # size changes
    assert len(cached_arrays("toy", "train", {"k": 1}, 1, [src], build)["a"]) == 22
    os.utime(src, ns=(10**9, 10**9))  # mtime alone changes
    cached_arrays("toy", "train", {"k": 1}, 1, [src], build)
    assert len(calls) == 3
    cached_arrays("toy", "train", {"k": 2}, 1, [src], build)  # other options: other entry
    cached_arrays("toy", "train", {"k": 1}, 2, [src], build)  # other reader version
    assert len(calls) == 5
    assert not [p for p in cache_dir().iterdir() if p.suffix == ".tmp"]  # no temp files left


def test_failed_build_writes_nothing(tmp_path):
    src = tmp_path / "src.txt"
    src.write_text("x")

    def build():
        raise ValueError("broken")

    with pytest.raises(ValueError):
        cached_arrays("toy", "test", {}, 1, [src], build)
    assert not entry_path("toy", "test", {}, 1).exists()
    assert not cache_dir().exists() or not os.listdir(cache_dir())


def test_corrupt_entry_is_rebuilt(tmp_path):
    src = tmp_path / "src.txt"
    src.write_text("x")
    path = entry_path("toy", "test", {}, 1)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an npz")
    assert cached_arrays("toy", "test", {}, 1, [src], lambda: {"a": np.ones(2)})["a"].sum() == 2


def test_dataset_cache_identical_faster_and_invalidated(tmp_path, write_sdd):
    path = write_sdd(tmp_path, "test", n_scenes=300)
    t0 = time.perf_counter()
    a = load_dataset("sdd", "test", data_dir=tmp_path)
    t1 = time.perf_counter()
    b = load_dataset("sdd", "test", data_dir=tmp_path)
    t2 = time.perf_counter()
    assert len(list(cache_dir().glob("sdd-test-*.npz"))) == 1
    assert (t2 - t1) < (t1 - t0)
    for x, y in ((a.scenes.past, b.scenes.past), (a.scenes.future, b.scenes.future),
                 (a.scenes.agent_mask, b.scenes.agent_mask)):
        assert x.equal(y)
    write_sdd(tmp_path, "test", n_scenes=5)
    os.utime(path, ns=(10**9, 10**9))
    assert len(load_dataset("sdd", "test", data_dir=tmp_path)) == 5


@pytest.mark.parametrize("damage", ["truncate", "zero"])
def test_damaged_npz_is_a_miss_and_is_rebuilt(tmp_path, damage):
    """A truncated or zeroed entry (BadZipFile inside numpy) must not break every later run."""
    src = tmp_path / "src.txt"
    src.write_text("x")
    build = lambda: {"a": np.arange(1000.0)}  # noqa: E731
    cached_arrays("toy", "test", {}, 1, [src], build)
    path = entry_path("toy", "test", {}, 1)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if damage == "truncate" else b"\0" * len(data))
    assert cached_arrays("toy", "test", {}, 1, [src], build)["a"].sum() == np.arange(1000.0).sum()
    with np.load(path) as z:  # rebuilt: readable again
        assert z["a"].shape == (1000,)


def test_user_csv_is_keyed_on_content(tmp_path):
    """An edited CSV with the same size and mtime is not served stale."""
    path = tmp_path / "t.csv"
    lines = ["frame,agent_id,x,y"] + [f"{f},a,{f}.0,1.0" for f in range(25)]
    path.write_text("\n".join(lines) + "\n")
    st = path.stat()
    first = load_dataset(f"csv:{path}", "test")
    path.write_text("\n".join(lines).replace(",1.0", ",2.0") + "\n")  # same size
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))  # same mtime
    assert path.stat().st_size == st.st_size and path.stat().st_mtime_ns == st.st_mtime_ns
    assert len(load_dataset(f"csv:{path}", "test")) == len(first)
    from lrvq.data import load_tracks_csv

    origin = load_tracks_csv(path).meta.origin
    assert np.allclose(origin[:, 1], 2.0)  # the new y, not the cached 1.0


def test_a_cache_folder_that_cannot_be_written_costs_one_warning_and_nothing_else(tmp_path, monkeypatch):
    """A read-only or full cache (here: its path runs through a file, which fails for root too):
    the data still loads, with one warning per process and folder however many entries miss."""
    import warnings

    from lrvq.data import cache

    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("LRVQ_CACHE", str(blocker / "cache"))
    monkeypatch.setattr(cache, "_WARNED", set())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        a = load_dataset("ethucy:hotel", "test")
        b = load_dataset("ethucy:hotel", "val")
    assert len(a) > 0 and len(b) > 0
    assert len(caught) == 1 and "cannot be written" in str(caught[0].message) and "LRVQ_CACHE" in str(caught[0].message)


def test_an_entry_with_a_valid_fingerprint_but_inconsistent_arrays_is_rebuilt(tmp_path, monkeypatch):
    """Round three: an entry is checked against itself (counts, shapes, finite values), not only
    against its fingerprint: a crafted one is rebuilt with one notice, never used."""
    import warnings

    monkeypatch.setenv("LRVQ_CACHE", str(tmp_path / "cache"))
    good = load_dataset("ethucy:hotel", "test")
    (entry,) = (tmp_path / "cache").glob("ethucy-hotel-test-*.npz")
    for craft in (lambda z: {**z, "counts": z["counts"][:-3]},
                  lambda z: {**z, "future": np.where(np.arange(len(z["future"]))[:, None, None] == 7, np.nan, z["future"])}):
        with np.load(entry, allow_pickle=False) as z:
            arrays = craft({k: z[k] for k in z.files})
        with open(entry, "wb") as f:
            np.savez(f, **arrays)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            again = load_dataset("ethucy:hotel", "test")
        assert again.num_agents == good.num_agents and torch.equal(again.scenes.future, good.scenes.future)
        assert len(caught) == 1 and "is not consistent" in str(caught[0].message) and "rebuilt" in str(caught[0].message)
