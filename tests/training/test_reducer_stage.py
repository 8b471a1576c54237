"""Stage 3: the reducer trains on guesses drawn once from a frozen forecaster; its checkpoint
is a whole forecaster that ``--select learned`` uses; resume and seeds are exact."""

import json

import pytest
import torch

import lrvq
from lrvq.checkpoints import read_checkpoint
from lrvq.rng import SceneRNG
from lrvq.training import ReducerStage, train
from lrvq.training.reducer_stage import GuessBank, draw_guesses, first_agents
from tests.synthetic import scenes, split, tiny_config

torch.set_num_threads(1)

SMALL = ["reducer.samples=12", "reducer.min_samples=6", "reducer.k=4", "reducer.d_model=16", "reducer.heads=2",
         "reducer.mlp_dim=16", "reducer.layers=1", "reducer.batch_size=4", "reducer.val_every=1", "train.threads=1"]


@pytest.fixture(scope="module")
def forecaster(tiny_runs):
    return tiny_runs.root / "prior" / "best.safetensors"


@pytest.fixture(scope="module")
def data():
    return split(scenes(24), n_val=6)


class Crash(Exception):
    pass


def _run(forecaster, data, out, *overrides, resume=False, epochs=2, crash_after=None):
    stage = ReducerStage(tiny_config(*SMALL, f"reducer.epochs={epochs}", *overrides), forecaster)
    fit, val = stage.prepare(*data, out)

    def on_epoch_end(epoch):
        if epoch == crash_after:
            raise Crash

    summary = train(stage, stage.settings(), fit, val, out, resume=resume, progress_bar=False,
                    on_epoch_end=on_epoch_end)
    return stage, summary


def test_reducer_checkpoint_is_a_forecaster_with_a_trained_reducer(forecaster, data, tmp_path):
    stage, summary = _run(forecaster, data, tmp_path / "r")
    rows = [json.loads(x) for x in (tmp_path / "r" / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    assert {"train_loss", "train_scene_loss", "val_score", "val_ade", "val_kmeans_ade", "val_joint_ade",
            "val_kmeans_scene_joint_ade"} <= set(rows[0])
    assert summary["best"] == pytest.approx(min(r["val_score"] for r in rows))
    tensors, meta = read_checkpoint(summary["best_path"])
    assert meta["stage"] == "reducer" and meta["config"]["reducer"]["k"] == 4
    assert "fit_best_of_n_ade" in meta["guess_shift"]
    # the frozen networks are the forecaster's, bit for bit
    base = read_checkpoint(forecaster)[0]
    for k, v in base.items():
        if k.startswith("model."):
            assert torch.equal(tensors[k], v.float()), k
    assert any(k.startswith("model.reducer.") for k in tensors)
    fc = lrvq.load(summary["best_path"])
    val = data[1]
    out = fc.model.forecast_modes(val.scenes.past, val.scenes.agent_mask, 4, 12, ("learned", "learned-scene", "kmeans"),
                                  generator=SceneRNG.from_keys(0, list(range(len(val)))))
    assert out["learned"].shape == out["kmeans"].shape
    assert not torch.allclose(out["learned"], out["kmeans"])  # it learned something
    assert torch.isfinite(out["learned-scene"]).all()


def test_an_untrained_refiner_reproduces_the_kmeans_forecasts(forecaster, data):
    """The refiner's residual head starts at zero, so before training ``learned`` is per-agent
    k-means of the same draw, to the bit, and ``learned-scene`` is ``kmeans-scene``."""
    model = lrvq.load(forecaster).model
    model.attach_reducer(tiny_config(*SMALL).reducer)
    val = data[1]
    gen = lambda: SceneRNG.from_keys(3, list(range(len(val))))  # noqa: E731
    out = model.forecast_modes(val.scenes.past, val.scenes.agent_mask, 4, 12,
                               ("kmeans", "learned", "kmeans-scene", "learned-scene"), generator=gen())
    assert torch.allclose(out["learned"], out["kmeans"], atol=1e-5)
    assert torch.allclose(out["learned-scene"], out["kmeans-scene"], atol=1e-5)


def test_resume_is_exact_and_seeds_repeat(forecaster, data, tmp_path):
    _, once = _run(forecaster, data, tmp_path / "once")
    with pytest.raises(Crash):  # killed after its first epoch's checkpoint
        _run(forecaster, data, tmp_path / "twice", crash_after=1)
    _, resumed = _run(forecaster, data, tmp_path / "twice", resume=True)
    _, again = _run(forecaster, data, tmp_path / "again")
    a, b, c = (read_checkpoint(s["last_path"])[0] for s in (once, resumed, again))
    for k in a:
        if k.startswith("model.reducer."):
            assert torch.equal(a[k], b[k]), k
            assert torch.equal(a[k], c[k]), k
    _, other = _run(forecaster, data, tmp_path / "seed1", "train.seed=1")
    d = read_checkpoint(other["last_path"])[0]
    assert any(not torch.equal(a[k], d[k]) for k in a if k.startswith("model.reducer."))


def test_guesses_are_drawn_once_and_redrawn_when_the_settings_change(forecaster, data, tmp_path, monkeypatch):
    _run(forecaster, data, tmp_path / "r", epochs=1)
    files = sorted((tmp_path / "r" / "guesses" / "fit").glob("*.safetensors"))
    assert files
    calls = []
    import lrvq.training.reducer_stage as rs

    real = rs.draw_guesses
    monkeypatch.setattr(rs, "draw_guesses", lambda *a, **k: calls.append(1) or real(*a, **k))
    stage = ReducerStage(tiny_config(*SMALL, "reducer.epochs=2"), forecaster)
    stage.prepare(*data, tmp_path / "r")
    assert calls == []  # same forecaster, sampler, seed and scenes: read back
    stage = ReducerStage(tiny_config(*SMALL[1:], "reducer.samples=14"), forecaster)
    stage.prepare(*data, tmp_path / "r")
    assert len(calls) == 2  # fit and val drawn again with 14 guesses
    assert stage.fit_bank.guesses.shape[1] == 14


def test_guess_bank_lines_up_with_evaluation_draws(forecaster, data):
    """The cached guesses of a scene are the ones ``forecast_modes`` draws for it with the same
    per-scene seed, whichever batch the scene is in."""
    model = lrvq.load(forecaster).model
    fit = data[0]
    bank = GuessBank(fit, draw_guesses(model, fit, 5, None, seed=11, batch_scenes=7))
    batch = fit.scenes.select(torch.tensor([3, 9, 10]))
    direct = model.forecast_modes(batch.past, batch.agent_mask, 5, 5, ("none",),
                                  generator=SceneRNG.from_keys(11, batch.scene_ids.tolist()))["none"]
    assert torch.allclose(bank.for_batch(batch), direct, atol=1e-5)


def test_first_agents_keeps_whole_scenes_up_to_the_cap():
    s = scenes(30)
    sub = first_agents(s, 10, seed=0)
    assert sub.num_agents <= 10 and len(sub) < len(s)
    assert first_agents(s, 10, seed=0).scenes.scene_ids.tolist() == sub.scenes.scene_ids.tolist()
    assert first_agents(s, 10_000, seed=0) is s


def test_the_guesses_reverse_steps_can_be_set(forecaster):
    stage = ReducerStage(tiny_config(*SMALL, "reducer.sample_steps=3"), forecaster)
    assert stage.sampling["steps"] == 3 and stage.model.sample_steps == 3
    with pytest.raises(ValueError, match="above the prior's 10 diffusion steps"):
        ReducerStage(tiny_config(*SMALL, "reducer.sample_steps=11"), forecaster)


def test_the_reducer_stage_refuses_torchrun(forecaster, monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "2")
    with pytest.raises(ValueError, match="without torchrun"):
        ReducerStage(tiny_config(*SMALL), forecaster)


def test_a_reducer_run_loads_with_the_sampler_its_guesses_were_drawn_with(forecaster, data, tmp_path):
    """``lrvq.load`` of a reducer checkpoint samples as its guesses were drawn (steps, temperature,
    k-means knobs), not with the config's defaults, so a cost study of the run scores what was
    trained; arguments still override."""
    _, summary = _run(forecaster, data, tmp_path / "r", "reducer.sample_steps=3", epochs=1)
    meta = read_checkpoint(summary["best_path"])[1]
    assert meta["sampling"]["steps"] == 3 and lrvq.load(forecaster).model.sample_steps != 3
    fc = lrvq.load(summary["best_path"])
    assert fc.model.sample_steps == 3 and fc.model.speed_cap is None
    assert fc.model.sample_temperature == meta["sampling"]["temperature"]
    assert lrvq.load(summary["best_path"], temperature=0.5).model.sample_temperature == 0.5


def test_a_damaged_guess_cache_is_drawn_again_with_a_notice(forecaster, data, tmp_path):
    """Round three: the guess cache checks itself; a truncated or NaN chunk, or garbage in key.json,
    is named in one notice and drawn again (the same guesses: they are seeded), never a traceback
    or a "training diverged"."""
    import warnings

    from safetensors.torch import load_file, save_file

    out = tmp_path / "r"
    stage = ReducerStage(tiny_config(*SMALL, "reducer.epochs=1"), forecaster)
    stage.prepare(*data, out)
    chunk = next((out / "guesses" / "fit").glob("0*.safetensors"))
    good = load_file(str(chunk))["guesses"].clone()  # not a view of the file, which is damaged below
    damages = {
        "truncated": lambda: chunk.write_bytes(chunk.read_bytes()[:100]),
        "nan": lambda: save_file({"guesses": torch.full_like(good, float("nan"))}, str(chunk)),
        "key": lambda: (out / "guesses" / "fit" / "key.json").write_bytes(b"\xff\xfe garbage"),
    }
    for name, damage in damages.items():
        damage()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            ReducerStage(tiny_config(*SMALL, "reducer.epochs=1"), forecaster).prepare(*data, out)
        notices = [str(w.message) for w in caught if "guess cache" in str(w.message)]
        assert len(notices) == 1 and ("key.json" in notices[0] if name == "key" else chunk.name in notices[0]), notices
        assert torch.equal(load_file(str(chunk))["guesses"], good), name
