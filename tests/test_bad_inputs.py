"""Hostile inputs, faults and misuses through the ``lrvq`` command: one row per case.

Each row of ``CASES`` is ``Case(id, argv, code, message, check)``:

- ``argv(w)`` builds the command line from the workspace ``w`` (a tiny trained model, a tracks
  CSV, and a temporary folder where FIFOs, device nodes and symlinks are made: never the
  machine's own files);
- ``code`` is the expected exit status (2: a user error, reported on one line);
- ``message`` is a regular expression the error line (stderr) must match, ``None`` for success;
- ``check(w)`` (optional) asserts what must still be true afterwards, e.g. that nothing was
  written or that a FIFO is still a FIFO.

To add a case, append a row. Cases about one mechanism are also unit-tested beside it
(tests/test_files.py, tests/test_config.py, tests/data/test_cache.py, ...).
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import pytest
import torch

from lrvq import cli
from lrvq.training.checkpoint import read_checkpoint, write_tensors
from tests.synthetic import TINY_OVERRIDES

TINY = TINY_OVERRIDES + ["train.epochs=1", "train.batch_size=16", "prior.epochs=1", "prior.batch_size=16"]
FRAMES = 30


def _tracks(path: Path, offset: float = 0.0, scenes: int = 2, agents: int = 3, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(scenes):
        for a in range(agents):
            xy = rng.normal(size=2) * 3 + np.cumsum(rng.normal(size=(FRAMES, 2)) * 0.3 + 0.2, 0)
            rows += [(f, f"p{a}", x + offset, y + offset, f"s{s}") for f, (x, y) in enumerate(xy)]
    pd.DataFrame(rows, columns=["frame", "agent_id", "x", "y", "scene"]).to_csv(path, index=False, float_format="%.9f")
    return path


def _digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class W:
    """The workspace every case sees (paths are strings ready for argv)."""

    def __init__(self, root: Path):
        self.root = root
        self.csv = _tracks(root / "tracks.csv")
        self.data = f"data.dataset=csv:{self.csv}"
        self.vq = root / "vq"
        self.prior = root / "prior"
        self.tmp = root / "hostile"
        self.tmp.mkdir()
        self.fifo = self.tmp / "pipe.out"
        os.mkfifo(self.fifo)
        self.file = self.tmp / "a_file.txt"
        self.file.write_text("keep me\n")
        self.link = self.tmp / "link.csv"
        self.link.symlink_to(self.file)
        self.folder = self.tmp / "a_folder"
        self.folder.mkdir()
        self.device = None
        if hasattr(os, "mknod") and os.geteuid() == 0:  # a char device (like /dev/null) in tmp only
            self.device = self.tmp / "null"
            os.mknod(self.device, 0o666 | stat.S_IFCHR, os.makedev(1, 3))


@pytest.fixture(scope="module")
def w(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LRVQ_CACHE", str(root / "cache"))
        mp.delenv("LRVQ_DEBUG", raising=False)
        work = W(root)
        data = work.data
        assert _run("train", "vqvae", "--out", work.vq, "--no-progress", data, *TINY) == 0
        assert _run("train", "prior", "--vqvae", work.vq / "best.safetensors", "--out", work.prior,
                    "--no-progress", data, *TINY) == 0
        yield work


def _run(*argv) -> int:
    return cli.main([str(a) for a in argv])


def _is_fifo(p: Path) -> bool:
    return stat.S_ISFIFO(os.lstat(p).st_mode)


def _nan_checkpoint(w: W) -> Path:
    out = w.tmp / "nan.safetensors"
    if not out.exists():
        tensors, meta = read_checkpoint(w.prior / "best.safetensors")
        name = next(k for k, v in tensors.items() if k.startswith("model.denoiser") and v.is_floating_point())
        tensors[name] = tensors[name].clone().fill_(float("nan"))
        write_tensors(out, tensors, meta)
    return out


def _config_file(w: W, name: str, text: str) -> Path:
    path = w.tmp / name
    path.write_text(textwrap.dedent(text))
    return path


def _gappy_tracks(w: W) -> Path:
    """A scene with one good agent, one with a gap, one with too few frames, one ending early."""
    path = w.tmp / "gappy.csv"
    rows = [(f, "good", f * 0.4, 0.0) for f in range(12)]
    rows += [(f, "gap", f * 0.4, 1.0) for f in range(12) if f != 9]
    rows += [(f, "short", f * 0.4, 2.0) for f in range(8, 12)]
    rows += [(f, "early", f * 0.4, 3.0) for f in range(11)]
    pd.DataFrame(rows, columns=["frame", "agent_id", "x", "y"]).to_csv(path, index=False)
    return path


@dataclass
class Case:
    id: str
    argv: Callable[[W], list]
    code: int
    message: str | None
    check: Callable[[W], None] | None = None


P = ["predict", "--checkpoint"]
EVAL_CKPT = ["evaluate", "--no-progress", "--limit", "2", "--samples", "4", "--k", "2", "--checkpoint"]

CASES = [
    # 1. outputs that must not be replaced
    Case("predict-output-fifo", lambda w: [*P, w.prior, "-i", w.csv, "-o", w.fifo], 2, r"FIFO",
         lambda w: _is_fifo(w.fifo) or pytest.fail("FIFO replaced")),
    Case("predict-output-device-node", lambda w: [*P, w.prior, "-i", w.csv, "-o", w.device or "SKIP"], 2,
         r"device node", lambda w: stat.S_ISCHR(os.lstat(w.device).st_mode) or pytest.fail("device replaced")),
    Case("predict-output-is-input", lambda w: [*P, w.prior, "-i", w.csv, "-o", w.csv], 2,
         r"same file as the input"),
    Case("predict-output-symlink-to-input", lambda w: [*P, w.prior, "-i", w.file, "-o", w.link], 2,
         r"same file as the input", lambda w: w.file.read_text() == "keep me\n" or pytest.fail("input changed")),
    Case("evaluate-output-fifo", lambda w: [*EVAL_CKPT, w.prior, "-o", w.fifo], 2, r"FIFO"),
    Case("plot-output-fifo", lambda w: ["plot", "--checkpoint", w.prior, "-o", w.fifo, "--samples", "4", "--k", "2"],
         2, r"FIFO"),
    Case("export-output-fifo", lambda w: ["export", w.prior, w.fifo], 2, r"FIFO"),
    # 7. export onto its own source
    Case("export-in-place", lambda w: ["export", w.prior / "last.safetensors", w.prior / "last.safetensors"], 2,
         r"same file as the input"),
    # 14. outputs checked before any work
    Case("evaluate-output-directory", lambda w: [*EVAL_CKPT, w.prior, "-o", w.folder], 2, r"is a directory"),
    Case("evaluate-output-parent-is-file", lambda w: [*EVAL_CKPT, w.prior, "-o", w.file / "r.json"], 2,
         r"is a file, not a folder"),
    Case("predict-output-parent-is-file", lambda w: [*P, w.prior, "-i", w.csv, "-o", w.file / "f.csv"], 2,
         r"is a file, not a folder"),
    # 8. numeric settings validated when the config is built
    Case("epochs-zero", lambda w: ["train", "vqvae", "--out", w.tmp / "r8a", w.data, *TINY, "train.epochs=0"], 2,
         r"train\.epochs must be >= 1"),
    Case("epochs-negative", lambda w: ["train", "vqvae", "--out", w.tmp / "r8b", w.data, *TINY, "train.epochs=-3"],
         2, r"train\.epochs must be >= 1"),
    Case("epochs-bool", lambda w: ["train", "vqvae", "--out", w.tmp / "r8c", w.data, *TINY, "train.epochs=true"], 2,
         r"train\.epochs expects an integer"),
    Case("batch-size-zero", lambda w: ["train", "vqvae", "--out", w.tmp / "r8d", w.data, *TINY, "train.batch_size=0"],
         2, r"train\.batch_size must be >= 1"),
    Case("lr-text", lambda w: ["train", "vqvae", "--out", w.tmp / "r8e", w.data, *TINY, "train.lr=fast"], 2,
         r"train\.lr expects a number"),
    # 15. settings that used to crash
    Case("val-every-zero", lambda w: ["train", "vqvae", "--out", w.tmp / "r15a", w.data, *TINY, "train.val_every=0"],
         2, r"train\.val_every must be >= 1"),
    Case("threads-zero", lambda w: ["train", "vqvae", "--out", w.tmp / "r15b", w.data, *TINY, "train.threads=0"], 2,
         r"train\.threads must be >= 1"),
    Case("train-device-cuda-without-cuda",
         lambda w: ["train", "vqvae", "--out", w.tmp / "r15c", w.data, *TINY, "train.device=cuda"], 2,
         r"no CUDA device"),
    Case("evaluate-device-cuda-without-cuda", lambda w: [*EVAL_CKPT, w.prior, "--device", "cuda"], 2, r"no CUDA device"),
    Case("prior-on-vqvae-of-another-dataset",
         lambda w: ["train", "prior", "--vqvae", w.vq / "best.safetensors", "--out", w.tmp / "r15d",
                    "data.dataset=ethucy:eth", *TINY], 2, r"trained on csv:.*not on ethucy:eth"),
    Case("resume-changed-architecture",
         lambda w: ["train", "vqvae", "--out", w.vq, "--resume", w.data, *TINY, "model.d_model=32", "model.heads=4"],
         2, r"model\.d_model: 16 -> 32"),
    Case("nan-weights-evaluate", lambda w: [*EVAL_CKPT, _nan_checkpoint(w)], 2, r"NaN or infinite"),
    # 12. config files and overrides
    Case("config-invalid-yaml", lambda w: ["train", "vqvae", "--config", _config_file(w, "bad.yaml", "train: [1,\n"),
                                           w.data], 2, r"bad\.yaml: not valid YAML: line \d+"),
    Case("config-top-level-list", lambda w: ["train", "vqvae", "--config", _config_file(w, "list.yaml", "- 1\n- 2\n"),
                                             w.data], 2, r"list\.yaml: expected a mapping of sections"),
    Case("config-top-level-scalar", lambda w: ["train", "vqvae", "--config", _config_file(w, "s.yaml", "42\n"),
                                               w.data], 2, r"s\.yaml: expected a mapping"),
    Case("config-section-scalar", lambda w: ["train", "vqvae", "--config", _config_file(w, "sec.yaml", "train: 5\n"),
                                             w.data], 2, r"section 'train' must be a mapping"),
    Case("config-is-directory", lambda w: ["train", "vqvae", "--config", w.folder, w.data], 2, r"is a directory"),
    Case("override-invalid-yaml", lambda w: ["train", "vqvae", "--out", w.tmp / "r12", w.data, "train.epochs=[1,"], 2,
         r"override 'train\.epochs=\[1,': the value is not valid YAML"),
    # 2, 3. a run folder never mixes two configs
    Case("resume-changed-dataset",
         lambda w: ["train", "vqvae", "--out", w.vq, "--resume", *TINY, f"data.dataset=csv:{_tracks(w.tmp / 'other.csv')}"],
         2, r"data\.dataset: 'csv:"),
    Case("resume-changed-codebook",
         lambda w: ["train", "vqvae", "--out", w.vq, "--resume", w.data, *TINY, "model.codebook=static"], 2,
         r"cannot be resumed or reused: model\.codebook: 'low_rank' -> 'static'"),
    Case("resume-more-epochs-is-allowed",
         lambda w: ["train", "vqvae", "--out", w.vq, "--resume", "--no-progress", w.data, *TINY, "train.val_every=3"],
         0, None),
    # 9. NaN weights never give blank forecasts
    Case("nan-weights-predict", lambda w: [*P, _nan_checkpoint(w), "-i", w.csv, "-o", w.tmp / "nan.csv"], 2,
         r"NaN or infinite", lambda w: not (w.tmp / "nan.csv").exists() or pytest.fail("output written")),
    # 10. a checkpoint used on another dataset
    Case("checkpoint-on-another-dataset", lambda w: [*EVAL_CKPT, w.prior, "--dataset", "sdd"], 2,
         r"trained on csv:.* \(unit m\), not on sdd \(unit px\).*--allow-other-dataset"),
    # 16. messages that name what the user gave, not internals
    Case("val-fraction-zero", lambda w: ["train", "vqvae", "--out", w.tmp / "r16a", w.data, *TINY,
                                         "data.val_fraction=0"], 2, r"validation split is empty"),
    Case("steps-beyond-psi", lambda w: [*EVAL_CKPT, w.prior, "--steps", "500"], 2, r"steps .*--steps.* \[1, 10\]"),
    Case("input-is-directory", lambda w: [*P, w.prior, "-i", w.folder, "-o", w.tmp / "o16.csv"], 2,
         r"is a directory, expected a CSV file"),
    Case("unknown-config-key", lambda w: ["train", "vqvae", w.data, "train.nope=1"], 2, r"unknown config key 'train\.nope'"),
    Case("log-not-json", lambda w: ["plot", "--log", f"x={_config_file(w, 'log.jsonl', '{oops')}", "-o", w.tmp / "c.png"],
         2, r"log\.jsonl: line 1: not valid JSON"),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_hostile_input(case: Case, w: W, capsys):
    argv = case.argv(w)
    if "SKIP" in argv:
        pytest.skip("needs root to make a device node")
    if "cuda" in case.id and torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    capsys.readouterr()
    code = _run(*argv)
    err = capsys.readouterr().err
    assert code == case.code, err
    if case.message is not None:
        line = err.strip().splitlines()[-1]
        assert line.startswith("lrvq: error: ") and re.search(case.message, line), line
    if case.check is not None:
        case.check(w)


# ----------------------------------------------------------------- cases that need more than one call


def test_symlink_output_is_written_through(w, capsys):
    target = w.tmp / "target.csv"
    target.write_text("old\n")
    link = w.tmp / "out_link.csv"
    link.symlink_to(target)
    assert _run(*P, w.prior, "-i", w.csv, "-o", link, "--samples", "4", "--k", "2", "--no-progress") == 0
    assert link.is_symlink() and target.read_text().startswith("scene,agent_id")


def test_fit_rerun_with_changed_config_is_refused(w, capsys):
    out = w.tmp / "fit"
    common = ["fit", "--out", out, "--no-progress", "--eval-limit", "2", w.data, *TINY, "prior.samples=4", "prior.k=2"]
    assert _run(*common) == 0
    before = _digest(out / "results.json")
    capsys.readouterr()
    assert _run(*common, "model.codebook=static") == 2
    assert "model.codebook: 'low_rank' -> 'static'" in capsys.readouterr().err
    assert _digest(out / "results.json") == before  # the old results were not rewritten


def test_second_writer_of_a_run_folder_is_refused(w, capsys):
    out = w.tmp / "locked"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from lrvq.files import lock_run_folder\n"
         f"with lock_run_folder({str(out)!r}):\n    print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    try:
        assert holder.stdout.readline().strip() == "held"
        assert _run("train", "vqvae", "--out", out, "--no-progress", w.data, *TINY) == 2
        assert "in use by another lrvq process" in capsys.readouterr().err
        assert not (out / "last.safetensors").exists()
    finally:
        holder.kill()
        holder.wait()


def test_large_coordinates_keep_their_precision(w, tmp_path):
    """UTM-like coordinates (5e6 m) and 1e12 are re-centred in float64 before the float32 cast:
    the past the model sees equals that of the same tracks near the origin, and forecasts are
    written back at full precision (not quantised to float32's 0.5 m at 5e6)."""
    from lrvq.data import load_tracks_csv

    near = load_tracks_csv(_tracks(tmp_path / "near.csv"))
    for offset in (5e6, 1e12):
        far = load_tracks_csv(_tracks(tmp_path / f"far{offset:g}.csv", offset))
        err = (far.scenes.scenes.past - near.scenes.scenes.past).abs().max()
        assert err < 1e-3, (offset, float(err))
        assert np.abs(far.meta.origin - offset - near.meta.origin).max() < 1e-3
    out = _run_predict(w, tmp_path / "far5e+06.csv", tmp_path / "far_out.csv",
                       ["--samples", "8", "--k", "4", "--no-progress"])
    x = pd.read_csv(out, dtype={"x": str})["x"].map(float).to_numpy() - 5e6
    assert len(np.unique(np.round(x % 0.5, 4))) > 10  # not on a 0.5 m grid
    assert np.abs(x).max() < 100  # near the tracks, not collapsed elsewhere


def test_coordinates_too_large_for_float64_are_refused(w, tmp_path, capsys):
    path = _tracks(tmp_path / "huge.csv", 1e17)
    assert _run(*P, w.prior, "-i", path, "-o", tmp_path / "o.csv") == 2
    assert re.search(r"huge\.csv: line \d+, column 'x': coordinate .* too large", capsys.readouterr().err)


def _run_predict(w, csv, out, extra) -> Path:
    assert _run(*P, w.prior, "-i", csv, "-o", out, *extra) == 0
    return out


def test_predict_names_the_agents_it_skips(w, tmp_path, capsys):
    with pytest.warns(UserWarning) as caught:
        assert _run(*P, w.prior, "-i", _gappy_tracks(w), "-o", tmp_path / "g.csv", "--samples", "4", "--k", "2",
                    "--no-progress", "--frame-step", "1") == 0
    text = " ".join(str(c.message) for c in caught)
    assert "3 agent(s) got no forecast" in text
    assert re.search(r"'gap'.*not consecutive", text) and re.search(r"'short'.*only 4 frame", text)
    assert re.search(r"'early'.*ends at frame 10", text)
    assert "3 agent(s) skipped" in capsys.readouterr().out
    assert set(pd.read_csv(tmp_path / "g.csv")["agent_id"]) == {"good"}


def test_frames_beyond_2_to_53_are_not_called_duplicates(w, tmp_path, capsys):
    path = tmp_path / "big_frames.csv"
    rows = [(2**62 + f, "a", f * 0.4, 0.0) for f in range(10)]
    pd.DataFrame(rows, columns=["frame", "agent_id", "x", "y"]).to_csv(path, index=False)
    assert _run(*P, w.prior, "-i", path, "-o", tmp_path / "o.csv") == 2
    err = capsys.readouterr().err
    assert "too large" in err and "duplicate" not in err


def test_plot_without_suffix_prints_the_png_it_wrote(w, tmp_path, capsys):
    out = tmp_path / "scene"
    assert _run("plot", "--checkpoint", w.prior, "-o", out, "--samples", "4", "--k", "2") == 0
    printed = capsys.readouterr().out.strip().split(" -> ")[-1]
    assert printed.endswith("scene.png") and Path(printed).is_file()


def test_a_key_error_is_a_bug_not_a_user_error(monkeypatch):
    def broken(args):
        raise KeyError("internal")

    parser = cli.build_parser()
    args = parser.parse_args(["data", "info", "sdd"])
    monkeypatch.setattr(cli, "build_parser", lambda: _Fixed(parser, args, broken))
    with pytest.raises(KeyError):
        cli.main(["data", "info", "sdd"])


class _Fixed:
    def __init__(self, parser, args, func):
        self.parser, self.args = parser, args
        args.func = func

    def parse_known_args(self, argv):
        return self.args, []


# ----------------------------------------------------------------- 17. forecasts belong to scenes


def test_csv_row_order_does_not_change_forecasts(w, tmp_path):
    common = ["--samples", "8", "--k", "3", "--seed", "5", "--no-progress", "--all-windows"]
    rows = pd.read_csv(w.csv)
    shuffled = tmp_path / "shuffled.csv"
    rows.sample(frac=1.0, random_state=0).to_csv(shuffled, index=False)
    a = pd.read_csv(_run_predict(w, w.csv, tmp_path / "a.csv", common))
    b = pd.read_csv(_run_predict(w, shuffled, tmp_path / "b.csv", common))
    key = ["scene", "agent_id", "obs_end_frame", "sample", "step"]
    a, b = a.sort_values(key).reset_index(drop=True), b.sort_values(key).reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b)


def test_batch_size_and_neighbours_do_not_change_a_scenes_forecasts(w):
    """One generator per scene (lrvq.rng): batch size 1 or 7, or only some of the scenes, give a
    scene the same forecasts; only the seed changes them."""
    import lrvq
    from lrvq.data import load_dataset

    forecaster = lrvq.load(str(w.prior / "best.safetensors"))
    scenes = load_dataset(f"csv:{w.csv}", "test")
    one = forecaster.predict(scenes, k=3, samples=8, seed=2, batch_size=1).positions
    many = forecaster.predict(scenes, k=3, samples=8, seed=2, batch_size=7).positions
    some = forecaster.predict(scenes.subset(np.arange(3, 9)), k=3, samples=8, seed=2).positions
    real = ~np.isnan(one)
    # the same draws; the floats may differ in the last bits (batched products round differently)
    np.testing.assert_allclose(one[real], many[real], atol=1e-4, rtol=0)
    np.testing.assert_allclose(one[3:9][real[3:9]], some[real[3:9]], atol=1e-4, rtol=0)
    other_seed = forecaster.predict(scenes, k=3, samples=8, seed=3, batch_size=7).positions
    assert np.abs(one[real] - other_seed[real]).max() > 0.1


def test_python_api_keeps_the_precision_of_large_coordinates(w):
    """Forecaster.predict on arrays re-centres in float64 too (issue 9, item 4)."""
    import lrvq
    from lrvq.data import load_tracks_csv

    forecaster = lrvq.load(str(w.prior / "best.safetensors"))
    tracks = load_tracks_csv(w.csv)
    rel = tracks.scenes.scenes.past.double().numpy()
    origin = tracks.meta.origin[:, None, None, :]
    near = forecaster.predict(rel + origin, mask=tracks.scenes.scenes.agent_mask.numpy(), k=2, samples=4, seed=1)
    far = forecaster.predict(rel + origin + 5e6, mask=tracks.scenes.scenes.agent_mask.numpy(), k=2, samples=4, seed=1)
    real = near.mask
    assert np.abs(far.positions[real] - 5e6 - near.positions[real]).max() < 1e-3
