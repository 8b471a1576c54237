"""bench/steps_sweep.py: the table it writes for lrvq.load."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _module():
    spec = importlib.util.spec_from_file_location("steps_sweep", ROOT / "bench" / "steps_sweep.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_write_defaults_takes_the_fewest_steps_within_tolerance_and_keeps_a_temperature(tmp_path):
    """... and a k-means time weight, restarts and a speed cap: each chosen by its own rule, not by the sweep."""
    sweep = _module()
    table = tmp_path / "sample_steps.json"
    table.write_text(json.dumps({"models": {"a": {"steps": 20, "temperature": 0.8, "kmeans_time_weight": 1.5,
                                                  "kmeans_restarts": 4, "speed_cap": 0.7, "select": "learned",
                                                  "samples": 50, "source": "old"},
                                            "b": {"steps": 5}}}))
    rows = [{"samples": 200, "steps": 5, "ade20": 1.05}, {"samples": 200, "steps": 10, "ade20": 1.005},
            {"samples": 200, "steps": 20, "ade20": 1.0}, {"samples": 50, "steps": 2, "ade20": 0.5}]
    chosen = sweep.choose(rows)
    assert chosen["steps"] == 10  # within 1% of the best at N = 200; the N = 50 row plays no part
    sweep.write_defaults({"datasets": {"a": {"chosen": chosen, "scenes": 3, "agents": 7},
                                       "b": {"chosen": chosen, "scenes": 3, "agents": 7}}}, table)
    models = json.loads(table.read_text())["models"]
    assert models["a"] == {"steps": 10, "temperature": 0.8, "kmeans_time_weight": 1.5, "kmeans_restarts": 4,
                           "speed_cap": 0.7, "select": "learned", "samples": 50, "val_ade20": 1.005, "val_scenes": 3,
                           "val_agents": 7}
    assert models["b"] == {"steps": 10, "val_ade20": 1.005, "val_scenes": 3, "val_agents": 7}
