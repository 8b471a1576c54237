"""Keep freed memory in the process instead of handing it back to the OS (glibc only).

The sampler allocates and frees activations of 6-13 MB per denoiser call, thousands of times
per evaluation. glibc serves blocks that large with fresh ``mmap`` pages (its threshold adapts
but stays under them) and trims the heap back to the OS after each free, so every call pays
page faults and the kernel's zeroing of the same memory again: about 20% of the sampler's time
on this project's 2-core machine (docs/study/BENCHMARKS.md). :func:`retain_freed_memory` raises
glibc's mmap threshold to its maximum (32 MB) and its trim threshold to 1 GiB, so the pages
stay mapped and are reused. It costs no memory beyond the process's peak, changes no result,
and does nothing on other C libraries (musl, macOS, Windows). ``LRVQ_KEEP_MEMORY=0`` turns it
off.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # mallopt parameters, <malloc.h>
MMAP_THRESHOLD_MAX = 32 << 20  # glibc's upper limit on 64-bit systems
TRIM_THRESHOLD = 1 << 30

_applied: bool | None = None


def retain_freed_memory() -> bool:
    """Apply the glibc settings once per process; True where they are in force."""
    global _applied
    if _applied is None:
        _applied = False
        if os.environ.get("LRVQ_KEEP_MEMORY", "1") != "0":
            try:
                libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                mallopt = libc.mallopt
            except (OSError, AttributeError):  # not glibc
                return False
            mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
            _applied = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_MAX)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _applied
