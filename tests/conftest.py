"""Fixtures for all tests: a private cache folder per test; tests of NFL or nba-cle data skip where
that dataset is not found (SDD and ETH/UCY are embedded in the package and always there)."""

from __future__ import annotations

import pytest

from lrvq.data import DataError, data_source


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LRVQ_CACHE", str(tmp_path / "cache"))


def external_data(kind: str):
    """The data folder holding ``kind`` (nfl or nba-cle, which lrvq may not ship), or skip the test
    with a reason that names the dataset."""
    try:
        return data_source(kind).root
    except DataError:
        pytest.skip(f"{kind} data not found (it is not bundled with lrvq; docs/DATASETS.md says how to get it)")


@pytest.fixture
def nfl_data():
    return external_data("nfl")


@pytest.fixture
def nba_cle_data():
    return external_data("nba-cle")


@pytest.fixture(scope="session")
def tiny_runs(tmp_path_factory):
    """A 1-epoch tiny VQ-VAE run and a 2-epoch prior run on it, trained once per test session
    on synthetic scenes: ``root`` (``root/vqvae``, ``root/prior``), the prior stage, its
    training summary and the validation scenes."""
    from types import SimpleNamespace

    from lrvq.training import PriorStage, VQVAEStage, train
    from tests.synthetic import INFO, scenes, split, tiny_config

    root = tmp_path_factory.mktemp("runs")
    fit, val = split(scenes(24), n_val=6)
    s1 = VQVAEStage(tiny_config("train.epochs=1"), INFO)
    train(s1, s1.settings(), fit, val, root / "vqvae", progress_bar=False)
    s2 = PriorStage(tiny_config("prior.epochs=2"), INFO, root / "vqvae" / "best.safetensors")
    summary = train(s2, s2.settings(), fit, val, root / "prior", progress_bar=False)
    return SimpleNamespace(root=root, prior_stage=s2, prior_summary=summary, val=val)
