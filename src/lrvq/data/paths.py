"""Where the data and the cache live, and the error every reader raises on bad input.

Kept free of other lrvq imports so every reader module can use it.
"""

from __future__ import annotations

import os
from pathlib import Path

# src/lrvq/data/paths.py -> parents[3] is the repository root (for an editable install).
REPO_ROOT = Path(__file__).resolve().parents[3]


class DataError(ValueError):
    """Bad or missing input data; the message names the file (and line/column where known)."""


def resolve_data_dir(data_dir: str | os.PathLike | None = None) -> Path:
    """The data folder: ``data_dir`` > ``$LRVQ_DATA`` > the first ``shared/data`` found.

    The search looks for ``shared/data`` next to the current directory and each of its parents
    (so ``../shared/data`` from the repo root), then next to this file's parents (so it works
    from any working directory). An explicit folder that does not exist is an error, not a
    reason to fall back silently.
    """
    for given, origin in ((data_dir, "data_dir"), (os.environ.get("LRVQ_DATA"), "$LRVQ_DATA")):
        if given:
            path = Path(given).expanduser().resolve()
            if not path.is_dir():
                raise DataError(f"data folder {path} (from {origin}) does not exist")
            return path
    tried = []
    for base in (Path.cwd().resolve(), REPO_ROOT):
        for parent in (base, *base.parents):
            candidate = parent / "shared" / "data"
            if candidate not in tried:
                tried.append(candidate)
            if candidate.is_dir():
                return candidate
    raise DataError(
        "no data folder found: pass data_dir, set $LRVQ_DATA, or put the data in "
        f"../shared/data (looked in {', '.join(map(str, tried[:4]))}, ...)"
    )


def cache_dir() -> Path:
    """Cache folder for processed tensors: ``$LRVQ_CACHE`` or ``<repo>/.cache/lrvq``."""
    env = os.environ.get("LRVQ_CACHE")
    return Path(env).expanduser().resolve() if env else REPO_ROOT / ".cache" / "lrvq"


def require_file(path: Path, hint: str = "") -> Path:
    """Fail with a DataError naming ``path`` (and a hint on how to get it) if it is missing."""
    if not path.is_file():
        raise DataError(f"data file {path} not found" + (f": {hint}" if hint else ""))
    return path
