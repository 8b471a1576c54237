"""Stage 2: the prior trains on a frozen stage-1 checkpoint; one file holds the forecaster."""

import json

import pytest
import torch

from lrvq.checkpoints import load_forecaster, load_vqvae, read_checkpoint
from lrvq.evaluation.prior import prior_metrics
from lrvq.training.loop import train
from lrvq.training.prior_stage import PriorStage
from lrvq.training.vqvae_stage import VQVAEStage
from tests.synthetic import INFO, scenes, split, tiny_config

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A 1-epoch VQ-VAE run and a 2-epoch prior run on it (shared by the tests below)."""
    root = tmp_path_factory.mktemp("runs")
    fit, val = split(scenes(24), n_val=6)
    s1 = VQVAEStage(tiny_config("train.epochs=1"), INFO)
    train(s1, s1.settings(), fit, val, root / "vqvae", progress_bar=False)
    s2 = PriorStage(tiny_config("prior.epochs=2"), INFO, root / "vqvae" / "best.safetensors")
    summary = train(s2, s2.settings(), fit, val, root / "prior", progress_bar=False)
    return root, s2, summary, val


def test_prior_log_and_selection(runs):
    root, _, summary, _ = runs
    rows = [json.loads(x) for x in (root / "prior" / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    for r in rows:
        assert {"train_loss", "train_acc", "val_loss", "val_acc", "val_acc_masked"} <= set(r)
        assert 0.0 <= r["val_acc"] <= 1.0 and 0.0 <= r["val_acc_masked"] <= 1.0
    assert summary["best"] == pytest.approx(min(r["val_loss"] for r in rows))
    meta = read_checkpoint(root / "prior" / "best.safetensors")[1]
    assert meta["stage"] == "prior" and meta["vqvae"].endswith("best.safetensors")


def test_forecaster_holds_the_frozen_stage1_weights(runs):
    root, stage, _, _ = runs
    model, meta = load_forecaster(root / "prior" / "best.safetensors")
    assert not model.training
    vq, vq_meta = load_vqvae(root / "vqvae" / "best.safetensors")
    a, b = vq.state_dict(), model.vqvae.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert float(model.lambda_xi) == pytest.approx(vq_meta["lambda_xi"])
    live = stage.model.vqvae.state_dict()  # frozen all through training, not only at load
    assert all(torch.equal(a[k], live[k]) for k in a)
    # the denoiser did train: it differs from the seeded initialisation
    fresh = PriorStage(tiny_config("prior.epochs=2"), INFO, root / "vqvae" / "best.safetensors").model.denoiser
    init, trained = fresh.state_dict(), model.denoiser.state_dict()
    assert init.keys() == trained.keys()
    assert any(not torch.equal(init[k], trained[k]) for k in init)
    # the architecture comes from the stage-1 checkpoint
    assert meta["config"]["model"] == vq_meta["config"]["model"]


def test_load_forecaster_rejects_a_stage1_checkpoint(runs):
    root = runs[0]
    with pytest.raises(ValueError, match="not a stage-2"):
        load_forecaster(root / "vqvae" / "best.safetensors")
    with pytest.raises(ValueError, match="not a stage-1"):
        load_vqvae(root / "prior" / "best.safetensors")


def test_prior_metrics_are_deterministic(runs):
    root, _, _, val = runs
    model, _ = load_forecaster(root / "prior" / "best.safetensors")
    model.train()
    a, b = prior_metrics(model, val), prior_metrics(model, val)
    assert a == b
    assert set(a) == {"loss", "acc", "acc_masked"}
    assert model.training  # the mode is restored
    assert prior_metrics(model, val, seed=1) != a  # the seed does fix the steps and noise
