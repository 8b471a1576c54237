"""lrvq.parallel: work items on single-threaded worker threads."""

import threading

import pytest
import torch

from lrvq.parallel import map_on_threads


def test_results_in_order_on_single_threaded_workers_and_thread_count_restored():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        seen = []

        def work(i):
            seen.append((threading.current_thread().name, torch.get_num_threads()))
            return torch.full((3,), float(i)).sum().item()

        assert map_on_threads(work, range(6)) == [3.0 * i for i in range(6)]
        assert all(name.startswith("lrvq-group") and n == 1 for name, n in seen)
        assert torch.get_num_threads() == 2
        seen.clear()
        assert map_on_threads(work, range(3), workers=1) == [0.0, 3.0, 6.0]  # the plain loop, here
        assert all(name == threading.current_thread().name and n == 2 for name, n in seen)
    finally:
        torch.set_num_threads(before)


def test_an_error_in_a_worker_reaches_the_caller():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        def work(i):
            if i == 2:
                raise ValueError("bad item 2")
            return i

        with pytest.raises(ValueError, match="bad item 2"):
            map_on_threads(work, range(4))
    finally:
        torch.set_num_threads(before)
