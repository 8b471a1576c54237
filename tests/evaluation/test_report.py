import json

import numpy as np
import pytest
import torch

from lrvq.data.batch import DatasetInfo, SceneSet, pack_scenes
from lrvq.evaluation.baselines import ConstantVelocity, SampledConstantVelocity
from lrvq.evaluation.report import evaluate_predictor, format_table, read_json, write_json

INFO = DatasetInfo("toy", 0.2, "m", 4, 10, (1.0, 2.0))


def _set(counts=(2, 3, 1, 2, 4), seed=0):
    rng = np.random.default_rng(seed)
    traj = [np.cumsum(rng.normal(0, 1, (n, 14, 2)), 1).astype(np.float32) for n in counts]
    return SceneSet(pack_scenes([t[:, :4] for t in traj], [t[:, 4:] for t in traj], INFO), "test")


def test_results_keys_and_batching_invariance():
    s = _set()
    r1 = evaluate_predictor(ConstantVelocity(), s, 1, dataset="toy", batch_size=2, progress=False)
    r2 = evaluate_predictor(ConstantVelocity(), s, 1, dataset="toy", batch_size=64, progress=False)
    assert set(r1) >= {"dataset", "split", "method", "k", "num_scenes", "num_agents", "unit",
                       "horizons", "extra"}
    assert (r1["dataset"], r1["split"], r1["method"], r1["k"]) == ("toy", "test", "cv", 1)
    assert (r1["num_scenes"], r1["num_agents"], r1["unit"]) == (5, 12, "m")
    assert list(r1["horizons"]) == ["1.0", "2.0"]
    assert set(r1["horizons"]["2.0"]) == {"ade", "fde", "joint_ade", "joint_fde", "collision_rate", "truth_collision_rate"}
    for h in r1["horizons"]:
        for m, v in r1["horizons"][h].items():
            assert v == pytest.approx(r2["horizons"][h][m])
    assert "protocol" in r1["extra"]


def test_sampled_evaluation_is_seeded():
    s = _set()
    model = SampledConstantVelocity(0.3, 0.3)
    a = evaluate_predictor(model, s, 20, seed=5, progress=False)
    b = evaluate_predictor(model, s, 20, seed=5, progress=False)
    assert a["horizons"] == b["horizons"] and a["k"] == 20
    assert a["horizons"]["2.0"]["joint_ade"] >= a["horizons"]["2.0"]["ade"]


def test_format_table_and_atomic_json(tmp_path):
    s = _set()
    cv = evaluate_predictor(ConstantVelocity(), s, 1, progress=False)
    scv = evaluate_predictor(SampledConstantVelocity(0.3, 0.3), s, 20, progress=False)
    text = format_table([cv, scv])
    lines = text.splitlines()
    assert "1.0 s" in lines[1] and "2.0 s" in lines[1]
    h = cv["horizons"]["2.0"]
    assert f"{h['ade']:.2f}/{h['fde']:.2f}" in text
    assert f"{h['joint_ade']:.2f}/{h['joint_fde']:.2f}" in text
    assert any(line.startswith("cv-sampled (K=20) joint") for line in lines)
    # title, header, rule, 2 methods x (per-agent, joint), then each coherent method's collision rate
    assert len(lines) == 3 + 4 + 2
    assert lines[-1].startswith("cv-sampled: ") and "closer than 0.1 m within 2.0 s (ground truth: " in lines[-1]

    path = write_json(cv, tmp_path / "sub" / "r.json")
    assert read_json(path) == json.loads(json.dumps(cv))
    write_json(scv, path)  # overwrite in place
    assert read_json(path)["method"] == "cv-sampled"
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]  # no temp file left


def test_progress_bar_counts_agents_not_batches(monkeypatch):
    """Batches of very different sizes: the bar advances by each batch's agents (12 in all),
    so its rate is agents/s and its ETA is weighted by agents, not by batches."""
    import lrvq.evaluation.report as report

    bars = []
    real = report.agent_bar

    def recording(*args, **kwargs):
        bar = real(*args, **kwargs)
        bar.steps = []
        update = bar.update
        bar.update = lambda n=1: (bar.steps.append(n), update(n))[1]
        bars.append(bar)
        return bar

    monkeypatch.setattr(report, "agent_bar", recording)
    evaluate_predictor(ConstantVelocity(), _set(), 1, dataset="toy", batch_size=2, progress=True)
    (bar,) = bars
    assert (bar.total, bar.unit) == (12, "agent")
    assert bar.steps == [5, 3, 4]  # scenes of (2, 3), (1, 2), (4) agents


class _Shuffled:
    """Sampled CV whose samples are shuffled per agent: like per-agent k-means, it keeps every
    agent's futures but not their pairing, and says so by not claiming coherence."""

    name = "shuffled"

    def __init__(self):
        self.inner = SampledConstantVelocity(0.3, 0.3)

    def predict(self, batch, k, generator=None):
        pred = self.inner.predict(batch, k, generator)
        idx = torch.rand(pred.shape[:3], generator=generator).argsort(-1)
        return torch.gather(pred, 2, idx[..., None, None].expand_as(pred))


def test_predictor_not_declared_coherent_gets_null_joints_and_dashes():
    s = _set()
    r = evaluate_predictor(_Shuffled(), s, 20, progress=False)
    assert r["extra"]["coherent"] is False
    assert all(h["joint_ade"] is None and h["joint_fde"] is None for h in r["horizons"].values())
    assert all(h["ade"] > 0 for h in r["horizons"].values())
    assert "null" in r["extra"]["protocol"] and "per-agent" in r["extra"]["protocol"]
    assert json.loads(json.dumps(r))["horizons"]["2.0"]["joint_ade"] is None  # JSON null
    lines = format_table(r).splitlines()
    joint = next(line for line in lines if line.startswith("shuffled (K=20) joint"))
    assert joint.split("|")[1:] == [" - ", " -"] or all(c.strip() == "-" for c in joint.split("|")[1:])
    assert lines[-1].startswith("joint '-' for shuffled")
    assert evaluate_predictor(SampledConstantVelocity(0.3, 0.3), s, 20, progress=False)["extra"]["coherent"]


def test_output_paths_one_per_mode(tmp_path):
    from lrvq.evaluation.report import output_paths

    assert output_paths(tmp_path / "r.json", ["kmeans"]) == [tmp_path / "r.json"]
    assert output_paths(tmp_path / "r.json", ["kmeans", "uniform"]) == [tmp_path / "r_kmeans.json",
                                                                       tmp_path / "r_uniform.json"]
    assert output_paths(tmp_path / "sdd_lrvq_{select}.json", ["kmeans-scene", "uniform"]) == [
        tmp_path / "sdd_lrvq_kmeans-scene.json", tmp_path / "sdd_lrvq_uniform.json"]
