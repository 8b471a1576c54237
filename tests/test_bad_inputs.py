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

import errno
import hashlib
import json
import os
import re
import shutil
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


def _copy(w: W, source: Path, name: str) -> Path:
    """A copy of ``source`` (a file or a folder) in the workspace, made once, for cases that
    must not risk the shared model."""
    target = w.tmp / name
    if not target.exists():
        (shutil.copytree if Path(source).is_dir() else shutil.copy)(source, target)
    return target


def _only_best(w: W, source: Path, name: str) -> Path:
    """A folder holding only ``source``'s best.safetensors (a stage-1 file kept beside a run)."""
    folder = w.tmp / name
    if not folder.exists():
        folder.mkdir()
        shutil.copy(source / "best.safetensors", folder / "best.safetensors")
    return folder


def _crafted(w: W, name: str, change: Callable[[dict, dict], object]) -> Path:
    """The prior checkpoint with its tensors and metadata changed by ``change(tensors, meta)``;
    a string it returns is written as the metadata text itself."""
    from safetensors.torch import save_file

    out = w.tmp / f"{name}.safetensors"
    if not out.exists():
        tensors, meta = read_checkpoint(w.prior / "best.safetensors")
        text = change(tensors, meta)
        save_file(tensors, str(out), metadata={"lrvq": text if isinstance(text, str) else json.dumps(meta)})
    return out


def _set(meta: dict, dotted: str, value) -> None:
    *parents, key = dotted.split(".")
    for p in parents:
        meta = meta[p]
    meta[key] = value


def _int32_weight(tensors: dict, meta: dict) -> None:
    name = next(k for k, v in tensors.items() if k.startswith("model.denoiser") and v.is_floating_point())
    tensors[name] = tensors[name].to(torch.int32)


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
         r"would replace .*, a file this command reads"),
    Case("predict-output-symlink-to-input", lambda w: [*P, w.prior, "-i", w.file, "-o", w.link], 2,
         r"would replace .*, a file this command reads", lambda w: w.file.read_text() == "keep me\n" or pytest.fail("input changed")),
    Case("evaluate-output-fifo", lambda w: [*EVAL_CKPT, w.prior, "-o", w.fifo], 2, r"FIFO"),
    Case("plot-output-fifo", lambda w: ["plot", "--checkpoint", w.prior, "-o", w.fifo, "--samples", "4", "--k", "2"],
         2, r"FIFO"),
    Case("export-output-fifo", lambda w: ["export", w.prior, w.fifo], 2, r"FIFO"),
    # 7. export onto its own source
    Case("export-in-place", lambda w: ["export", w.prior / "last.safetensors", w.prior / "last.safetensors"], 2,
         r"would replace .*, a file this command reads"),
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
    Case("resume-with-another-validation-interval-needs-force",
         lambda w: ["train", "vqvae", "--out", w.vq, "--resume", "--no-progress", w.data, *TINY, "train.val_every=3"],
         2, r"resumed with other settings than it was started with: train\.val_every: 1 -> 3\. Pass --force"),
    Case("resume-with-force-may-change-the-validation-interval",
         lambda w: ["train", "vqvae", "--out", w.vq, "--resume", "--force", "--no-progress", w.data, *TINY,
                    "train.val_every=3"], 0, None),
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
    # ---- issue 47. D: no command writes over a file it reads
    Case("evaluate-output-is-its-checkpoint",
         lambda w: [*EVAL_CKPT, _copy(w, w.prior / "best.safetensors", "d1.safetensors"), "-o", w.tmp / "d1.safetensors"],
         2, r"would replace .*, a file this command reads"),
    Case("predict-output-is-its-checkpoint",
         lambda w: [*P, _copy(w, w.prior / "best.safetensors", "d1p.safetensors"), "-i", w.csv, "-o", w.tmp / "d1p.safetensors"],
         2, r"would replace .*, a file this command reads"),
    Case("evaluate-output-is-its-dataset-csv",
         lambda w: [*EVAL_CKPT, w.prior, "--dataset", f"csv:{_copy(w, w.csv, 'd1.csv')}", "--allow-other-dataset",
                    "-o", w.tmp / "d1.csv"], 2, r"would replace .*, a file this command reads"),
    Case("evaluate-output-is-its-progress-file",
         lambda w: [*EVAL_CKPT, w.prior, "-o", w.tmp / "d2.json", "--progress-file", w.tmp / "d2.json"], 2,
         r"would replace .*d2\.json, a file this command reads", lambda w: not (w.tmp / "d2.json").exists() or pytest.fail("written")),
    Case("train-prior-out-holds-its-vqvae",
         lambda w: ["train", "prior", "--vqvae", _only_best(w, w.vq, "d3") / "best.safetensors", "--out", w.tmp / "d3",
                    "--no-progress", w.data, *TINY], 2, r"run file .*best\.safetensors would replace .*, a file this command reads",
         lambda w: read_checkpoint(w.tmp / "d3" / "best.safetensors")[1]["stage"] == "vqvae" or pytest.fail("replaced")),
    Case("train-vqvae-out-holds-its-init",
         lambda w: ["train", "vqvae", "--init", _only_best(w, w.vq, "d3b") / "best.safetensors", "--out", w.tmp / "d3b",
                    "--no-progress", w.data, *TINY], 2, r"run file .*best\.safetensors would replace .*, a file this command reads"),
    Case("export-onto-its-runs-resume-state",
         lambda w: ["export", _copy(w, w.prior, "d4"), w.tmp / "d4" / "last.safetensors"], 2,
         r"would replace .*d4/last\.safetensors, a file this command reads",
         lambda w: "optimizer" in read_checkpoint(w.tmp / "d4" / "last.safetensors")[1] or pytest.fail("replaced")),
    # ---- S: settings that gave silently wrong results
    Case("lr-infinite", lambda w: ["train", "vqvae", "--out", w.tmp / "s4a", w.data, *TINY, "train.lr=inf"], 2,
         r"train\.lr expects a finite number"),
    Case("lr-absurd", lambda w: ["train", "vqvae", "--out", w.tmp / "s4b", w.data, *TINY, "prior.lr=1e308"], 2,
         r"prior\.lr must be in \(0, 1\]"),
    Case("sample-steps-above-steps", lambda w: ["train", "vqvae", "--out", w.tmp / "s4c", w.data, *TINY,
                                                "prior.sample_steps=50"], 2,
         r"prior\.sample_steps \(50\) must be <= prior\.steps \(10\)"),
    Case("config-duplicate-section",
         lambda w: ["train", "vqvae", "--config", _config_file(w, "dup.yaml", "train:\n  epochs: 1\ntrain:\n  epochs: 9\n"),
                    w.data], 2, r"dup\.yaml: not valid YAML: line 3, column 1: duplicate key 'train'"),
    Case("checkpoint-int32-weight", lambda w: [*EVAL_CKPT, _crafted(w, "int32", _int32_weight)], 2,
         r"weight denoiser\..* is stored as torch\.int32, the model needs torch\.float32"),
    Case("checkpoint-extra-tensor",
         lambda w: [*EVAL_CKPT, _crafted(w, "extra", lambda t, m: t.update(bias=torch.ones(3)))], 2,
         r"unknown tensor 'bias'"),
    Case("resume-a-missing-run", lambda w: ["train", "vqvae", "--out", w.tmp / "nowhere", "--resume", w.data, *TINY], 2,
         r"--resume: .*nowhere holds no run to continue",
         lambda w: not (w.tmp / "nowhere").exists() or pytest.fail("a new run was started")),
    # ---- R, T: crafted checkpoint metadata is a clear error, with no large allocation
    Case("metadata-claims-a-huge-model",
         lambda w: [*EVAL_CKPT, _crafted(w, "huge", lambda t, m: (_set(m, "config.model.d_model", 4096),
                                                                   _set(m, "config.model.mlp_dim", 1000000)))], 2,
         r"its config: config key model\.mlp_dim must be >= 1 and <= 4096, got 1000000"),
    Case("metadata-claims-a-huge-codebook",
         lambda w: [*EVAL_CKPT, _crafted(w, "huge_c", lambda t, m: _set(m, "config.model.codebook_size", 10**12))], 2,
         r"config key model\.codebook_size must be >= 2 and <= 65536"),
    Case("metadata-without-config", lambda w: [*EVAL_CKPT, _crafted(w, "noconfig", lambda t, m: m.pop("config"))], 2,
         r"its metadata has no config"),
    Case("metadata-negative-past-len",
         lambda w: [*EVAL_CKPT, _crafted(w, "negpast", lambda t, m: _set(m, "info.past_len", -3))], 2,
         r"its metadata's info: past_len must be a positive integer, got -3"),
    Case("metadata-info-is-a-string", lambda w: [*EVAL_CKPT, _crafted(w, "infostr", lambda t, m: _set(m, "info", "abc"))],
         2, r"its metadata's info must be a mapping"),
    Case("metadata-nested-100000-deep",
         lambda w: [*EVAL_CKPT, _crafted(w, "deep", lambda t, m: "[" * 100000 + "]" * 100000)], 2,
         r"nested too deeply"),
    Case("prior-steps-huge", lambda w: ["train", "vqvae", "--out", w.tmp / "r1s", w.data, *TINY, "prior.steps=1000000000"],
         2, r"prior\.steps must be in \[1, 10000\]"),
    # ---- U: names, units and messages
    Case("checkpoint-empty-folder", lambda w: [*P, w.folder, "-i", w.csv, "-o", w.tmp / "u4.csv"], 2,
         r"a_folder is a folder without best\.safetensors.*not the name of a shipped model"),
    Case("checkpoint-run-folder-without-best",
         lambda w: [*P, _run_folder_without_best(w), "-i", w.csv, "-o", w.tmp / "u4b.csv"], 2,
         r"is a folder without best\.safetensors \(not a finished run folder\)"),
    Case("progress-file-not-lrvqs",
         lambda w: [*EVAL_CKPT, w.prior, "--progress-file", _pickle_file(w)], 2,
         r"not an lrvq evaluation progress file", lambda w: None),
    Case("own-metre-tracks-on-a-metre-model",
         lambda w: ["evaluate", "--no-progress", "--limit", "1", "--samples", "4", "--k", "2", "--checkpoint",
                    "ethucy-eth", "--dataset", f"csv:{w.csv}"], 0, None),
]


def _run_folder_without_best(w: W) -> Path:
    folder = w.tmp / "u4_run"
    if not folder.exists():
        folder.mkdir()
        shutil.copy(w.prior / "last.safetensors", folder / "last.safetensors")
    return folder


def _pickle_file(w: W) -> Path:
    """A torch file that weights_only loading refuses (a class outside its allow-list)."""
    import pathlib

    path = w.tmp / "foreign_progress.pt"
    if not path.exists():
        torch.save({"format": pathlib.PurePosixPath("x")}, path)
    return path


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
        assert "weights_only" not in err and "Traceback" not in err, err  # no advice to unpickle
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
    """U1: the warning is plain ``lrvq: warning:`` text (no torch frame) naming every agent."""
    capsys.readouterr()
    assert _run(*P, w.prior, "-i", _gappy_tracks(w), "-o", tmp_path / "g.csv", "--samples", "4", "--k", "2",
                "--no-progress", "--frame-step", "1") == 0
    out, text = capsys.readouterr()
    assert text.startswith("lrvq: warning: ") and "_contextlib" not in text and "return func" not in text
    assert "3 agent(s) got no forecast" in text
    assert re.search(r"'gap'.*not consecutive", text) and re.search(r"'short'.*only 4 frame", text)
    assert re.search(r"'early'.*ends at frame 10", text)
    assert "3 agent(s) skipped" in out
    assert set(pd.read_csv(tmp_path / "g.csv")["agent_id"]) == {"good"}


def test_predict_names_every_skipped_agent(w, tmp_path, capsys):
    """U1: not the first five and "N more": all of them."""
    rows = [(f, "good", f * 0.4, 0.0) for f in range(12)]
    rows += [(f, f"short{i}", f * 0.4, 1.0 + i) for i in range(9) for f in range(8, 12)]
    path = tmp_path / "many_short.csv"
    pd.DataFrame(rows, columns=["frame", "agent_id", "x", "y"]).to_csv(path, index=False)
    capsys.readouterr()
    assert _run(*P, w.prior, "-i", path, "-o", tmp_path / "o.csv", "--samples", "4", "--k", "2", "--no-progress") == 0
    err = capsys.readouterr().err
    assert all(f"'short{i}'" in err for i in range(9)) and "more" not in err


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


# ----------------------------------------------------------------- issue 47: the API guards like the CLI


@pytest.fixture(scope="module")
def forecaster(w):
    import lrvq

    return lrvq.load(str(w.prior / "best.safetensors"))


def _pasts(n_scenes=1, agents=3, seed=0):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(size=(n_scenes, agents, 8, 2)) * 0.3, axis=2)


def test_predict_refuses_nan_in_a_real_agents_past_without_a_mask(forecaster):
    """S1: one NaN (or inf) in a real agent's past is an error, not a padding slot."""
    for bad in (np.nan, np.inf):
        past = _pasts()
        past[0, 1, 3, 0] = bad
        with pytest.raises(ValueError, match=r"scene 0, agent 1: past has NaN or infinite values"):
            forecaster.predict(past, k=2, samples=4)
    past = _pasts()
    past[0, 2] = np.nan  # an all-NaN past is padding
    f = forecaster.predict(past, k=2, samples=4)
    assert f.mask.tolist() == [[True, True, False]] and np.isfinite(f.positions[0, :2]).all()


@pytest.mark.parametrize("kwargs, message", [
    ({"batch_size": -1}, r"batch_size must be a positive integer, got -1"),
    ({"batch_size": 0}, r"batch_size must be a positive integer, got 0"),
    ({"seed": 1.5}, r"seed must be an integer >= 0, got 1\.5"),
    ({"steps": 1.5}, r"steps must be a positive integer, got 1\.5"),
    ({"k": True}, r"k must be a positive integer, got True"),
    ({"samples": 0}, r"samples must be a positive integer, got 0"),
])
def test_predict_checks_its_arguments(forecaster, kwargs, message):
    """S2: the API refuses what the CLI refuses, instead of NaN forecasts or a truncated seed."""
    with pytest.raises(ValueError, match=message):
        forecaster.predict(_pasts(), **{"k": 2, "samples": 4, **kwargs})


def test_evaluate_checks_its_arguments(w, forecaster):
    import lrvq
    from lrvq.data import load_dataset

    scenes = load_dataset(f"csv:{w.csv}", "test").subset(range(2))
    with pytest.raises(ValueError, match=r"batch_size must be a positive integer, got -1"):
        lrvq.evaluate(forecaster, scenes, k=2, samples=4, batch_size=-1)
    with pytest.raises(ValueError, match=r"batch_size must be a positive integer, got 0"):
        lrvq.evaluate("cv", scenes, batch_size=0)


def test_cli_and_api_refuse_with_the_same_words(w, forecaster, capsys):
    """The CLI's option types are the API's checks: the same message after argparse's prefix."""
    with pytest.raises(SystemExit):
        _run(*EVAL_CKPT, w.prior, "--batch-size", "0")
    cli_message = capsys.readouterr().err.split("--batch-size: ", 1)[1].split(" (see")[0]
    with pytest.raises(ValueError) as api:
        forecaster.predict(_pasts(), k=2, samples=4, batch_size=0)
    assert str(api.value) == f"batch_size {cli_message}"


def test_predict_on_no_agents_is_a_clear_error(forecaster):
    """T5: shape (1, 0, 8, 2)."""
    with pytest.raises(ValueError, match=r"shape \(1, 0, 8, 2\) hold no agent"):
        forecaster.predict(np.zeros((1, 0, 8, 2)), k=2, samples=4)


def test_a_billion_samples_are_refused_before_any_allocation(forecaster, monkeypatch):
    """R3: the number of guesses is bounded, and the memory estimate refuses at once within the
    bound, naming the limit and how to change it."""
    with pytest.raises(ValueError, match=r"samples must be a positive integer of at most 10000, got 1000000000"):
        forecaster.predict(_pasts(), k=2, samples=10**9)  # before the fix: an allocator traceback
    monkeypatch.setenv("LRVQ_MEMORY_LIMIT_GB", "0.001")
    with pytest.raises(ValueError, match=r"above the memory limit of 0.001 GB.*LRVQ_MEMORY_LIMIT_GB"):
        forecaster.predict(_pasts(), k=2, samples=10**4)


def test_ten_thousand_agents_in_one_frame_are_refused_up_front(w, tmp_path, capsys, monkeypatch):
    """R2: a CSV scene of 10,000 agents is refused after reading it (well under a minute), not
    after minutes of sampling and a 38 GB allocation; a raised limit lets the estimate pass."""
    n = 10000
    frames, agents = np.repeat(np.arange(8), n), np.tile(np.arange(n), 8)
    path = tmp_path / "crowd.csv"
    pd.DataFrame({"frame": frames, "agent_id": agents, "x": agents + frames * 0.4, "y": agents * 0.5}).to_csv(path, index=False)
    assert _run(*P, w.prior, "-i", path, "-o", tmp_path / "o.csv", "--no-progress") == 2  # before: 38 GB, a traceback
    err = capsys.readouterr().err
    assert re.search(r"a scene of 10000 agents with 200 samples .* above the memory limit of 8 GB", err)
    assert not (tmp_path / "o.csv").exists()
    monkeypatch.setenv("LRVQ_MEMORY_LIMIT_GB", "abc")
    assert _run(*P, w.prior, "-i", path, "-o", tmp_path / "o.csv", "--no-progress") == 2
    assert "LRVQ_MEMORY_LIMIT_GB='abc' must be a positive number of GB" in capsys.readouterr().err


def test_a_crafted_huge_model_is_refused_quickly(w):
    """R1: metadata claiming d_model=4096, mlp_dim=1e6 in a small file: refused by the config's
    bounds, and within them (mlp_dim=4096) by shape on the meta device, without building the model."""
    import lrvq

    path = _crafted(w, "huge", lambda t, m: (_set(m, "config.model.d_model", 4096),
                                             _set(m, "config.model.mlp_dim", 1000000)))
    assert path.stat().st_size < 2e6
    with pytest.raises(ValueError, match=r"config key model\.mlp_dim must be >= 1 and <= 4096"):
        lrvq.load(str(path))  # before, ~23 GB and the OOM killer
    path = _crafted(w, "wide", lambda t, m: (_set(m, "config.model.d_model", 4096), _set(m, "config.model.mlp_dim", 4096)))
    with pytest.raises(ValueError, match=r"do not fit the model built from the config"):
        lrvq.load(str(path))  # checked on the meta device


def test_shipped_names_stay_in_the_weights_folder(w, tmp_path, monkeypatch):
    """U4: a name that is not a shipped model never resolves to a file outside the weights folder."""
    import lrvq
    from lrvq.resources import weights_dir

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copy(w.prior / "best.safetensors", elsewhere / "x.safetensors")
    escape = os.path.relpath(elsewhere / "x", weights_dir())  # "../../.../elsewhere/x"
    monkeypatch.chdir(w.root)
    with pytest.raises(FileNotFoundError, match=r"not the name of a shipped model"):
        lrvq.load(escape)


def test_a_local_file_shadowing_a_shipped_name_is_warned_about(w, tmp_path, monkeypatch):
    import lrvq

    shutil.copy(w.prior / "best.safetensors", tmp_path / "sdd")
    monkeypatch.chdir(tmp_path)
    with pytest.warns(UserWarning, match=r"'sdd' names the local file sdd, which shadows the shipped model 'sdd'"):
        f = lrvq.load("sdd")
    assert f.unit == "m"  # the local one was used


def test_the_pixel_sdd_model_warns_on_a_metre_csv(w, tmp_path, capsys):
    """U7: predict reads CSVs as metres; the pixel model says so instead of forecasting silently."""
    assert _run(*P, "sdd", "-i", w.csv, "-o", tmp_path / "px.csv", "--samples", "4", "--k", "2", "--no-progress") == 0
    assert re.search(r"lrvq: warning: .*the tracks are read as 'm' \(--unit\), but this model forecasts 'px'",
                     capsys.readouterr().err)


def test_the_readme_predict_example_runs_without_a_warning(tmp_path, capsys):
    """The bundled example is SDD pixels: read with --unit px, the pixel model forecasts it silently."""
    assert _run("predict", "--checkpoint", "sdd", "--input", "example:sdd_nexus_3", "--unit", "px", "--select", "kmeans", "-o",
                tmp_path / "f.csv", "--samples", "4", "--k", "2", "--steps", "2", "--no-progress") == 0
    assert "warning" not in capsys.readouterr().err and (tmp_path / "f.csv").stat().st_size > 0


def test_own_metre_tracks_are_accepted_by_a_metre_model_in_the_api(w):
    """U5: docs/API.md's rule, in the API as in the CLI: one's own tracks in the model's unit."""
    import lrvq
    from lrvq.data import load_dataset

    scenes = load_dataset(f"csv:{w.csv}", "test").subset(range(1))
    r = lrvq.evaluate(lrvq.load("ethucy-eth"), scenes, k=2, samples=4)
    assert r.unit == "m" and r.num_scenes == 1
    with pytest.raises(ValueError, match=r"trained on sdd \(unit px\), not on csv:.*\(unit m\)"):
        lrvq.evaluate(lrvq.load("sdd"), scenes, k=2, samples=4)


# ----------------------------------------------------------------- issue 47: writers that fail cleanly


def _no_space(monkeypatch):
    """A full disk: the flush of every output's temporary file fails with ENOSPC."""
    def fsync(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", fsync)


FULL_DISK = {
    "predict": lambda w, d: [*P, w.prior, "-i", w.csv, "-o", d / "o.csv", "--samples", "4", "--k", "2", "--no-progress"],
    "export": lambda w, d: ["export", w.prior, d / "e.safetensors"],
    "evaluate-output": lambda w, d: [*EVAL_CKPT, w.prior, "-o", d / "r.json"],
    "evaluate-progress-file": lambda w, d: [*EVAL_CKPT, w.prior, "--progress-file", d / "p.pt"],
    "train": lambda w, d: ["train", "vqvae", "--out", d / "run", "--no-progress", w.data, *TINY],
}


@pytest.mark.parametrize("command", FULL_DISK)
def test_a_full_disk_is_one_error_line_and_leaves_no_temporary_file(w, tmp_path, monkeypatch, capsys, command):
    """T1: errno 28 while writing: one ``lrvq: error:`` line naming the file, nothing left behind."""
    argv = FULL_DISK[command](w, tmp_path)
    capsys.readouterr()
    _no_space(monkeypatch)
    assert _run(*argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert re.search(r"^lrvq: error: output .*: cannot write it \(No space left on device\)", err.splitlines()[-1])
    assert not [p for p in tmp_path.rglob("*.tmp")]


@pytest.mark.parametrize("command", ["train", "fit"])
def test_a_read_only_output_folder_is_one_error_line(w, tmp_path, monkeypatch, capsys, command):
    """T2: a read-only file system (simulated: root ignores permissions) under --out."""
    ro = tmp_path / "ro"
    ro.mkdir()
    real_mkdir = os.mkdir

    def mkdir(path, *args, **kwargs):
        if str(path).startswith(str(ro)):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_mkdir(path, *args, **kwargs)

    monkeypatch.setattr(os, "mkdir", mkdir)
    argv = (["train", "vqvae"] if command == "train" else ["fit", "--no-test"]) + ["--out", ro / "run", "--no-progress",
                                                                                  w.data, *TINY]
    capsys.readouterr()
    assert _run(*argv) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert re.search(r"^lrvq: error: run folder .*ro/run.*: cannot write there \(Read-only file system\)", line), line


def test_sigterm_removes_the_temporary_file_and_says_terminated(w, tmp_path):
    """U6: SIGTERM mid-write (the forecasts are in the temporary file, not yet moved into place)."""
    out = tmp_path / "out" / "f.csv"
    script = textwrap.dedent(f"""
        import os, signal, sys
        import pandas as pd
        to_csv = pd.DataFrame.to_csv
        def to_csv_then_term(self, path, *a, **k):
            to_csv(self, path, *a, **k)
            os.kill(os.getpid(), signal.SIGTERM)
        pd.DataFrame.to_csv = to_csv_then_term
        from lrvq import cli
        sys.exit(cli.main(["predict", "--checkpoint", {str(w.prior)!r}, "-i", {str(w.csv)!r}, "-o", {str(out)!r},
                           "--samples", "4", "--k", "2", "--no-progress"]))
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "OMP_NUM_THREADS": "1"})
    assert run.returncode == 143 and run.stderr.strip().endswith("lrvq: terminated"), run.stderr
    assert out.parent.is_dir() and not list(out.parent.iterdir())  # neither the output nor a .tmp


def test_every_output_gets_the_mode_of_a_new_file(w, tmp_path):
    """U7: safetensors outputs were 0600, CSV/JSON 0644."""
    old = os.umask(0o022)
    try:
        assert _run(*P, w.prior, "-i", w.csv, "-o", tmp_path / "f.csv", "--samples", "4", "--k", "2", "--no-progress") == 0
        assert _run("export", w.prior, tmp_path / "e.safetensors") == 0
        assert _run(*EVAL_CKPT, w.prior, "-o", tmp_path / "r.json") == 0
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir() if p.is_file()}
    assert modes == {"f.csv": 0o644, "e.safetensors": 0o644, "r.json": 0o644}


# ----------------------------------------------------------------- issue 47: runs know their data


def test_resume_refuses_a_csv_whose_content_changed(w, tmp_path, capsys):
    """S3: the same csv: spec, other rows: the run's fingerprint of its fit and val data differs."""
    csv = _tracks(tmp_path / "t.csv", scenes=2)
    data = f"data.dataset=csv:{csv}"
    assert _run("train", "vqvae", "--out", tmp_path / "run", "--no-progress", data, *TINY) == 0
    _tracks(csv, scenes=5, seed=1)
    capsys.readouterr()
    assert _run("train", "vqvae", "--out", tmp_path / "run", "--resume", "--no-progress", data, *TINY,
                "train.epochs=2") == 2
    assert re.search(r"another config or data.*the fit data: \d+ scenes \(digest \w+\) -> \d+ scenes", capsys.readouterr().err)


def test_resume_of_a_checkpoint_without_fingerprint_is_allowed(w, tmp_path):
    """Checkpoints written before fingerprints were recorded resume as before."""
    run = _copy(w, w.vq, "no_fingerprint")
    tensors, meta = read_checkpoint(run / "last.safetensors")
    meta.pop("data_fingerprint", None)
    write_tensors(run / "last.safetensors", tensors, meta)
    assert _run("train", "vqvae", "--out", run, "--resume", "--force", "--no-progress", w.data, *TINY, "train.epochs=2") == 0
    assert "data_fingerprint" in read_checkpoint(run / "last.safetensors")[1]


def test_a_diverged_training_stops_with_an_error(w, tmp_path):
    """S4: a NaN loss stops the run with a message, instead of exit 0 and a best checkpoint never written."""
    from lrvq.data import load_dataset
    from lrvq.training.loop import train
    from lrvq.training.vqvae_stage import VQVAEStage
    from tests.synthetic import tiny_config

    class Diverging(VQVAEStage):
        def train_loss(self, model, batch, progress):
            loss, logs = super().train_loss(model, batch, progress)
            return loss * float("nan"), {**logs, "loss": float("nan")}

    cfg = tiny_config(f"data.dataset=csv:{w.csv}", "train.epochs=1")
    fit, val = (load_dataset(f"csv:{w.csv}", split) for split in ("fit", "val"))
    stage = Diverging(cfg, fit.info)
    with pytest.raises(ValueError, match=r"the training loss became nan at epoch 1, step 1 .* lower the learning rate"):
        train(stage, stage.settings(), fit, val, tmp_path / "run", progress_bar=False)


def test_library_warnings_name_the_callers_line(w, forecaster, tmp_path):
    """U1 in Python: forecast_csv's warning points at the caller, not at torch's _contextlib."""
    from lrvq.evaluation.predict import forecast_csv

    with pytest.warns(UserWarning, match="got no forecast") as caught:
        forecast_csv(forecaster.model, _gappy_tracks(w), tmp_path / "g.csv", k=2, num_samples=4, frame_step=1,
                     progress=False)
    assert [Path(c.filename).name for c in caught] == ["test_bad_inputs.py"]


def test_a_run_without_a_finite_validation_score_says_so(w, tmp_path):
    """S4: a NaN validation score never becomes "best": the run ends with an error, not a
    best.safetensors it announces and never wrote."""
    from lrvq.data import load_dataset
    from lrvq.training.loop import train
    from lrvq.training.vqvae_stage import VQVAEStage
    from tests.synthetic import tiny_config

    class NanValidation(VQVAEStage):
        def validate(self, model, val_set, progress):
            return {**super().validate(model, val_set, progress), "recon_ade": float("nan")}

    cfg = tiny_config(f"data.dataset=csv:{w.csv}", "train.epochs=1")
    fit, val = (load_dataset(f"csv:{w.csv}", split) for split in ("fit", "val"))
    stage = NanValidation(cfg, fit.info)
    with pytest.raises(ValueError, match=r"no validation score was finite .* no best checkpoint was written"):
        train(stage, stage.settings(), fit, val, tmp_path / "run", progress_bar=False)
    assert not (tmp_path / "run" / "best.safetensors").exists()
