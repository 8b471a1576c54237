"""The shared training loop: logs, model selection, exact resume."""

import json
import warnings

import pytest
import torch

from lrvq.checkpoints import load_vqvae, read_checkpoint
from lrvq.training.loop import lr_at, train
from lrvq.training.vqvae_stage import VQVAEStage
from tests.synthetic import INFO, params_of, scenes, split, tiny_config


def _run(out, epochs, resume=False, seed=0):
    cfg = tiny_config(f"train.epochs={epochs}", f"train.seed={seed}")
    fit, val = split(scenes(40))
    stage = VQVAEStage(cfg, INFO)
    summary = train(stage, stage.settings(), fit, val, out, resume=resume, progress_bar=False)
    return stage, summary


def test_training_writes_log_best_and_last(tmp_path):
    stage, summary = _run(tmp_path, epochs=3)
    lines = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in lines] == [1, 2, 3]
    assert all("val_recon_ade" in r and "train_loss" in r for r in lines)
    best = min(r["val_recon_ade"] for r in lines)
    assert summary["best"] == pytest.approx(best)
    model, meta = load_vqvae(tmp_path / "best.safetensors")
    assert meta["train_state"]["best_epoch"] == summary["best_epoch"]
    _, last_meta = read_checkpoint(tmp_path / "last.safetensors")
    assert last_meta["train_state"]["epoch"] == 3 and "optimizer" in last_meta


class Crash(Exception):
    pass


def test_interrupted_and_resumed_run_equals_uninterrupted(tmp_path):
    full, _ = _run(tmp_path / "full", epochs=4)
    fit, val = split(scenes(40))

    def crash_after_two(epoch):
        if epoch == 2:
            raise Crash  # the process dies right after epoch 2's checkpoint is on disk

    cut = VQVAEStage(tiny_config("train.epochs=4"), INFO)
    with pytest.raises(Crash):
        train(cut, cut.settings(), fit, val, tmp_path / "cut", progress_bar=False, on_epoch_end=crash_after_two)
    torch.rand(100)  # a fresh process would not share the crashed one's RNG state
    resumed = VQVAEStage(tiny_config("train.epochs=4"), INFO)
    train(resumed, resumed.settings(), fit, val, tmp_path / "cut", resume=True, progress_bar=False)
    a, b = params_of(full.model), params_of(resumed.model)
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_a_resume_with_more_epochs_keeps_the_ramps_where_the_run_had_brought_them(tmp_path):
    """train.epochs may grow on resume (train a finished run longer): the learning rate follows
    the longer schedule, but lambda_xi must not fall back into its ramp (epoch 3 of 8 sits inside
    the ramp that the 2-epoch run had finished)."""
    ramps = ("model.lambda_hold=0.1", "model.lambda_ramp=0.3", "model.vq_warmup=0.5", "train.schedule=cosine")
    fit, val = split(scenes(40))
    first = VQVAEStage(tiny_config("train.epochs=2", *ramps), INFO)
    train(first, first.settings(), fit, val, tmp_path, progress_bar=False)
    longer = VQVAEStage(tiny_config("train.epochs=8", *ramps), INFO)
    assert longer.lambda_at(0.25) == pytest.approx(0.5)  # the schedule itself, before the resume
    train(longer, longer.settings(), fit, val, tmp_path, resume=True, progress_bar=False, force=True)
    rows = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == list(range(1, 9))
    assert rows[1]["train_lambda_xi"] == 1.0 and all(r["train_lambda_xi"] == 1.0 for r in rows[2:])
    assert longer.vq_weight_at(0.25) == 1.0 and longer.lambda_at(0.25) == 1.0
    assert rows[2]["lr"] > rows[1]["lr"]  # while the learning rate restarts on the longer cosine


def test_seeded_runs_are_reproducible_and_seeds_matter(tmp_path):
    a, _ = _run(tmp_path / "a", epochs=1, seed=3)
    b, _ = _run(tmp_path / "b", epochs=1, seed=3)
    c, _ = _run(tmp_path / "c", epochs=1, seed=4)
    pa, pb, pc = params_of(a.model), params_of(b.model), params_of(c.model)
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    assert any(not torch.equal(pa[k], pc[k]) for k in pa)


def test_refuses_to_overwrite_a_run_without_resume(tmp_path):
    _run(tmp_path, epochs=1)
    with pytest.raises(FileExistsError, match="--resume"):
        _run(tmp_path, epochs=1)


def test_learning_rate_steps_down_at_milestones():
    from lrvq.training.loop import LoopSettings

    s = LoopSettings(epochs=10, batch_size=1, lr=1.0, lr_milestones=(0.5, 0.8), lr_gamma=0.5)
    assert [lr_at(s, e) for e in (0, 4, 5, 7, 8, 9)] == [1.0, 1.0, 0.5, 0.5, 0.25, 0.25]


def test_cosine_schedule_warms_up_then_decays_to_the_floor():
    from lrvq.training.loop import LoopSettings

    s = LoopSettings(epochs=10, batch_size=1, lr=1.0, schedule="cosine", warmup=0.1, min_lr=0.01)
    lrs = [lr_at(s, 0, step, 100) for step in range(100)]
    assert lrs[0] == pytest.approx(0.1) and lrs[9] == pytest.approx(1.0)  # linear warm-up
    after = lrs[10:]
    assert all(a >= b for a, b in zip(after, after[1:]))  # then monotone decay
    assert after[-1] == pytest.approx(0.01, abs=1e-3)


RECIPE = ["train.schedule=cosine", "train.warmup=0.1", "train.ema=0.9", "train.ema_warmup=true",
          "model.codebook_init=kmeans", "model.reseed_dead=true", "model.lambda_hold=0.2",
          "model.recon_loss=l2", "model.vq_warmup=0.2"]


def test_ema_weights_are_validated_saved_as_best_and_resumed_exactly(tmp_path):
    fit, val = split(scenes(40))
    full = VQVAEStage(tiny_config("train.epochs=4", *RECIPE), INFO)
    train(full, full.settings(), fit, val, tmp_path / "full", progress_bar=False)
    tensors, meta = read_checkpoint(tmp_path / "full" / "last.safetensors")
    ema = {k[4:]: v for k, v in tensors.items() if k.startswith("ema.")}
    live = {k[6:]: v for k, v in tensors.items() if k.startswith("model.")}
    assert ema.keys() == live.keys() and any(not torch.equal(ema[k], live[k]) for k in ema)
    best, _ = read_checkpoint(tmp_path / "full" / "best.safetensors")
    if meta["train_state"]["best_epoch"] == 4:  # the best checkpoint holds the EMA weights
        assert all(torch.equal(best[f"model.{k}"], ema[k]) for k in ema)

    def crash_after_two(epoch):
        if epoch == 2:
            raise Crash

    cut = VQVAEStage(tiny_config("train.epochs=4", *RECIPE), INFO)
    with pytest.raises(Crash):
        train(cut, cut.settings(), fit, val, tmp_path / "cut", progress_bar=False, on_epoch_end=crash_after_two)
    resumed = VQVAEStage(tiny_config("train.epochs=4", *RECIPE), INFO)
    train(resumed, resumed.settings(), fit, val, tmp_path / "cut", resume=True, progress_bar=False)
    b, _ = read_checkpoint(tmp_path / "cut" / "last.safetensors")
    # k-means init happened before the cut and dead-code re-seeding state is per epoch, so the
    # resumed run equals the uninterrupted one
    for k in tensors:
        if k.startswith(("model.", "ema.")):
            assert torch.equal(tensors[k], b[k]), k


def test_log_records_cpu_seconds(tmp_path):
    _run(tmp_path, epochs=1)
    record = json.loads((tmp_path / "log.jsonl").read_text())
    assert record["cpu_seconds"] > 0


def test_ema_warmup_forgets_the_initial_weights_on_a_short_run():
    """0.999 without warm-up keeps 0.999^100 = 90% of the first weights after 100 updates; the
    warm-up decay min(0.999, (1 + n) / (10 + n)) averages over the recent ones."""
    from torch.optim.swa_utils import AveragedModel

    from lrvq.training.loop import ema_update_fn

    ends = {}
    for warmup in (False, True):
        net = torch.nn.Linear(1, 1, bias=False)
        torch.nn.init.zeros_(net.weight)
        avg = AveragedModel(net, multi_avg_fn=ema_update_fn(0.999, warmup), use_buffers=True)
        avg.update_parameters(net)  # the first update copies
        with torch.no_grad():
            net.weight.fill_(1.0)
        for _ in range(100):
            avg.update_parameters(net)
        ends[warmup] = float(avg.module.weight.detach())
    assert ends[False] == pytest.approx(1 - 0.999 ** 100, rel=1e-4)
    assert ends[True] > 0.99


def test_a_long_ema_time_constant_on_a_short_run_warns(tmp_path):
    fit, val = split(scenes(40))
    stage = VQVAEStage(tiny_config("train.epochs=1", "train.ema=0.999"), INFO)
    with pytest.warns(UserWarning, match="EMA time constant"):
        train(stage, stage.settings(), fit, val, tmp_path / "a", progress_bar=False)
    stage = VQVAEStage(tiny_config("train.epochs=1", "train.ema=0.999", "train.ema_warmup=true"), INFO)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        train(stage, stage.settings(), fit, val, tmp_path / "b", progress_bar=False)
