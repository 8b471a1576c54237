"""On-disk cache of processed arrays, so a second load skips parsing and windowing.

Each entry is one uncompressed ``.npz`` (plain arrays, loaded with ``allow_pickle=False``) whose
file name hashes the dataset name, split, reader options and reader version. Inside it a
fingerprint lists every source file's path, size and modification time (ns); if any of them
changes the entry is rebuilt and overwritten. Size+mtime (not a content hash) keeps a cache hit
free of reading the sources. Writes go to a temporary file in the same folder, then
``os.replace``, so a crash or a failed parse never leaves a partial or wrong entry.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from lrvq.files import atomic_write

from .paths import cache_dir

FINGERPRINT_KEY = "__fingerprint__"


def _savez(tmp: str, arrays: dict) -> None:
    with open(tmp, "wb") as f:  # a file object: np.savez would append ".npz" to a path
        np.savez(f, **arrays)


def fingerprint(sources: list[Path]) -> np.ndarray:
    """One string per source file: path, size and mtime in ns."""
    rows = []
    for path in sources:
        st = Path(path).stat()
        rows.append(f"{Path(path).resolve()}|{st.st_size}|{st.st_mtime_ns}")
    return np.array(rows, dtype=str)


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
) -> dict[str, np.ndarray]:
    """Return ``build()``'s arrays, from the cache when the sources are unchanged.

    ``build`` raising leaves the cache untouched. A cache folder that cannot be written only
    costs a warning: the arrays are still returned.
    """
    path = entry_path(name, split, options, version)
    fp = fingerprint(sources)
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                if FINGERPRINT_KEY in z.files and np.array_equal(z[FINGERPRINT_KEY], fp):
                    return {k: z[k] for k in z.files if k != FINGERPRINT_KEY}
        except (OSError, ValueError, EOFError):
            pass  # unreadable entry: rebuild it
    arrays = build()
    try:
        atomic_write(path, lambda tmp: _savez(tmp, {**arrays, FINGERPRINT_KEY: fp}))
    except OSError as e:
        warnings.warn(f"could not write cache entry {path}: {e}", stacklevel=2)
    return arrays
