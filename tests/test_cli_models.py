"""The model commands end to end on a synthetic ``csv:`` dataset: train, evaluate, predict, plot, fit."""

import json
import os

import numpy as np
import pandas as pd
import pytest
import torch
import yaml

from lrvq import cli
from tests.synthetic import TINY_OVERRIDES

torch.set_num_threads(1)

# tests/synthetic.py's tiny model as command-line overrides (later ones win): one epoch each
TINY = TINY_OVERRIDES + ["train.epochs=1", "train.batch_size=16", "prior.epochs=1", "prior.batch_size=16"]
FRAMES = 30  # frame step 1; windows of 8 + 12 frames: 11 per scene


def _write_tracks(path, scenes=3, agents=3, frames=FRAMES, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(scenes):
        for a in range(agents):
            xy = rng.normal(size=2) * 3 + np.cumsum(rng.normal(size=(frames, 2)) * 0.3 + 0.2, 0)
            rows += [(f, f"p{a}", x, y, f"s{s}") for f, (x, y) in enumerate(xy)]
    pd.DataFrame(rows, columns=["frame", "agent_id", "x", "y", "scene"]).to_csv(path, index=False)
    return path


def _main(*args):
    return cli.main([str(a) for a in args])


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LRVQ_CACHE", str(root / "cache"))
        mp.delenv("LRVQ_DEBUG", raising=False)
        yield root, _write_tracks(root / "tracks.csv")


@pytest.fixture(scope="module")
def runs(env):
    """Stage 1 then stage 2 through the CLI (overrides after the options)."""
    root, csv = env
    data = f"data.dataset=csv:{csv}"
    assert _main("train", "vqvae", "--out", root / "vq", "--no-progress", data, *TINY) == 0
    assert _main("train", "prior", "--vqvae", root / "vq" / "best.safetensors", "--out", root / "prior",
                 "--no-progress", data, *TINY) == 0
    return root, csv


def test_training_writes_both_runs(runs):
    root, _ = runs
    for run in ("vq", "prior"):
        assert (root / run / "best.safetensors").is_file() and (root / run / "last.safetensors").is_file()
        rows = [json.loads(x) for x in (root / run / "log.jsonl").read_text().splitlines()]
        assert [r["epoch"] for r in rows] == [1]
    assert "val_recon_ade" in rows[0] or "val_loss" in rows[0]


def test_evaluate_forecaster(runs, capsys):
    root, csv = runs
    out = root / "res.json"
    assert _main("evaluate", "--checkpoint", root / "prior", "--dataset", f"csv:{csv}", "--samples", 6,
                 "--k", 3, "--steps", 2, "--no-progress", "--output", out) == 0
    r = json.loads(out.read_text())
    assert r["k"] == 3 and r["num_scenes"] == 33 and r["num_agents"] == 99
    for h in r["horizons"].values():
        assert set(h) >= {"ade", "fde", "joint_ade", "joint_fde"}
        assert np.isfinite(h["ade"]) and np.isfinite(h["fde"]) and h["ade"] >= 0
        assert h["joint_ade"] is None and h["joint_fde"] is None  # per-agent k-means: not coherent
    prior = r["extra"]["prior"]
    assert 0.0 <= prior["acc"] <= 1.0 and 0.0 <= prior["acc_masked"] <= 1.0
    assert r["extra"]["params"] == {"samples": 6, "select": "kmeans", "steps": 2, "rng": "per-scene (lrvq.rng)"}
    assert "prior code accuracy" in capsys.readouterr().out


def test_evaluate_says_what_it_does_at_every_step(runs, capsys):
    """No silent phase: reading, sampling, the report passes and writing each show a bar or a
    status line on stderr; --no-progress keeps stderr quiet (as test_evaluate_forecaster checks)."""
    root, csv = runs
    out = root / "talk.json"
    assert _main("evaluate", "--checkpoint", root / "prior", "--dataset", f"csv:{csv}", "--samples", 6,
                 "--k", 3, "--steps", 2, "--output", out) == 0
    err = capsys.readouterr().err
    steps = ["lrvq: reading the test split", "evaluate lrvq 6->3 kmeans:", "reconstruction report:",
             "prior accuracy:", "prior accuracy, sampled chains:", f"lrvq: writing {out}"]
    assert all(step in err for step in steps), err
    assert [err.index(step) for step in steps] == sorted(err.index(step) for step in steps)
    assert _main("evaluate", "--checkpoint", root / "prior", "--dataset", f"csv:{csv}", "--samples", 6,
                 "--k", 3, "--steps", 2, "--no-progress", "--output", out) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("flag, value, off, key, whose", [
    ("--temperature", 0.25, "1", "temperature", "the prior's"),
    ("--speed-cap", 0.05, "inf", "speed_cap", "the forecaster's"),  # 0.05: below every synthetic scene's speed
])
def test_evaluate_sampler_knobs_are_used_and_recorded(runs, capsys, flag, value, off, key, whose):
    """--temperature and --speed-cap reach the sampler (other forecasts, same seed) and the results
    file; their neutral value (T = 1, cap inf) gives the forecasts without the flag; a non-positive
    one, or one given to a baseline, is refused before any work."""
    root, csv = runs
    args = ["evaluate", "--checkpoint", root / "prior", "--dataset", f"csv:{csv}", "--samples", 6, "--k", 3,
            "--steps", 2, "--limit", 8, "--no-progress"]
    assert _main(*args, "--output", root / "plain.json") == 0
    assert _main(*args, flag, value, "--output", root / "knob.json") == 0
    assert _main(*args, flag, off, "--output", root / "off.json") == 0
    plain, knob, neutral = (json.loads((root / f).read_text()) for f in ("plain.json", "knob.json", "off.json"))
    assert key not in plain["extra"]["params"] and knob["extra"]["params"][key] == value
    assert plain["horizons"] != knob["horizons"] and plain["horizons"] == neutral["horizons"]
    for bad in ("0", "-1", "nan"):
        with pytest.raises(SystemExit) as exit_:
            _main(*args, flag, bad)
        assert exit_.value.code == 2 and "positive number" in capsys.readouterr().err
    assert _main("evaluate", "--dataset", f"csv:{csv}", "--method", "cv", flag, 0.5) == 2
    assert f"{flag} is {whose}:" in capsys.readouterr().err


@pytest.mark.parametrize("flag, value, key, recorded, bads, message", [
    ("--time-weight", 3, "kmeans_time_weight", 3.0, ("-1", "nan", "inf"), "number >= 0"),
    ("--kmeans-restarts", 5, "kmeans_restarts", 5, ("0", "-2", "1.5"), "restarts"),
])
def test_evaluate_kmeans_knobs_are_used_and_recorded(runs, capsys, flag, value, key, recorded, bads, message):
    """--time-weight and --kmeans-restarts reach the per-agent k-means (other forecasts from the same
    draw) and the results file; a bad value, or one given to a baseline, is refused before any work."""
    root, csv = runs
    args = ["evaluate", "--checkpoint", root / "prior", "--dataset", f"csv:{csv}", "--samples", 12, "--k", 3,
            "--steps", 2, "--limit", 8, "--no-progress"]
    assert _main(*args, "--output", root / "plain.json") == 0
    assert _main(*args, flag, value, "--output", root / "knob.json") == 0
    plain, knob = (json.loads((root / f).read_text()) for f in ("plain.json", "knob.json"))
    assert key not in plain["extra"]["params"] and knob["extra"]["params"][key] == recorded
    assert plain["horizons"] != knob["horizons"]
    for bad in bads:
        with pytest.raises(SystemExit) as exit_:
            _main(*args, flag, bad)
        assert exit_.value.code == 2 and message in capsys.readouterr().err
    assert _main("evaluate", "--dataset", f"csv:{csv}", "--method", "cv", flag, 2) == 2
    assert f"{flag} is the forecaster's k-means'" in capsys.readouterr().err


def test_evaluate_several_selections_from_one_draw(runs, capsys):
    root, csv = runs
    assert _main("evaluate", "--checkpoint", root / "prior", "--dataset", f"csv:{csv}", "--samples", 6,
                 "--k", 3, "--steps", 2, "--limit", 8, "--no-progress", "--select", "kmeans,kmeans-scene,uniform",
                 "--output", root / "multi_{select}.json") == 0
    runs_ = {m: json.loads((root / f"multi_{m}.json").read_text()) for m in ("kmeans", "kmeans-scene", "uniform")}
    for m, r in runs_.items():
        assert r["extra"]["select"] == m and r["extra"]["params"]["select"] == m
        assert r["extra"]["modes_in_draw"] == ["kmeans", "kmeans-scene", "uniform"]
        joint = r["horizons"]["4.8"]["joint_ade"] if "4.8" in r["horizons"] else next(iter(r["horizons"].values()))["joint_ade"]
        assert (joint is None) == (m == "kmeans")
        assert r["extra"]["coherent"] == (m != "kmeans")
    out = capsys.readouterr().out
    assert "joint '-' for lrvq 6->3 kmeans" in out
    # the kmeans-scene row equals a run of kmeans-scene alone (one draw, separate streams)
    assert _main("evaluate", "--checkpoint", root / "prior", "--dataset", f"csv:{csv}", "--samples", 6,
                 "--k", 3, "--steps", 2, "--limit", 8, "--no-progress", "--select", "kmeans-scene",
                 "--output", root / "alone.json") == 0
    assert json.loads((root / "alone.json").read_text())["horizons"] == runs_["kmeans-scene"]["horizons"]
    with pytest.raises(SystemExit) as exit_:
        _main("evaluate", "--checkpoint", root / "prior", "--select", "none,kmeans")
    assert exit_.value.code == 2 and "own draw" in capsys.readouterr().err


def test_evaluate_reconstruction(runs, capsys):
    root, _ = runs
    out = root / "recon.json"
    # the dataset defaults to the checkpoint's own
    assert _main("evaluate", "--checkpoint", root / "vq" / "best.safetensors", "--reconstruct",
                 "--limit", 5, "--no-progress", "--output", out) == 0
    r = json.loads(out.read_text())
    assert r["num_scenes"] == 5 and r["metrics"]["recon_ade"] >= 0
    assert "recon_ade" in capsys.readouterr().out
    # a stage-2 checkpoint with --reconstruct reports its VQ-VAE
    assert _main("evaluate", "--checkpoint", root / "prior", "--reconstruct", "--limit", 5, "--output", out) == 0
    assert json.loads(out.read_text())["metrics"]["recon_ade"] == pytest.approx(r["metrics"]["recon_ade"])


def test_predict(runs, capsys):
    root, csv = runs
    out = root / "pred.csv"
    assert _main("predict", "--checkpoint", root / "prior" / "best.safetensors", "--input", csv,
                 "--output", out, "--k", 3, "--samples", 6, "--steps", 2, "--no-progress") == 0
    table = pd.read_csv(out)
    assert len(table) == 3 * 3 * 3 * 12  # latest window of 3 scenes x 3 agents x K x T
    assert (table["obs_end_frame"] == FRAMES - 1).all()
    assert (table["frame"] == table["obs_end_frame"] + table["step"]).all()
    assert f"{len(table)} rows (9 agent-windows" in capsys.readouterr().out


@pytest.mark.parametrize("command", ["evaluate", "predict", "plot"])
def test_forecasting_commands_take_every_sampler_flag(command):
    """--temperature, --time-weight, --kmeans-restarts, --speed-cap and --guidance on each forecasting command,
    passed to lrvq.load under their keyword names (None when not given: the model's own)."""
    parser = cli.build_parser()
    base = {"evaluate": ["--checkpoint", "x"], "predict": ["--checkpoint", "x", "--input", "a.csv", "--output", "b.csv"],
            "plot": ["--checkpoint", "x", "--scene", "0", "--output", "c.png"]}[command]
    given = parser.parse_args([command, *base, "--temperature", "0.5", "--time-weight", "1", "--kmeans-restarts", "3",
                               "--speed-cap", "inf", "--guidance", "2"])
    assert cli._sampler_overrides(given) == {"temperature": 0.5, "time_weight": 1.0, "kmeans_restarts": 3,
                                             "speed_cap": float("inf"), "guidance": 2.0}
    assert set(cli._sampler_overrides(parser.parse_args([command, *base])).values()) == {None}


def test_a_prior_trained_with_context_dropout_is_guided_by_evaluate(runs, capsys):
    """prior.context_dropout trains a prior that --guidance can steer: g = 1 is its plain forecasts,
    g = 2 others (recorded in the results); the plainly trained prior refuses --guidance 2 with a
    clear error before any work, and a negative g is refused by the parser."""
    root, csv = runs
    data = f"data.dataset=csv:{csv}"
    assert _main("train", "prior", "--vqvae", root / "vq" / "best.safetensors", "--out", root / "guided",
                 "--no-progress", data, *TINY, "prior.context_dropout=0.2") == 0
    args = ["evaluate", "--dataset", f"csv:{csv}", "--samples", 6, "--k", 3, "--steps", 2, "--limit", 8,
            "--no-progress"]
    guided = ["--checkpoint", root / "guided"]
    assert _main(*args, *guided, "--output", root / "g0.json") == 0
    assert _main(*args, *guided, "--guidance", 1, "--output", root / "g1.json") == 0
    assert _main(*args, *guided, "--guidance", 2, "--output", root / "g2.json") == 0
    plain, one, two = (json.loads((root / f).read_text()) for f in ("g0.json", "g1.json", "g2.json"))
    assert "guidance" not in plain["extra"]["params"] and two["extra"]["params"]["guidance"] == 2.0
    assert plain["horizons"] == one["horizons"] != two["horizons"]
    capsys.readouterr()
    assert _main(*args, "--checkpoint", root / "prior", "--guidance", 2) == 2
    assert "trained without context dropout" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_:
        _main(*args, *guided, "--guidance", "-1")
    assert exit_.value.code == 2 and "number >= 0" in capsys.readouterr().err


def test_init_moves_a_prior_between_plain_and_context_dropout(runs):
    """--init of a plain prior into one trained with context dropout keeps every trained weight and
    starts a fresh null memory; a guided prior fine-tuned plainly drops its null memory."""
    from lrvq.checkpoints import read_checkpoint

    root, csv = runs
    data = f"data.dataset=csv:{csv}"
    vq = root / "vq" / "best.safetensors"
    assert _main("train", "prior", "--vqvae", vq, "--init", root / "prior", "--out", root / "to_guided",
                 "--no-progress", data, *TINY, "prior.context_dropout=0.2", "prior.lr=1e-12") == 0
    start, _ = read_checkpoint(root / "prior" / "best.safetensors")
    guided, _ = read_checkpoint(root / "to_guided" / "last.safetensors")
    assert "model.denoiser.null_context" in guided and "model.denoiser.null_context" not in start
    moved = [k for k in start if k.startswith("model.denoiser.")
             and not torch.allclose(start[k].float(), guided[k].float(), atol=1e-6)]
    assert moved == []  # lr 1e-12: still the trained weights
    assert _main("train", "prior", "--vqvae", vq, "--init", root / "to_guided", "--out", root / "to_plain",
                 "--no-progress", data, *TINY) == 0
    assert "model.denoiser.null_context" not in read_checkpoint(root / "to_plain" / "last.safetensors")[0]


def test_predict_with_a_speed_cap_writes_other_forecasts(runs):
    root, csv = runs
    args = ["predict", "--checkpoint", root / "prior", "--input", csv, "--k", 3, "--samples", 6, "--steps", 2,
            "--no-progress"]
    assert _main(*args, "--output", root / "p_plain.csv") == 0
    assert _main(*args, "--speed-cap", 0.05, "--output", root / "p_cap.csv") == 0
    plain, cap = pd.read_csv(root / "p_plain.csv"), pd.read_csv(root / "p_cap.csv")
    assert plain[["scene", "agent_id", "frame"]].equals(cap[["scene", "agent_id", "frame"]])
    assert not np.allclose(plain[["x", "y"]], cap[["x", "y"]])


def test_export_half_precision_loads_and_forecasts(runs, capsys):
    """``lrvq export``: float16 weights, no optimizer state, about half the size; the copy loads
    into a float32 model whose weights match the original to float16 precision."""
    from safetensors import safe_open

    from lrvq.checkpoints import load_forecaster

    root, _ = runs
    out = root / "shipped.safetensors"
    assert _main("export", root / "prior", out) == 0
    assert "MB" in capsys.readouterr().out
    with safe_open(str(out), "pt") as f:
        keys = list(f.keys())
        assert keys and all(k.startswith("model.") for k in keys)
        assert all(f.get_tensor(k).dtype in (torch.float16, torch.int64, torch.bool) for k in keys)
    assert _main("export", root / "prior", root / "f32.safetensors", "--float32") == 0
    assert out.stat().st_size < 0.75 * (root / "f32.safetensors").stat().st_size  # same header, half the data
    full, _ = load_forecaster(root / "prior" / "best.safetensors")
    half, meta = load_forecaster(out)
    assert meta["exported"]["dtype"] == "float16"
    for (name, a), b in zip(full.state_dict().items(), half.state_dict().values()):
        assert b.dtype == a.dtype, name
        assert torch.allclose(a.float(), b.float(), rtol=1e-3, atol=1e-3), name
    assert _main("export", root / "missing", out) == 2  # a clear error, the old file kept
    assert out.is_file()


def test_export_stage1_of_a_forecaster_trains_a_new_prior(runs, capsys):
    """``lrvq export --stage vqvae``: a forecaster's VQ-VAE alone, as a stage-1 checkpoint equal to
    the one inside the forecaster, on which ``lrvq train prior`` builds a new stage 2."""
    from safetensors import safe_open

    from lrvq.checkpoints import load_forecaster, load_vqvae

    root, csv = runs
    stage1 = root / "stage1.safetensors"
    assert _main("export", root / "prior", stage1, "--stage", "vqvae", "--float32") == 0
    # float32 as labelled, even when taken out of a float16 (shipped-style) file
    assert _main("export", root / "prior", root / "half.safetensors") == 0
    assert _main("export", root / "half.safetensors", root / "s1.safetensors", "--stage", "vqvae", "--float32") == 0
    with safe_open(str(root / "s1.safetensors"), "pt") as f:
        assert {f.get_tensor(k).dtype for k in f.keys() if f.get_tensor(k).is_floating_point()} == {torch.float32}
    vqvae, meta = load_vqvae(stage1)
    forecaster, fmeta = load_forecaster(root / "prior" / "best.safetensors")
    assert meta["stage"] == "vqvae" and meta["exported"]["stage_of"] == "prior"
    assert "train_state" not in meta and meta["lambda_xi"] == fmeta["lambda_xi"]
    own, inner = vqvae.state_dict(), forecaster.vqvae.state_dict()
    assert own.keys() == inner.keys() and all(torch.equal(own[k], inner[k]) for k in own)
    assert _main("train", "prior", "--vqvae", stage1, "--out", root / "prior2", "--no-progress",
                 f"data.dataset=csv:{csv}", *TINY) == 0
    again, _ = load_forecaster(root / "prior2" / "best.safetensors")
    assert all(torch.equal(a, b) for a, b in zip(again.vqvae.state_dict().values(), inner.values()))
    # a stage-1 file holds no prior: a clear error, nothing written
    capsys.readouterr()
    assert _main("export", root / "vq", root / "no.safetensors", "--stage", "prior") == 2
    assert "holds no prior" in capsys.readouterr().err and not (root / "no.safetensors").exists()


def test_init_starts_a_run_from_trained_weights(runs, capsys):
    """``lrvq train --init``: stage 1 from a forecaster's VQ-VAE, stage 2 from its prior network,
    each with a fresh schedule (at a learning rate of ~0 the weights stay the trained ones); the
    start is recorded by name and content hash, a resume must name the same weights, and a file
    without that part is a clear error."""
    import shutil

    from lrvq.checkpoints import file_sha256, load_forecaster, load_vqvae, read_checkpoint

    root, csv = runs
    data, still = f"data.dataset=csv:{csv}", ["train.lr=1e-12", "prior.lr=1e-12", "model.reseed_dead=false"]
    trained, _ = load_forecaster(root / "prior" / "best.safetensors")
    assert _main("train", "vqvae", "--init", root / "prior", "--out", root / "vq_init", "--no-progress",
                 data, *TINY, *still) == 0
    vqvae, meta = load_vqvae(root / "vq_init" / "best.safetensors")
    assert meta["init"] == str(root / "prior") and meta["lambda_xi"] == 1.0
    start_sha = file_sha256(root / "prior" / "best.safetensors")  # the folder's file, not its name
    assert meta["init_sha256"] == start_sha
    for k, v in vqvae.state_dict().items():
        assert torch.allclose(v, trained.vqvae.state_dict()[k], atol=1e-6), k
    assert _main("train", "prior", "--vqvae", root / "vq_init" / "best.safetensors",
                 "--init", root / "prior" / "best.safetensors", "--out", root / "prior_init", "--no-progress", data, *TINY, *still) == 0
    again, again_meta = load_forecaster(root / "prior_init" / "best.safetensors")
    # the forecaster names both starts: its prior's and its stage 1's
    assert again_meta["init"] == str(root / "prior" / "best.safetensors")
    assert again_meta["vqvae_init"] == str(root / "prior")
    assert again_meta["init_sha256"] == again_meta["vqvae_init_sha256"] == start_sha
    # its stage 1 taken out again carries that stage 1's start, not the prior's
    assert _main("export", root / "prior_init", root / "s1.safetensors", "--stage", "vqvae") == 0
    s1_meta = load_vqvae(root / "s1.safetensors")[1]
    assert (s1_meta["init"], s1_meta["init_sha256"]) == (str(root / "prior"), start_sha)
    assert "vqvae_init" not in s1_meta and "vqvae_init_sha256" not in s1_meta
    for k, v in again.denoiser.state_dict().items():
        assert torch.allclose(v, trained.denoiser.state_dict()[k], atol=1e-6), k
    # a resume without the same --init would change the run's schedules: refused, kept
    before = read_checkpoint(root / "vq_init" / "last.safetensors")[1]["train_state"]
    capsys.readouterr()
    assert _main("train", "vqvae", "--resume", "--out", root / "vq_init", "--no-progress", data, *TINY, *still) == 2
    assert "--init" in capsys.readouterr().err
    assert read_checkpoint(root / "vq_init" / "last.safetensors")[1]["train_state"] == before
    # nor with the same name for other weights (a shipped model replaced since the run began)
    start = root / "start.safetensors"
    shutil.copy(root / "prior" / "best.safetensors", start)
    assert _main("train", "vqvae", "--init", start, "--out", root / "vq_named", "--no-progress", data, *TINY, *still) == 0
    shutil.copy(root / "vq_init" / "best.safetensors", start)
    before = read_checkpoint(root / "vq_named" / "last.safetensors")[1]["train_state"]
    capsys.readouterr()
    assert _main("train", "vqvae", "--resume", "--init", start, "--out", root / "vq_named", "--no-progress",
                 data, *TINY, *still) == 2
    assert "other weights" in capsys.readouterr().err
    assert read_checkpoint(root / "vq_named" / "last.safetensors")[1]["train_state"] == before
    # a stage-1 file has no prior network to start from
    assert _main("train", "prior", "--vqvae", root / "vq" / "best.safetensors", "--init", root / "vq",
                 "--out", root / "prior_bad", "--no-progress", data, *TINY) == 2
    assert "no denoiser weights" in capsys.readouterr().err and not (root / "prior_bad").exists()


def test_plots(runs):
    root, _ = runs
    png = root / "scene.png"
    assert _main("plot", "--checkpoint", root / "prior", "--scene", 0, "--k", 3, "--samples", 6,
                 "--steps", 2, "--output", png) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert _main("plot", "--checkpoint", root / "prior", "--scene", 0, 2, "--k", 2, "--samples", 4,
                 "--steps", 2, "--output", root / "many.png") == 0
    assert (root / "many_0.png").is_file() and (root / "many_2.png").is_file()
    curves = root / "c.png"
    assert _main("plot", "--log", f"run={root / 'vq' / 'log.jsonl'}", str(root / "prior" / "log.jsonl"),
                 "--output", curves) == 0
    assert curves.read_bytes()[:4] == b"\x89PNG"


def test_plot_log_labels_may_hold_equals_signs_and_must_differ(runs, capsys):
    """``--log LABEL=LOG``: the path is the first existing file named after an "=", so a label
    such as "lr=1e-3" works; two logs under one label would overwrite each other's curves."""
    root, _ = runs
    log = root / "vq" / "log.jsonl"
    curves = root / "eq.png"
    assert _main("plot", "--log", f"lr=1e-3={log}", f"lr=3e-4={root / 'prior' / 'log.jsonl'}", "--output", curves) == 0
    assert curves.read_bytes()[:4] == b"\x89PNG"
    capsys.readouterr()
    assert _main("plot", "--log", f"run={log}", f"run={root / 'prior' / 'log.jsonl'}", "--output", root / "dup.png") == 2
    assert "more than one log labelled 'run'" in capsys.readouterr().err and not (root / "dup.png").exists()
    assert _main("plot", "--log", f"a=b={root / 'missing.jsonl'}", "--output", root / "miss.png") == 2
    assert "b=" in capsys.readouterr().err  # no file named after either "=": the first one splits


def test_plot_log_metric_picks_the_validation_keys(runs, capsys):
    """``--metric``: priors of different prior.aux_weight are compared by a key whose scale does not
    depend on it (val_acc_masked); a log without the key is an error, not an empty curve."""
    root, _ = runs
    prior, vq = root / "prior" / "log.jsonl", root / "vq" / "log.jsonl"
    curves = root / "acc.png"
    assert _main("plot", "--log", f"p={prior}", "--metric", "val_acc_masked", "--output", curves) == 0
    assert curves.read_bytes()[:4] == b"\x89PNG"
    capsys.readouterr()
    assert _main("plot", "--log", f"p={prior}", f"v={vq}", "--metric", "val_acc_masked", "--output", root / "m.png") == 2
    err = capsys.readouterr().err
    assert "no val_acc_masked in this log" in err and "val_recon_ade" in err and not (root / "m.png").exists()
    assert _main("plot", "--metric", "val_loss", "--output", root / "n.png") == 2
    assert "--metric is for learning curves" in capsys.readouterr().err


def test_plot_log_chain_continues_the_epochs(runs, capsys):
    """``--chain`` draws the logs as one training continued; without --log it is refused."""
    root, _ = runs
    vq = root / "vq" / "log.jsonl"
    assert _main("plot", "--log", f"a={vq}", f"b={vq}", "--chain", "--output", root / "chain.png") == 0
    assert (root / "chain.png").read_bytes()[:4] == b"\x89PNG"
    capsys.readouterr()
    assert _main("plot", "--chain", "--output", root / "c2.png") == 2
    assert "--chain is for learning curves" in capsys.readouterr().err and not (root / "c2.png").exists()


def test_plot_agent_modes_and_gif(runs, capsys):
    """``--agent`` zooms on one agent, ``--modes`` draws the K joint scene futures of a
    scene-coherent selection (and refuses per-agent k-means), ``--gif`` writes an animation."""
    root, _ = runs
    small = ("--k", 3, "--samples", 6, "--steps", 2)
    assert _main("plot", "--checkpoint", root / "prior", "--scene", 0, "--agent", 0, *small,
                 "--output", root / "agent.png") == 0
    assert (root / "agent.png").read_bytes()[:4] == b"\x89PNG"
    assert _main("plot", "--checkpoint", root / "prior", "--scene", 0, "--select", "kmeans-scene", "--modes",
                 *small, "--output", root / "modes.png") == 0
    assert (root / "modes.png").read_bytes()[:4] == b"\x89PNG"
    assert _main("plot", "--checkpoint", root / "prior", "--scene", 0, "--gif", *small, "--output", root / "anim") == 0
    assert (root / "anim.gif").read_bytes()[:6] == b"GIF89a"
    capsys.readouterr()
    assert _main("plot", "--checkpoint", root / "prior", "--scene", 0, "--modes", *small,
                 "--output", root / "no.png") == 2
    assert "--select kmeans is not scene-coherent" in capsys.readouterr().err and not (root / "no.png").exists()
    assert _main("plot", "--checkpoint", root / "prior", "--scene", 0, "--agent", 99, *small,
                 "--output", root / "no.png") == 2
    assert "--agent 99" in capsys.readouterr().err
    assert _main("plot", "--checkpoint", root / "prior", "--gif", *small, "--output", root / "no.png") == 2
    assert "ending in .gif" in capsys.readouterr().err


def test_plot_bad_scene_index(runs, capsys):
    root, _ = runs
    assert _main("plot", "--checkpoint", root / "prior", "--scene", 999, "--output", root / "x.png") == 2
    assert "scene index 999" in capsys.readouterr().err


def test_rerun_needs_resume_and_resume_keeps_a_finished_run(runs, capsys):
    root, csv = runs
    data = f"data.dataset=csv:{csv}"
    last = root / "vq" / "last.safetensors"
    before = (last.stat().st_mtime_ns, last.read_bytes())
    capsys.readouterr()
    assert _main("train", "vqvae", "--out", root / "vq", "--no-progress", data, *TINY) == 2
    err = capsys.readouterr().err
    assert err.startswith("lrvq: error:") and "--resume" in err and len(err.strip().splitlines()) == 1
    assert _main("train", "vqvae", "--out", root / "vq", "--resume", "--no-progress", data, *TINY) == 0
    assert "already finished 1 epochs; kept" in capsys.readouterr().out
    assert (last.stat().st_mtime_ns, last.read_bytes()) == before


def test_config_errors_exit_2(env, capsys):
    root, csv = env
    out = root / "bad"
    assert _main("train", "vqvae", "--out", out, f"data.dataset=csv:{csv}", "train.nope=1") == 2
    assert "unknown config key 'train.nope'" in capsys.readouterr().err
    assert not out.exists()
    assert _main("train", "prior", "--out", out, f"data.dataset=csv:{csv}", *TINY) == 2
    assert "--vqvae" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        _main("train", "vqvae", "--out", out, "--bogus")
    assert e.value.code == 2


def test_fit_end_to_end_and_resume(env, capsys):
    root, csv = env
    nested = {}
    for item in TINY:
        key, value = item.split("=", 1)
        section, name = key.split(".")
        nested.setdefault(section, {})[name] = yaml.safe_load(value)
    nested["data"] = {"dataset": f"csv:{csv}"}
    nested["prior"].update(samples=6, k=3, select="uniform,kmeans")  # two selections of one draw
    (root / "fit.yaml").write_text(yaml.safe_dump(nested))
    out = root / "fit"
    assert _main("fit", "--config", root / "fit.yaml", "--out", out, "--eval-limit", 2, "--steps", 2, "--no-progress") == 0
    r = json.loads((out / "results.json").read_text())
    assert r["num_scenes"] == 2 and r["k"] == 3 and r["extra"]["params"]["steps"] == 2
    per_agent = json.loads((out / "results_kmeans.json").read_text())  # the second selection
    assert r["extra"]["params"]["select"] == "uniform" and per_agent["extra"]["params"]["select"] == "kmeans"
    assert r["horizons"][max(r["horizons"])]["joint_ade"] is not None  # uniform is scene-coherent
    assert per_agent["horizons"][max(r["horizons"])]["joint_ade"] is None  # per-agent k-means is not
    assert (out / "vqvae" / "best.safetensors").is_file() and (out / "prior" / "best.safetensors").is_file()
    capsys.readouterr()
    stamp = os.stat(out / "prior" / "last.safetensors").st_mtime_ns
    assert _main("fit", "--config", root / "fit.yaml", "--out", out, "--eval-limit", 2, "--steps", 2, "--no-progress") == 0
    text = capsys.readouterr().out
    assert text.count("already finished") == 2
    assert os.stat(out / "prior" / "last.safetensors").st_mtime_ns == stamp
    assert json.loads((out / "results.json").read_text())["horizons"] == r["horizons"]  # seeded


def test_fit_no_test_trains_both_stages_and_writes_no_results(env, capsys):
    root, csv = env
    out = root / "fit-no-test"
    assert _main("fit", "--out", out, f"data.dataset=csv:{csv}", *TINY, "--no-test", "--no-progress") == 0
    assert (out / "vqvae" / "best.safetensors").is_file() and (out / "prior" / "best.safetensors").is_file()
    assert not list(out.glob("results*.json"))
    assert "no test evaluation" in capsys.readouterr().out


REDUCER = ["reducer.samples=8", "reducer.min_samples=4", "reducer.k=3", "reducer.d_model=8", "reducer.heads=2",
           "reducer.mlp_dim=8", "reducer.layers=1", "reducer.epochs=2", "reducer.val_every=1", "train.threads=1"]


def test_train_reducer_then_select_learned(runs, capsys):
    """Stage 3 on the CLI's forecaster: its file evaluates with --select learned (its default) and
    learned-scene beside k-means from one draw; a second run without --resume is refused."""
    root, csv = runs
    out = root / "reducer"
    assert _main("train", "reducer", "--model", root / "prior", "--out", out, "--no-progress", *REDUCER) == 0
    assert "best of 8 guesses" in capsys.readouterr().out
    assert _main("train", "reducer", "--model", root / "prior", "--out", out, "--no-progress", *REDUCER) == 2
    assert "--resume" in capsys.readouterr().err
    # round three: a resume with another number of guesses is refused before any guess is drawn
    chunks = {p: p.read_bytes() for p in (out / "guesses").rglob("*") if p.is_file()}
    assert _main("train", "reducer", "--model", root / "prior", "--out", out, "--resume", "--no-progress",
                 *REDUCER, "reducer.samples=10") == 2
    assert "reducer.samples: 8 -> 10" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in (out / "guesses").rglob("*") if p.is_file()} == chunks
    # and an override the stage would ignore is an error, not dropped
    assert _main("train", "reducer", "--model", root / "prior", "--out", root / "r2", "--no-progress",
                 *REDUCER, "data.dataset=sdd") == 2
    assert "data.dataset=sdd would be ignored" in capsys.readouterr().err and not (root / "r2").exists()
    res = root / "learned_{select}.json"
    assert _main("evaluate", "--checkpoint", out, "--k", 3, "--samples", 8, "--steps", 2, "--limit", 2,
                 "--select", "kmeans,learned,learned-scene", "--output", res, "--no-progress") == 0
    rows = {m: json.loads((root / f"learned_{m}.json").read_text()) for m in ("kmeans", "learned", "learned-scene")}
    h = max(rows["learned"]["horizons"], key=float)
    assert rows["learned"]["horizons"][h]["joint_ade"] is None  # per agent
    assert rows["learned-scene"]["horizons"][h]["joint_ade"] is not None
    assert rows["learned-scene"]["horizons"][h]["collision_rate"] is not None
    assert rows["learned"]["horizons"][h]["ade"] != rows["kmeans"]["horizons"][h]["ade"]
    assert _main("evaluate", "--checkpoint", out, "--k", 3, "--samples", 8, "--steps", 2, "--limit", 2,
                 "--output", root / "default.json", "--no-progress") == 0
    default = json.loads((root / "default.json").read_text())
    assert default["extra"]["params"]["select"] == "learned"  # a reducer file's default
    assert default["horizons"] == rows["learned"]["horizons"]  # the same draw and reduction
    # a forecaster without a reducer says how to get one
    assert _main("evaluate", "--checkpoint", root / "prior", "--k", 3, "--samples", 8, "--steps", 2, "--limit", 1,
                 "--select", "learned", "--no-progress") == 2
    assert "lrvq train reducer" in capsys.readouterr().err


def test_fit_trains_the_reducer_when_the_config_has_one(env, capsys):
    root, csv = env
    out = root / "fit-reducer"
    assert _main("fit", "--out", out, f"data.dataset=csv:{csv}", *TINY, *REDUCER, "prior.samples=8", "prior.k=3",
                 "--eval-limit", 2, "--steps", 2, "--no-progress") == 0
    assert (out / "reducer" / "best.safetensors").is_file()
    first = json.loads((out / "results.json").read_text())
    assert first["extra"]["params"]["select"] == "kmeans"  # the paper's protocol stays the first row
    assert json.loads((out / "results_learned.json").read_text())["extra"]["params"]["select"] == "learned"
    assert (out / "results_learned-scene.json").is_file()
