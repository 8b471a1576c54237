import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import lrvq.data
from lrvq import cli
from lrvq.data.batch import DatasetInfo, SceneSet, pack_scenes
from lrvq.data.paths import DataError

INFO = DatasetInfo("toy", 0.4, "px", 8, 12, (4.8,))


def _fake_loader(calls):
    """Stand-in for lrvq.data.load_dataset: small synthetic splits, recording what was asked."""

    def load_dataset(spec, split, data_dir=None, val_fraction=0.1, split_seed=0, **_):
        calls.append(split)
        if spec == "missing":
            raise DataError("data file /nowhere/x.csv not found")
        rng = np.random.default_rng({"fit": 0, "train": 0, "val": 1, "test": 2}[split])
        traj = [np.cumsum(rng.normal(0, 1, (n, 20, 2)), 1).astype(np.float32)
                for n in (1, 3, 2, 2)]
        return SceneSet(pack_scenes([t[:, :8] for t in traj], [t[:, 8:] for t in traj], INFO),
                        split)

    return load_dataset


@pytest.fixture
def fake_data(monkeypatch):
    calls = []
    monkeypatch.setattr(lrvq.data, "load_dataset", _fake_loader(calls), raising=False)
    return calls


def test_evaluate_cv_end_to_end(fake_data, tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = cli.main(["evaluate", "--dataset", "toy", "--method", "cv", "--k", "20",
                   "--output", str(out), "--no-progress"])
    assert rc == 0
    r = json.loads(out.read_text())
    assert r["k"] == 1 and r["method"] == "cv" and r["split"] == "test"
    assert r["num_agents"] == 8 and r["num_scenes"] == 4
    assert set(r["horizons"]["4.8"]) == {"ade", "fde", "joint_ade", "joint_fde", "collision_rate", "truth_collision_rate"}
    text = capsys.readouterr().out
    assert "4.8 s" in text and f"{r['horizons']['4.8']['ade']:.2f}/" in text
    assert fake_data == ["test"]


def test_evaluate_cv_sampled_fits_on_fit_split(fake_data, tmp_path):
    out = tmp_path / "r.json"
    assert cli.main(["evaluate", "-d", "toy", "-m", "cv-sampled", "--k", "5", "-o", str(out),
                     "--seed", "1", "--no-progress"]) == 0
    r = json.loads(out.read_text())
    assert r["k"] == 5 and fake_data == ["fit", "test"]
    assert r["extra"]["params"]["sigma_speed"] > 0 and r["extra"]["params"]["fit_split"] == "fit"


def test_evaluate_progress_file_is_used_then_removed(fake_data, tmp_path, capsys):
    plain, resumed, progress = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "p.pt"
    args = ["evaluate", "-d", "toy", "-m", "cv-sampled", "--k", "5", "--batch-size", "1", "--no-progress"]
    assert cli.main(args + ["-o", str(plain)]) == 0
    assert cli.main(args + ["-o", str(resumed), "--progress-file", str(progress)]) == 0
    assert not progress.exists()  # the results are written: the running sums are spent
    a, b = json.loads(plain.read_text()), json.loads(resumed.read_text())
    assert a["horizons"] == b["horizons"]
    assert cli.main(args + ["-o", str(resumed), "--progress-file", str(resumed)]) == 2  # its own output
    assert "progress file" in capsys.readouterr().err


def test_evaluate_refuses_a_model_in_another_unit(fake_data, tmp_path, capsys):
    """"toy" is no known dataset, so only its unit (px) can be checked against the model's (m):
    the metre model is refused there, and --allow-other-dataset scores it with a warning."""
    out = tmp_path / "r.json"
    args = ["evaluate", "--checkpoint", "ethucy-eth", "--dataset", "toy", "--samples", "4", "--k", "2",
            "--steps", "2", "--no-progress", "-o", str(out)]
    assert cli.main(args) == 2
    assert "not on toy (unit px)" in capsys.readouterr().err and not out.exists()
    assert cli.main(args + ["--allow-other-dataset"]) == 0
    assert re.search(r"^lrvq: warning: .*not on toy", capsys.readouterr().err, re.M)
    assert json.loads(out.read_text())["num_agents"] == 8


def test_data_errors_are_one_line_exit_2(fake_data, capsys):
    assert cli.main(["evaluate", "--dataset", "missing", "--method", "cv"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == "lrvq: error: data file /nowhere/x.csv not found"


def test_bad_arguments_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["evaluate", "--dataset", "sdd", "--method", "nope"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "invalid choice" in err
    assert cli.main([]) == 2


LRVQ_EXE = Path(sys.executable).with_name("lrvq")


@pytest.mark.skipif(not LRVQ_EXE.exists(), reason="console script not installed")
def test_console_script_bad_args():
    p = subprocess.run([str(LRVQ_EXE), "evaluate", "--dataset", "sdd", "--method", "nope"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "Traceback" not in p.stderr


def test_sdd_cv_matches_plain_numpy(tmp_path):
    """Done-when check: the CLI's CV numbers on SDD test equal a plain pandas/numpy computation."""
    import io

    from lrvq.resources import read_embedded

    df = pd.read_csv(io.BytesIO(read_embedded("sdd/test_trajnet.csv"))).sort_values(["metaId", "frame"])
    xy = df[["x", "y"]].to_numpy(np.float64).reshape(-1, 20, 2)
    assert xy.shape == (2829, 20, 2)
    vel = xy[:, 7] - xy[:, 6]
    pred = xy[:, 7, None] + np.arange(1, 13)[None, :, None] * vel[:, None]
    dist = np.linalg.norm(pred - xy[:, 8:], axis=-1)
    ade, fde = dist.mean(1).mean(), dist[:, -1].mean()

    out = tmp_path / "sdd_cv.json"
    rc = cli.main(["evaluate", "--dataset", "sdd", "--method", "cv", "--output", str(out), "--no-progress"])
    assert rc == 0
    r = json.loads(out.read_text())
    assert r["num_agents"] == 2829 and r["k"] == 1 and r["unit"] == "px"
    got = r["horizons"]["4.8"]
    assert got["ade"] == pytest.approx(ade, abs=1e-3)
    assert got["fde"] == pytest.approx(fde, abs=1e-3)
    assert (round(got["ade"], 2), round(got["fde"], 2)) == (19.74, 40.05)


def test_data_info_prints_describe(fake_data, capsys):
    assert cli.main(["data", "info", "toy", "--split", "test"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("toy / test") and "8" in text
    assert fake_data == ["test"]
    assert cli.main(["data", "info", "missing"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.startswith("lrvq: error: data file")


def test_hold_out_reaches_the_reader_from_data_info_and_evaluate(tmp_path, capsys):
    from tests.data.test_ethucy import write_tracks

    root = tmp_path / "ethucy" / "eth"
    write_tracks(root / "train" / "biwi_hotel_train.txt", {1: (0, 22), 2: (0, 22)})  # 3 windows
    write_tracks(root / "train" / "crowds_zara01_train.txt", {p: (0, 23) for p in (1, 2, 3)})  # 4
    write_tracks(root / "test" / "biwi_eth.txt", {1: (0, 20), 2: (0, 20)})  # 1
    data = ["--data-dir", str(tmp_path)]
    assert cli.main(["data", "info", "ethucy:eth", "--split", "test", "--hold-out", "zara", *data]) == 0
    assert "scenes: 4\n" in capsys.readouterr().out
    out = tmp_path / "cv.json"
    assert cli.main(["evaluate", "--method", "cv", "--dataset", "ethucy:eth", "--hold-out", "zara", "--k", "1",
                     "--no-progress", "--out", str(out), *data]) == 0
    r = json.loads(out.read_text())
    assert r["num_scenes"] == 4 and r["extra"]["hold_out"] == "zara"
    assert cli.main(["data", "info", "ethucy:eth", "--hold-out", "univ", *data]) == 2  # not a training location
    assert "does not train on that location" in capsys.readouterr().err


def test_the_command_line_is_the_only_argparse_user():
    """argparse lives in cli.py alone and no library module imports the command line back."""
    src = Path(cli.__file__).resolve().parent
    for path in src.rglob("*.py"):
        if path.name == "cli.py" and path.parent == src:
            continue
        text = path.read_text()
        assert "argparse" not in text, path
        assert "lrvq.cli" not in text and "from lrvq import cli" not in text, path


def test_no_output_lands_on_a_dataset_file_or_in_a_data_or_cache_folder(tmp_path, monkeypatch, capsys):
    """Round three: outputs are checked against the files and folder the chosen dataset reads and
    against the cache folder, before any work; the refused file is left as it was."""
    from lrvq.data.sources import export_dataset

    data = tmp_path / "D"
    export_dataset("sdd", data)
    csv = data / "sdd" / "test_trajnet.csv"
    before = csv.read_bytes()
    cache = tmp_path / "cache"
    cache.mkdir()
    monkeypatch.setenv("LRVQ_CACHE", str(cache))
    base = ["evaluate", "--dataset", "sdd", "--method", "cv", "--data-dir", str(data), "--limit", "2", "--no-progress"]
    for flag, target in (("-o", csv), ("-o", data / "sdd" / "new.json"), ("-o", cache / "r.json"),
                         ("--progress-file", csv)):
        capsys.readouterr()
        assert cli.main([*base, flag, str(target)]) == 2
        err = capsys.readouterr().err
        assert "data or cache folder this command reads" in err and "delete" not in err, err
    assert csv.read_bytes() == before and not (data / "sdd" / "new.json").exists()
    assert cli.main([*base, "-o", str(tmp_path / "ok.json")]) == 0  # beside the folder is fine


def test_export_writes_safetensors_only(tmp_path, capsys):
    target = tmp_path / "weights.txt"
    target.write_text("mine\n")
    assert cli.main(["export", "ethucy-hotel", str(target)]) == 2
    assert "give a .safetensors file name" in capsys.readouterr().err and target.read_text() == "mine\n"


def test_a_reducer_runs_guess_cache_is_one_of_its_checkpoints_files(tmp_path):
    from lrvq.checkpoints import checkpoint_files

    (tmp_path / "run" / "guesses" / "val").mkdir(parents=True)
    files = checkpoint_files(tmp_path / "run" / "best.safetensors")
    assert tmp_path / "run" / "guesses" in files and tmp_path / "run" / "last.safetensors" in files


@pytest.mark.parametrize("args, message", [
    (["evaluate", "--checkpoint", "sdd", "--limit", "2", "--seed", "99999999999999999999999"],
     r"argument --seed: must be an integer >= 0 of at most 9223372036854775807"),
    (["evaluate", "--checkpoint", "sdd", "--val-fraction", "2"], r"argument --val-fraction: must be a number >= 0 and < 1"),
    (["evaluate", "--checkpoint", "sdd", "--val-fraction", "-0.5"], r"argument --val-fraction: must be a number >= 0"),
    (["evaluate", "--checkpoint", "sdd", "--kmeans-restarts", "100000"], r"argument --kmeans-restarts: must be a positive integer of at most 1000"),
    (["predict", "--checkpoint", "sdd", "-i", "example:sdd_nexus_3", "-o", "f.csv", "--frame-step", "99999999999999999999"],
     r"argument --frame-step: must be a positive integer of at most 1000000000"),
    (["plot", "--checkpoint", "sdd", "-o", "x.txt"], r"plot writes an image: give an output ending in .png"),
    (["plot", "--checkpoint", "sdd", "--scene", "0", "0", "-o", "x.png"], r"--scene names scene 0 more than once"),
])
def test_out_of_range_options_are_one_line_naming_the_option(tmp_path, monkeypatch, capsys, args, message):
    """Round three: every number-like option is bounded where it is parsed, before any work."""
    monkeypatch.chdir(tmp_path)
    try:
        code = cli.main(args)
    except SystemExit as e:  # argparse's own refusal
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and re.search(message, err) and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())  # nothing written
