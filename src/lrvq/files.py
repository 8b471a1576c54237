"""Safe output files: checked before any work starts, written atomically, never clobbering.

Everything the project writes (checkpoints, caches, results, forecasts, plots, exports) goes
through :func:`atomic_write`: the content is written to a temporary file in the target's
folder, flushed to disk, and moved into place with ``os.replace``, so a crash (even ``kill
-9``) leaves the old file or the new one, never half.

Before that, :func:`check_output` refuses targets that ``os.replace`` would silently destroy
or that cannot work: an existing directory, FIFO, socket or device node (``-o /dev/null`` as
root would otherwise replace the device with a regular file), one of the command's own inputs
(``-o`` equal to ``-i``), a parent that is a file, or a folder we may not write. A symlink is
written *through*: its target file is replaced and the link is kept. Commands call
``check_output`` on their outputs before reading data or models, so a bad ``-o`` fails in a
second, not after an hour of evaluation; ``atomic_write`` calls it again as the last guard.
Run folders get an exclusive lock (:func:`lock_run_folder`) so two trainings cannot write
into one.

A write that fails (a full disk, a read-only folder) is one :class:`OutputError` naming the
file, and its temporary file is removed on every way out: an exception, Ctrl-C, or SIGTERM
(the ``lrvq`` command turns SIGTERM into an exception). A ``kill -9`` cannot be
caught: its temporary file (``.<name>.<pid>.<random>.tmp``) is removed by the next write into
that folder, once no process of that pid is alive. Every output gets the mode of a new file
(``0666`` less the umask), whatever library wrote it.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import math
import os
import re
import stat
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator


class OutputError(ValueError):
    """An output path that lrvq refuses to write (the message says why)."""


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device node"
    return "not a regular file"


def portable_path(path: str | Path) -> str:
    """A path as a checkpoint should record it: relative to the working folder when it lies
    inside it, so a run started with an absolute argument (``--vqvae /home/me/lrvq/runs/...``)
    does not write this machine's folder names into a file that may later be shipped. A path
    outside the working folder (or a name that is not a file, e.g. a shipped model's) is kept
    as given."""
    text = str(path)
    if not os.path.exists(text):
        return text
    full, here = os.path.realpath(text), os.path.realpath(os.getcwd())
    return os.path.relpath(full, here) if full.startswith(here + os.sep) else text


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether two paths name one file: the same inode when both exist (hard links, symlinks,
    ``./x`` and ``x``), else the same resolved path (a file that does not exist yet)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def check_output(path: str | Path, inputs: Iterable[str | Path] = (), what: str = "output") -> Path:
    """The real file an output will be written to (symlinks followed); refuse unsafe targets.

    Raises :class:`OutputError` naming the path when the target exists and is not a regular
    file, is one of ``inputs``, has a parent that is not a folder, or cannot be written.
    Creates nothing.
    """
    given = Path(path)
    if str(path) == "" or given.name in ("", ".", ".."):
        raise OutputError(f"{what} {str(path)!r} is not a file name")
    real = Path(os.path.realpath(given))  # write through symlinks; a dangling one makes its target
    try:
        st = os.stat(real)
    except (FileNotFoundError, NotADirectoryError):  # the parent check below explains the latter
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        shown = f"{given}" + (f" (a link to {real})" if real != given.absolute() else "")
        raise OutputError(f"{what} {shown} is {_kind(st.st_mode)}; give a file path (nothing was written)")
    for source in inputs:
        if source is None:
            continue
        if os.path.isdir(source):  # a data or cache folder: nothing may be written inside it
            folder = os.path.realpath(source)
            if str(real).startswith(folder.rstrip(os.sep) + os.sep):
                raise OutputError(f"{what} {given} lies inside {source}, a data or cache folder this command reads; "
                                  f"choose another output path (nothing was written)")
        elif same_file(source, real):
            raise OutputError(f"{what} {given} would replace {source}, a file this command reads (nothing was "
                              f"written); choose another output path")
    parent = real.parent
    while not parent.exists():  # the first existing ancestor decides whether we may create it
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{what} {given}: {parent} is a file, not a folder, so it cannot hold {given.name}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {given}: no permission to write in {parent}")
    return real


def atomic_write(path: str | Path, write: Callable[[str], None], inputs: Iterable[str | Path] = ()) -> Path:
    """Call ``write(tmp_path)`` to produce the content, then move it to ``path``.

    ``path`` is checked with :func:`check_output` first (a symlink is written through). An
    ``OSError`` while writing (no space left, a read-only folder, ...) is an
    :class:`OutputError` naming ``path``; the temporary file is removed whatever happens.
    Returns the path as given.
    """
    real = check_output(path, inputs)
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"output {path}: cannot create folder {real.parent} ({e.strerror})") from None
    remove_stale_temporaries(real.parent)
    try:
        fd, tmp = tempfile.mkstemp(dir=real.parent, prefix=f".{real.name}.{os.getpid()}.", suffix=".tmp")
    except OSError as e:  # e.g. a read-only file system, which os.access does not see for root
        raise OutputError(f"output {path}: cannot write in {real.parent} ({e.strerror})") from None
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, new_file_mode())  # mkstemp makes 0600, some writers replace the file: one mode for all
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, real)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise OutputError(f"output {path}: cannot write it ({e.strerror or e}); nothing was written") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(path)


def write_bytes_atomic(path: str | Path, data: bytes, inputs: Iterable[str | Path] = ()) -> Path:
    """:func:`atomic_write` of bytes made in memory (safetensors, torch.save): the disk is
    written by Python's own file calls, so a full disk is an ``OSError`` like any other."""
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data), inputs)


def new_file_mode() -> int:
    """The permissions of a new file under the current umask (``0666 & ~umask``)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


_TEMPORARY = re.compile(r"^\..+\.(\d+)\.[^.]+\.tmp$")


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Remove the temporary files of :func:`atomic_write` in ``folder`` whose process is gone
    (a ``kill -9`` mid-write); those of live processes are kept. Returns the removed paths."""
    removed = []
    try:
        names = os.listdir(folder)
    except OSError:
        return removed
    for name in names:
        m = _TEMPORARY.match(name)
        if m is None or _alive(int(m.group(1))):
            continue
        path = Path(folder) / name
        try:
            path.unlink()
            removed.append(path)
        except OSError:
            pass
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def finite_json(obj: Any, indent: int | None = 2) -> str:
    """The one JSON text lrvq writes: standard JSON, never a ``NaN`` or ``Infinity`` token. A
    non-finite float becomes ``null``, and a dict at the top says where and why under
    ``"non_finite"`` (the keys' paths), so a reader never mistakes it for a measured value."""
    replaced: list[str] = []

    def clean(value, where: str):
        if isinstance(value, float) and not math.isfinite(value):
            replaced.append(where or "(value)")
            return None
        if isinstance(value, dict):
            return {k: clean(v, f"{where}.{k}" if where else str(k)) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v, f"{where}[{i}]") for i, v in enumerate(value)]
        return value

    out = clean(obj, "")
    if replaced and isinstance(out, dict):
        out["non_finite"] = {"keys": replaced, "reason": "not a finite number (no data, or a diverged value): "
                                                        "written as null"}
    return json.dumps(out, indent=indent, allow_nan=False)


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    return atomic_write(path, lambda tmp: Path(tmp).write_text(finite_json(obj) + "\n"))


def read_json_file(path: str | Path, what: str = "JSON file") -> Any:
    """``json.loads`` of a file, with the file named in the error."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({what}): {e}") from None


class RunFolderLocked(RuntimeError):
    """Another process is writing into the same run folder."""


@contextlib.contextmanager
def lock_run_folder(folder: str | Path) -> Iterator[Path]:
    """Hold an exclusive lock on ``folder`` (created if needed) while the block runs.

    A second process that tries to lock the same folder (training or ``fit``) fails at once
    with :class:`RunFolderLocked` instead of interleaving its checkpoints with ours. The lock
    is an ``flock`` on ``folder/.train.lock``: the kernel releases it when the process dies, so a
    ``kill -9`` never leaves a stale lock. Re-entrant within one process.
    """
    folder = Path(folder)
    key = os.path.realpath(folder)
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield folder
        finally:
            _HELD[key] -= 1
        return
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"run folder {folder} is a file")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle = open(folder / LOCK_NAME, "a")
    except OSError as e:
        raise OutputError(f"run folder {folder}: cannot write there ({e.strerror})") from None
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise RunFolderLocked(
                    f"run folder {folder} is in use by another lrvq process (training or fit); "
                    f"wait for it or choose another output folder") from None
            raise
        _HELD[key] = 1
        try:
            yield folder
        finally:
            del _HELD[key]
    finally:
        handle.close()


_HELD: dict[str, int] = {}  # folders this process holds, with nesting depth
LOCK_NAME = ".train.lock"
# what a training run writes into its folder (lrvq.training.loop)
RUN_FILES = ("last.safetensors", "best.safetensors", "last.json", "best.json", "log.jsonl")


def check_run_folder(folder: str | Path, inputs: Iterable[str | Path]) -> None:
    """Refuse a run folder whose files (:data:`RUN_FILES`) would replace one of ``inputs``
    (``train prior --vqvae D/best.safetensors --out D``), before any work."""
    for name in RUN_FILES:
        check_output(Path(folder) / name, inputs, what="run file")
