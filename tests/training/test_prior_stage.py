"""Stage 2: the prior trains on a frozen stage-1 checkpoint; one file holds the forecaster."""

import json
from pathlib import Path

import pytest
import torch

from lrvq.checkpoints import load_forecaster, load_vqvae, read_checkpoint
from lrvq.training.prior_stage import PriorStage
from tests.synthetic import INFO, tiny_config

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def runs(tiny_runs):
    return tiny_runs.root, tiny_runs.prior_stage, tiny_runs.prior_summary, tiny_runs.val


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


def test_prior_recipe_keys_reach_the_loop_and_ema_weights_are_saved(runs, tmp_path):
    """prior.lr_schedule / warmup / ema drive stage 2's optimiser as train.* do stage 1's; the
    EMA weights are saved beside the live ones (and the frozen VQ-VAE is averaged unchanged)."""
    from lrvq.training.loop import train

    root, _, _, val = runs
    cfg = tiny_config("prior.epochs=2", "prior.lr_schedule=cosine", "prior.warmup=0.1", "prior.ema=0.9",
                      "prior.ema_warmup=true")
    stage = PriorStage(cfg, INFO, root / "vqvae" / "best.safetensors")
    s = stage.settings()
    assert (s.schedule, s.warmup, s.ema, s.ema_warmup) == ("cosine", 0.1, 0.9, True)
    train(stage, s, val, val, tmp_path, progress_bar=False)
    tensors, _ = read_checkpoint(tmp_path / "last.safetensors")
    ema = {k[4:]: v for k, v in tensors.items() if k.startswith("ema.")}
    live = {k[6:]: v for k, v in tensors.items() if k.startswith("model.")}
    assert ema.keys() == live.keys()
    assert any(not torch.equal(ema[k], live[k]) for k in ema if k.startswith("denoiser."))
    assert all(torch.equal(ema[k], live[k]) for k in ema if k.startswith("vqvae."))
    model, _ = load_forecaster(tmp_path / "best.safetensors")  # loads as any forecaster
    assert not model.training


def test_stage1_path_is_recorded_relative_to_the_working_folder(runs, monkeypatch):
    """An absolute --vqvae inside the working folder must not put this machine's folder names
    into the forecaster's metadata (which may be shipped)."""
    root = runs[0]
    monkeypatch.chdir(root)
    stage = PriorStage(tiny_config("prior.epochs=1"), INFO, (root / "vqvae" / "best.safetensors").resolve())
    assert stage.meta()["vqvae"] == str(Path("vqvae") / "best.safetensors")
