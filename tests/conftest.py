"""Fixtures for all tests: a private cache folder per test; real-data tests skip without data."""

from __future__ import annotations

import pytest

from lrvq.data import DataError, resolve_data_dir


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LRVQ_CACHE", str(tmp_path / "cache"))


@pytest.fixture
def real_data():
    """The shared data folder, or skip."""
    try:
        return resolve_data_dir(None)
    except DataError:
        pytest.skip("shared data folder not found")

