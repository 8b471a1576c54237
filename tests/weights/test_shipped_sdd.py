"""The shipped SDD model reproduces the subset evaluation recorded in docs/results, on any CPU.

docs/results/sdd_shipped_subset.json is written by
``lrvq evaluate --checkpoint sdd --select kmeans --samples 200 --limit 40 --steps 10 --seed 0 --threads 1 --output docs/results/sdd_shipped_subset.json``
(the paper's reduction: the shipped default is now the learned reducer);
this test reruns the same evaluation.

What is compared how:

- reconstruction (no sampling): to float32 rounding (relative 1e-5): no draw is involved, but the
  order of float sums follows the CPU's vector units, so two "AMD EPYC" hosts differed in the 7th
  digit (3.4090323 against 3.4090327 px); a model change moves it far more;
- the same run twice on this machine: bit-identical, sampled metrics included (determinism);
- sampled metrics against the record: float rounding differs between CPU models (the record was
  made on another CPU than, e.g., an AMD EPYC), which flips some categorical draws, so another
  machine's numbers behave like another seed's. The tolerance per metric is
  ``3 * sqrt(2) * sd``, sd being the seed-to-seed standard deviation of this evaluation
  measured over 6 seeds by ``python bench/seed_spread.py`` (docs/results/sdd_shipped_subset_seeds.json,
  on an AMD EPYC: sd ADE 0.42, FDE 1.30 px for the current model, sampled at its validated temperature 0.8; the joint metrics of per-agent k-means are null):
  the difference of two independent draws has sd ``sqrt(2) * sd``, and 3 of those is exceeded by
  chance about once in 370 runs. A model or protocol change moves these numbers far more.
"""

import json
import math
from pathlib import Path

import pytest

from lrvq.cli import main
from lrvq.resources import weights_dir

ROOT = Path(__file__).resolve().parents[2]
RECORD = ROOT / "docs" / "results" / "sdd_shipped_subset.json"
SPREAD = ROOT / "docs" / "results" / "sdd_shipped_subset_seeds.json"
COMMAND = ["evaluate", "--checkpoint", "sdd", "--select", "kmeans", "--samples", "200", "--steps", "10", "--seed", "0", "--threads", "1",
           "--no-progress"]


def tolerance(metric: str) -> float:
    """3 * sqrt(2) * the measured seed-to-seed sd of ``metric`` (see the module docstring)."""
    return 3 * math.sqrt(2) * json.loads(SPREAD.read_text())["sd"][metric]


@pytest.fixture
def shipped_sdd():
    if not (weights_dir() / "sdd.safetensors").exists():
        pytest.skip("no shipped SDD weights")


def test_shipped_sdd_model_reproduces_recorded_subset(shipped_sdd, tmp_path):
    out = tmp_path / "subset.json"
    assert main([*COMMAND, "--limit", "40", "--output", str(out)]) == 0
    ours, recorded = json.loads(out.read_text()), json.loads(RECORD.read_text())
    assert (ours["num_scenes"], ours["num_agents"]) == (recorded["num_scenes"], recorded["num_agents"])
    for name in ("recon_ade", "recon_fde"):  # no sampling: equal to float32 rounding
        assert ours["extra"]["reconstruction"][name] == pytest.approx(recorded["extra"]["reconstruction"][name], rel=1e-5)
    for h, metrics in recorded["horizons"].items():
        for name, value in metrics.items():
            if value is None:  # joint metrics of per-agent k-means: not scene-coherent
                assert ours["horizons"][h][name] is None, (h, name)
                continue
            assert abs(ours["horizons"][h][name] - value) <= tolerance(name), (h, name, ours["horizons"][h][name])
    assert ours["extra"]["machine"]["cpu"]  # every results file says which CPU made it


def test_shipped_sdd_evaluation_is_deterministic_on_one_machine(shipped_sdd, tmp_path):
    """Same seed, same machine: identical numbers, sampled ones included."""
    runs = []
    for i in range(2):
        out = tmp_path / f"run{i}.json"
        assert main([*COMMAND, "--limit", "6", "--output", str(out)]) == 0
        runs.append(json.loads(out.read_text()))
    assert runs[0]["horizons"] == runs[1]["horizons"]
    assert runs[0]["extra"]["reconstruction"] == runs[1]["extra"]["reconstruction"]
    assert runs[0]["extra"]["prior"] == runs[1]["extra"]["prior"]
