"""The folders lrvq reads data from and caches into, and the error every reader raises on bad input.

Kept free of other lrvq imports (but :mod:`lrvq.resources`) so every reader module can use it.

* An **explicit** data folder is ``data_dir=`` (``--data-dir``) or else ``$LRVQ_DATA``.
* The **folder search** (for the datasets that are not embedded in the package: NFL, nba-cle)
  looks for ``shared/data`` in the working folder and each of its parents, then in the data home
  (:func:`data_home`).
* The **cache** of processed arrays is ``$LRVQ_CACHE`` or else the user cache folder
  (``~/.cache/lrvq`` on Linux): never inside the package or a source checkout.
"""

from __future__ import annotations

import os
from pathlib import Path

import platformdirs


class DataError(ValueError):
    """Bad or missing input data; the message names the file (and line/column where known)."""


def data_home() -> Path:
    """Where a user keeps the datasets lrvq may not ship (``~/.local/share/lrvq`` on Linux):
    ``<data home>/nfl/nfl_train.npz`` and so on."""
    return platformdirs.user_data_path("lrvq")


def cache_dir() -> Path:
    """Cache folder for processed tensors: ``$LRVQ_CACHE`` or the user cache folder."""
    env = os.environ.get("LRVQ_CACHE")
    return Path(env).expanduser().resolve() if env else platformdirs.user_cache_path("lrvq")


def explicit_data_dir(data_dir: str | os.PathLike | None = None) -> tuple[Path, str] | None:
    """The data folder the caller named, and where it was named (``data_dir`` > ``$LRVQ_DATA``),
    or None. A named folder that is missing or not a folder is an error, never a reason to read
    from somewhere else."""
    for given, origin in ((data_dir, "--data-dir / data_dir"), (os.environ.get("LRVQ_DATA"), "$LRVQ_DATA")):
        if given is not None and str(given) != "":
            path = Path(given).expanduser().resolve()
            if not path.exists():
                raise DataError(f"data folder {path} (from {origin}) does not exist")
            if not path.is_dir():
                raise DataError(f"data folder {path} (from {origin}) is not a folder")
            return path, origin
    return None


def search_folders() -> list[Path]:
    """The folders the search looks in, in order: ``shared/data`` in the working folder and each
    of its parents, then :func:`data_home`."""
    here = Path.cwd().resolve()
    return [parent / "shared" / "data" for parent in (here, *here.parents)] + [data_home()]


def require_file(path: Path, hint: str = "") -> Path:
    """Fail with a DataError naming ``path`` (and a hint on how to get it) if it is missing."""
    if not path.is_file():
        raise DataError(f"data file {path} not found" + (f": {hint}" if hint else ""))
    return path
