"""bench/time_readme_commands.py: the README's commands timed as whole processes from fresh clones."""

import importlib.util
import json
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "bench" / "time_readme_commands.py"


@pytest.fixture()
def tr():
    spec = importlib.util.spec_from_file_location("time_readme_commands", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture()
def repo(tmp_path):
    """A tiny git repository: a committed file, and an untracked one a fresh clone must not have."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "committed.txt").write_text("x\n")
    for args in (["init", "-q"], ["add", "committed.txt"],
                 ["-c", "user.email=t@t", "-c", "user.name=t", "commit", "-q", "-m", "one"]):
        subprocess.run(["git", *args], cwd=src, check=True)
    (src / "untracked.txt").write_text("y\n")
    shared = tmp_path / "shared"
    (shared / "data").mkdir(parents=True)
    return src, shared


def test_readme_commands_are_its_first_two_bash_blocks(tr):
    text = "intro\n```bash\npython3 -m venv .venv && run main\n```\nmore\n```bash\nrun tests\n```\n```bash\nother\n```\n"
    assert tr.readme_commands(text) == {"main": "python3 -m venv .venv && run main", "tests": "run tests"}
    with pytest.raises(ValueError, match="1 ```bash block"):
        tr.readme_commands("```bash\none\n```\n")
    with pytest.raises(ValueError, match="one command line"):
        tr.readme_commands("```bash\na\nb\n```\n```bash\nc\n```\n")


def test_the_real_readme_gives_the_main_job_and_the_tests(tr):
    commands = tr.readme_commands((ROOT / "README.md").read_text())
    assert "lrvq evaluate --checkpoint sdd" in commands["main"] and "lrvq plot" in commands["main"]
    assert commands["tests"].endswith("python -m pytest")


def test_cpu_model_and_summary(tr):
    info = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 7B13\nprocessor\t: 1\nmodel name\t: AMD EPYC 7B13\n"
    assert tr.cpu_model(info) == "AMD EPYC 7B13" and tr.cpu_model("flags : x\n") == "unknown"
    assert tr.summarise([3.0, 1.0, 2.0]) == {"seconds": [3.0, 1.0, 2.0], "median_s": 2.0, "min_s": 1.0, "max_s": 3.0}


def test_each_run_is_a_fresh_clone_with_shared_beside_it_and_the_file_is_written(tr, repo, tmp_path):
    """With --shared, the data folder is linked beside each clone (the default links nothing)."""
    src, shared = repo
    out = tmp_path / "times.json"
    check = "test -f committed.txt && test ! -e untracked.txt && test -d ../shared/data && touch made_here"
    assert tr.main(["--command", f"main={check}", "--command", "tests=sleep 0.05", "--repeats", "3",
                    "--source", str(src), "--shared", str(shared), "--output", str(out)]) == 0
    t = json.loads(out.read_text())
    assert t["placeholder"] is False and t["repeats"] == 3 and t["cpu"] and t["cores"] >= 1
    for name in ("main", "tests"):
        c = t["commands"][name]
        assert len(c["seconds"]) == 3 and c["min_s"] <= c["median_s"] <= c["max_s"]
        assert len(c["load_average_1min"]) == 3
    assert t["commands"]["tests"]["min_s"] >= 0.05
    assert not (src / "made_here").exists()  # the command ran in the clone, not in the source


def test_by_default_a_clone_has_no_data_folder_and_an_empty_cache(tr, repo, tmp_path):
    src, _ = repo
    out = tmp_path / "times.json"
    check = 'test ! -e ../shared && test ! -e "$XDG_CACHE_HOME" && test -z "${LRVQ_DATA:-}"'
    assert tr.main(["--command", f"main={check}", "--repeats", "1", "--source", str(src), "--output", str(out)]) == 0
    assert "no data folder anywhere" in json.loads(out.read_text())["how"]


def test_a_failing_run_writes_nothing(tr, repo, tmp_path, capsys):
    src, shared = repo
    out = tmp_path / "times.json"
    assert tr.main(["--command", "main=echo broken; exit 3", "--repeats", "2", "--source", str(src),
                    "--shared", str(shared), "--output", str(out)]) == 1
    assert not out.exists() and "exit code 3" in capsys.readouterr().err


def test_write_results_puts_the_times_into_the_readme_text(tmp_path, monkeypatch):
    """The placeholder until measured, then the medians, CPU and command of the script."""
    spec = importlib.util.spec_from_file_location("write_results", ROOT / "bench" / "write_results.py")
    wr = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(wr)
    monkeypatch.setattr(wr, "TIMES", tmp_path / "readme_times.json")
    (tmp_path / "readme_times.json").write_text(json.dumps({"placeholder": True}))
    assert "placeholder, not measured yet" in wr.readme_times()[0]
    (tmp_path / "readme_times.json").write_text(json.dumps({
        "placeholder": False, "measured": "2027-01-01 00:00 UTC", "cpu": "AMD EPYC 7B13", "cores": 2, "repeats": 3,
        "commands": {"main": {"median_s": 619.0, "min_s": 600.0, "max_s": 660.0},
                     "tests": {"median_s": 198.0, "min_s": 190.0, "max_s": 210.0}}}))
    line = wr.readme_times()[0]
    assert "main job 10.3 min (median; 10.0-11.0)" in line and "tests 3.3 min" in line
    assert "AMD EPYC 7B13, 2 cores" in line and "placeholder" not in line
