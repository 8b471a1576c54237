"""The shipped SDD model reproduces the subset evaluation recorded in docs/results.

docs/results/sdd_shipped_subset.json is written by
``lrvq evaluate --checkpoint sdd --limit 40 --steps 10 --seed 0 --threads 1 --output docs/results/sdd_shipped_subset.json``;
this test reruns the same evaluation and compares every number.
"""

import json
from pathlib import Path

import pytest

from lrvq.cli import main
from lrvq.weights import WEIGHTS_DIR

ROOT = Path(__file__).resolve().parents[2]
RECORD = ROOT / "docs" / "results" / "sdd_shipped_subset.json"


def test_shipped_sdd_model_reproduces_recorded_subset(real_data, tmp_path):
    if not (WEIGHTS_DIR / "sdd.safetensors").exists():
        pytest.skip("no shipped SDD weights")
    out = tmp_path / "subset.json"
    code = main(["evaluate", "--checkpoint", "sdd", "--limit", "40", "--steps", "10", "--seed", "0",
                 "--threads", "1", "--no-progress", "--output", str(out)])
    assert code == 0
    ours, recorded = json.loads(out.read_text()), json.loads(RECORD.read_text())
    assert (ours["num_scenes"], ours["num_agents"]) == (recorded["num_scenes"], recorded["num_agents"])
    for h, metrics in recorded["horizons"].items():
        for name, value in metrics.items():
            assert ours["horizons"][h][name] == pytest.approx(value, rel=1e-3, abs=1e-3), (h, name)
    for name in ("recon_ade", "recon_fde"):
        assert ours["extra"]["reconstruction"][name] == pytest.approx(recorded["extra"]["reconstruction"][name], rel=1e-3)
