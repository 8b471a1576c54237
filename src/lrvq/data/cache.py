"""On-disk cache of processed arrays, so a second load skips parsing and windowing.

Each entry is one uncompressed ``.npz`` (plain arrays, loaded with ``allow_pickle=False``) whose
file name hashes the dataset name, split, reader options and reader version. Inside it a
fingerprint lists every source file's path, size and modification time (ns), plus a content
hash for user CSV files; if any of them changes the entry is rebuilt and overwritten. The
shipped datasets are keyed on size+mtime only, which keeps a cache hit free of reading the
sources (hashing all of SDD, NFL and NBA would cost seconds per run); a user CSV is small and
can be edited without changing either, so it is hashed. A damaged entry is a miss. The folder is ``$LRVQ_CACHE`` or the user cache folder
(:func:`lrvq.data.paths.cache_dir`); one that cannot be read or written (read-only, full) only
costs one warning per process: lrvq then works without it. Writes go to a temporary file in the same folder, then
``os.replace``, so a crash or a failed parse never leaves a partial or wrong entry.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Callable

import numpy as np

from lrvq import checks
from lrvq.files import atomic_write

from .paths import cache_dir

FINGERPRINT_KEY = "__fingerprint__"


def _savez(tmp: str, arrays: dict) -> None:
    with open(tmp, "wb") as f:  # a file object: np.savez would append ".npz" to a path
        np.savez(f, **arrays)


def fingerprint(sources: list[Path], content: bool = False) -> np.ndarray:
    """One string per source file: path, size and mtime in ns, and with ``content`` a BLAKE2
    hash of the bytes (user files can be edited without changing size or mtime)."""
    rows = []
    for path in sources:
        st = Path(path).stat()
        row = f"{Path(path).resolve()}|{st.st_size}|{st.st_mtime_ns}"
        if content:
            row += f"|{_content_hash(Path(path))}"
        rows.append(row)
    return np.array(rows, dtype=str)


def _content_hash(path: Path) -> str:
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def inconsistency(arrays: dict[str, np.ndarray]) -> str | None:
    """What is wrong with a cache entry's arrays, or None: windows ``past`` (N, Tp, 2) and
    ``future`` (N, T, 2) of finite floats, with ``counts`` (agents per scene, each at least 1)
    adding up to N, and one ``video`` per scene where there is one. A valid fingerprint does not
    make a crafted or damaged entry right."""
    past, future = arrays.get("past"), arrays.get("future")
    if past is None and future is None:  # not an entry of windows
        return None
    if past is None or future is None:
        return "past windows without future ones, or the reverse"
    if "counts" not in arrays:  # fixed (N, A, T, 2) arrays of a reader that packs them itself
        return None if np.isfinite(past).all() and np.isfinite(future).all() else "non-finite positions"
    counts = arrays["counts"]
    if past.ndim != 3 or future.ndim != 3 or past.shape[-1] != 2 or future.shape[-1] != 2:
        return f"windows of shapes {past.shape} and {future.shape}"
    if len(past) != len(future) or counts.ndim != 1 or (counts < 1).any() or int(counts.sum()) != len(past):
        return f"{int(counts.sum())} agents in its counts for {len(past)} windows"
    if "video" in arrays and arrays["video"].shape != counts.shape:
        return f"{arrays['video'].shape[0]} videos for {len(counts)} scenes"
    if not (np.isfinite(past).all() and np.isfinite(future).all()):
        return "non-finite positions"
    return None


def entry_path(name: str, split: str, options: dict, version: int, root: Path | None = None) -> Path:
    """Cache file for one (dataset, split, options, reader version)."""
    key = json.dumps(
        {"name": name, "split": split, "options": options, "version": version},
        sort_keys=True,
        default=str,
    )
    digest = hashlib.sha1(key.encode()).hexdigest()[:16]
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:40]
    return (root or cache_dir()) / f"{safe}-{split}-{digest}.npz"


def cached_arrays(
    name: str,
    split: str,
    options: dict,
    version: int,
    sources: list[Path],
    build: Callable[[], dict[str, np.ndarray]],
    content_hash: bool = False,
) -> dict[str, np.ndarray]:
    """Return ``build()``'s arrays, from the cache when the sources are unchanged.

    ``content_hash``: also compare a hash of the sources' bytes (for user CSVs, which are
    small; the shipped datasets keep size+mtime so a hit reads nothing). ``build`` raising
    leaves the cache untouched. A damaged entry (truncated, zeroed, not an npz) is a miss and
    is rebuilt. A cache folder that cannot be written only costs a warning: the arrays are
    still returned.
    """
    path = entry_path(name, split, options, version)
    fp = fingerprint(sources, content=content_hash)
    try:
        with np.load(path, allow_pickle=False) as z:
            if FINGERPRINT_KEY in z.files and np.array_equal(z[FINGERPRINT_KEY], fp):
                cached = {k: z[k] for k in z.files if k != FINGERPRINT_KEY}
                problem = inconsistency(cached)
                if problem is None:
                    return cached
                checks.warn(f"cache entry {path} is not consistent ({problem}); rebuilt from the data")
    except Exception:  # missing, unreadable, BadZipFile, ValueError, EOFError, ...: (re)build the entry
        pass
    arrays = build()
    try:
        atomic_write(path, lambda tmp: _savez(tmp, {**arrays, FINGERPRINT_KEY: fp}))
    except (OSError, ValueError) as e:  # ValueError: lrvq.files.OutputError
        if path.parent not in _WARNED:  # one line per cache folder and process, however many entries
            _WARNED.add(path.parent)
            checks.warn(f"the cache folder {path.parent} cannot be written ({e}); working without a cache "
                          f"(set LRVQ_CACHE to a writable folder to keep processed data between runs)")
    return arrays


_WARNED: set[Path] = set()
