"""Independent pieces of CPU work on single-threaded worker threads instead of one multi-threaded pool.

The sampler handles a batch as consecutive groups of scenes (``lrvq.models.lrvq.scene_chunks``),
and with per-scene generators (:mod:`lrvq.rng`) the groups share nothing. Splitting each
operator over torch's intra-op threads scales poorly at this model's size (d = 64): the
reverse chain ran 1.78x faster on 2 threads than on 1, and the many small tensors (k-means,
step bookkeeping) stay below torch's grain size and run on one thread anyway. Running whole
groups side by side, one per thread with one intra-op thread each, keeps every core busy:
200 -> 20 on SDD was about 1.13x faster than the 2-thread pool (docs/study/BENCHMARKS.md). torch
releases the GIL inside its operators, so Python threads suffice. Each group computes what a
one-thread run computes, bit for bit; against a multi-threaded run, floats differ by rounding
(a GEMM sums in another order when split over threads).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Iterable, TypeVar

import torch

T = TypeVar("T")
R = TypeVar("R")


def map_on_threads(fn: Callable[[T], R], items: Iterable[T], workers: int | None = None) -> list[R]:
    """``[fn(x) for x in items]``, spread over ``workers`` threads (default: torch's intra-op
    thread count), each running torch single-threaded. With one worker, or one item, it is the
    plain loop on the caller's threads. The caller's thread count is restored afterwards."""
    items = list(items)
    threads = torch.get_num_threads()
    workers = min(threads if workers is None else int(workers), len(items))
    if workers <= 1:
        return [fn(x) for x in items]

    def single_threaded(x: T) -> R:
        torch.set_num_threads(1)  # OpenMP's setting is per thread; MKL's is global, restored below
        return fn(x)

    try:
        with ThreadPoolExecutor(workers, thread_name_prefix="lrvq-group") as pool:
            return list(pool.map(single_threaded, items))
    finally:
        torch.set_num_threads(threads)
