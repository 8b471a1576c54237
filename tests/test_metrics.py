import math

import numpy as np
import pytest
import torch

from lrvq.data.batch import DatasetInfo, SceneBatch
from lrvq.metrics import MetricAccumulator, agent_errors, compute_metrics, horizon_key

INFO = DatasetInfo("toy", step_seconds=1.0, unit="m", past_len=2, future_len=2,
                   horizons=(1.0, 2.0))


def _hand_case():
    """Two scenes: scene 0 has agents 0 and 1, scene 1 has one agent and one padded slot.

    Predictions are truth + (e, 0) with per-step errors e chosen by hand, (agent, sample):
      scene 0 agent 0: s0 (0, 2) -> ADE 1, FDE 2 ; s1 (1.5, 1.5) -> ADE 1.5, FDE 1.5
      scene 0 agent 1: s0 (3, 3) -> ADE 3, FDE 3 ; s1 (1, 1)     -> ADE 1,   FDE 1
      scene 1 agent 0: s0 (2, 2) -> ADE 2, FDE 2 ; s1 (4, 4)     -> ADE 4,   FDE 4
      scene 1 padding: huge values and NaN, must be ignored.
    """
    g = torch.Generator().manual_seed(0)
    truth = torch.randn(2, 2, 2, 2, generator=g) * 10
    err = torch.tensor([
        [[[0, 2], [1.5, 1.5]], [[3, 3], [1, 1]]],
        [[[2, 2], [4, 4]], [[0, 0], [0, 0]]],
    ])  # (B, A, K, T)
    pred = truth[:, :, None].repeat(1, 1, 2, 1, 1)
    pred[..., 0] += err
    pred[1, 1] = 1e9
    pred[1, 1, 0, 0, 0] = float("nan")
    truth = truth.clone()
    truth[1, 1] = -1e9
    mask = torch.tensor([[True, True], [True, False]])
    batch = SceneBatch(torch.zeros(2, 2, 2, 2), truth, mask, INFO)
    return pred, batch


def test_hand_computed_per_agent_and_joint():
    pred, batch = _hand_case()
    out = compute_metrics(pred, batch, coherent=True)
    # Full horizon (2 steps). Per-agent: min ADE per agent 1, 1, 2; min FDE (independent of the
    # ADE choice) 1.5, 1, 2.
    assert out["2.0"]["ade"] == pytest.approx((1 + 1 + 2) / 3)
    assert out["2.0"]["fde"] == pytest.approx((1.5 + 1 + 2) / 3)
    # Joint, scene 0: mean ADE per sample k0 (1+3)/2=2, k1 (1.5+1)/2=1.25 -> k1, errors 1.5, 1.
    # Scene 1: k0. Averaged over the 3 agents (not over the 2 scenes).
    assert out["2.0"]["joint_ade"] == pytest.approx((1.5 + 1 + 2) / 3)
    # Joint FDE, scene 0: k0 (2+3)/2=2.5, k1 (1.5+1)/2=1.25 -> k1, errors 1.5, 1.
    assert out["2.0"]["joint_fde"] == pytest.approx((1.5 + 1 + 2) / 3)
    # Horizon 1 step: errors at step 1 are s0 (0, 3 | 2), s1 (1.5, 1 | 4).
    assert out["1.0"]["ade"] == pytest.approx((0 + 1 + 2) / 3)
    assert out["1.0"]["fde"] == pytest.approx((0 + 1 + 2) / 3)
    # Joint at step 1, scene 0: k0 (0+3)/2=1.5, k1 (1.5+1)/2=1.25 -> k1.
    assert out["1.0"]["joint_ade"] == pytest.approx((1.5 + 1 + 2) / 3)
    assert all(math.isfinite(v) for h in out.values() for v in h.values())


def test_per_agent_errors_zero_on_padding_and_differ_from_joint():
    pred, batch = _hand_case()
    e = agent_errors(pred, batch.future, batch.agent_mask, steps=2, coherent=True)
    assert torch.allclose(e["ade"], torch.tensor([[1.0, 1.0], [2.0, 0.0]]))
    assert torch.allclose(e["joint_ade"], torch.tensor([[1.5, 1.0], [2.0, 0.0]]))
    assert torch.allclose(e["fde"], torch.tensor([[1.5, 1.0], [2.0, 0.0]]))


def test_accumulating_two_batches_equals_one():
    pred, batch = _hand_case()
    whole = compute_metrics(pred, batch, coherent=True)
    acc = MetricAccumulator(INFO)
    for i in (0, 1):
        sub = batch.select(torch.tensor([i]))
        acc.update(pred[i : i + 1, : sub.agent_mask.shape[1]], sub, coherent=True)
    assert acc.num_agents == 3 and acc.num_scenes == 2
    parts = acc.compute()
    for h in whole:
        for m in whole[h]:
            assert parts[h][m] == pytest.approx(whole[h][m])


def test_one_agent_per_scene_joint_equals_per_agent():
    g = torch.Generator().manual_seed(1)
    info = DatasetInfo("toy", 0.4, "px", 8, 12, (4.8,))
    truth = torch.randn(5, 1, 12, 2, generator=g)
    pred = torch.randn(5, 1, 6, 12, 2, generator=g)
    batch = SceneBatch(torch.zeros(5, 1, 8, 2), truth, torch.ones(5, 1, dtype=torch.bool), info)
    out = compute_metrics(pred, batch, coherent=True)["4.8"]
    assert out["joint_ade"] == pytest.approx(out["ade"])
    assert out["joint_fde"] == pytest.approx(out["fde"])
    # and an independent numpy computation of the per-agent numbers
    d = np.linalg.norm(pred.numpy() - truth.numpy()[:, :, None], axis=-1)
    assert out["ade"] == pytest.approx(d.mean(-1).min(-1).mean(), rel=1e-6)
    assert out["fde"] == pytest.approx(d[..., -1].min(-1).mean(), rel=1e-6)


def test_horizon_keys_and_bad_shapes():
    assert horizon_key(4.8) == "4.8" and horizon_key(1) == "1.0" and horizon_key(3.2) == "3.2"
    info = DatasetInfo("nba", 0.2, "m", 10, 20, (1.0, 2.0, 3.0, 4.0))
    acc = MetricAccumulator(info)
    assert acc.steps == {"1.0": 5, "2.0": 10, "3.0": 15, "4.0": 20}
    with pytest.raises(ValueError):
        MetricAccumulator(info, horizons=(5.0,))
    with pytest.raises(ValueError):
        agent_errors(torch.zeros(1, 2, 3, 20, 2), torch.zeros(1, 3, 20, 2),
                     torch.ones(1, 2, dtype=torch.bool), 5, coherent=True)


def test_empty_accumulator_gives_nan():
    out = MetricAccumulator(INFO).compute()
    assert math.isnan(out["2.0"]["ade"])


# --------------------------------------------------------------------------- scene coherence


def test_incoherent_predictions_get_null_joints_everywhere():
    pred, batch = _hand_case()
    out = compute_metrics(pred, batch, coherent=False)
    coherent = compute_metrics(pred, batch, coherent=True)
    for h in out:
        assert out[h]["joint_ade"] is None and out[h]["joint_fde"] is None
        assert out[h]["ade"] == pytest.approx(coherent[h]["ade"])  # per-agent numbers unchanged
    e = agent_errors(pred, batch.future, batch.agent_mask, steps=2, coherent=False)
    assert e["joint_ade"] is None and e["ade"] is not None
    # one incoherent batch makes the whole accumulation's joints null
    acc = MetricAccumulator(INFO)
    acc.update(pred, batch, coherent=True)
    acc.update(pred, batch, coherent=False)
    assert acc.compute()["2.0"]["joint_ade"] is None
    # callers must say: no default, and no truthy stand-ins
    with pytest.raises(TypeError):
        MetricAccumulator(INFO).update(pred, batch)
    with pytest.raises(TypeError):
        MetricAccumulator(INFO).update(pred, batch, coherent=1)


def test_coupled_samples_joint_equals_per_agent_under_coherent_selection():
    """Two agents whose samples are perfectly coupled (agent 1 = agent 0 + a fixed offset, and
    so is the truth): any coherent selection gives joint == per-agent; per-agent uniform did not."""
    from lrvq.sampling import is_scene_coherent, select

    g = torch.Generator().manual_seed(0)
    info = DatasetInfo("toy", 0.4, "m", 8, 12, (4.8,))
    B, N, K, T = 30, 200, 20, 12
    base = torch.cumsum(torch.randn(B, 1, N, T, 2, generator=g) * 0.3, dim=3)
    offset = torch.tensor([5.0, -3.0])
    samples = torch.cat([base, base + offset], dim=1)  # (B, 2, N, T, 2)
    truth0 = torch.cumsum(torch.randn(B, 1, T, 2, generator=g) * 0.3, dim=2)
    batch = SceneBatch(torch.zeros(B, 2, 8, 2), torch.cat([truth0, truth0 + offset], 1),
                       torch.ones(B, 2, dtype=torch.bool), info)
    for method in ("uniform", "kmeans-scene", "medoid-scene"):
        pred = select(samples, K, method, generator=torch.Generator().manual_seed(1), agent_mask=batch.agent_mask)
        out = compute_metrics(pred, batch, coherent=is_scene_coherent(method))["4.8"]
        assert out["joint_ade"] == pytest.approx(out["ade"], rel=1e-5), method
        assert out["joint_fde"] == pytest.approx(out["fde"], rel=1e-5), method
    pred = select(samples[:, :, :K].contiguous(), K, "none")
    out = compute_metrics(pred, batch, coherent=True)["4.8"]
    assert out["joint_ade"] == pytest.approx(out["ade"], rel=1e-5)
    # the old per-agent uniform draw (independent indices per agent) pairs unrelated samples:
    # its "joint" number is far above the per-agent one, which is why it is refused now
    idx = torch.rand(B, 2, N, generator=g).argsort(-1)[..., :K]
    mixed = torch.gather(samples, 2, idx[..., None, None].expand(-1, -1, -1, T, 2))
    wrong = compute_metrics(mixed, batch, coherent=True)["4.8"]
    assert wrong["joint_ade"] > 1.2 * wrong["ade"]


def test_collision_rate_counts_joint_forecasts_where_two_agents_meet():
    from lrvq.data.batch import DatasetInfo
    from lrvq.metrics import MetricAccumulator, collision_threshold, collisions

    info = DatasetInfo("ethucy:eth", 0.4, "m", 2, 4, (0.8, 1.6), 1.0)
    assert collision_threshold(info) == 0.1
    assert collision_threshold(DatasetInfo("sdd", 0.4, "px", 8, 12, (4.8,), 1.0)) == 2.5
    assert collision_threshold(DatasetInfo("nfl", 0.1, "m", 8, 12, (1.2,), 1.0)) == 0.3
    T = 4
    a = torch.zeros(T, 2)
    far = torch.full((T, 2), 5.0)
    meet = far.clone()
    meet[2] = torch.tensor([0.05, 0.0])  # 5 cm from agent 0 at step 3 only
    # scene 0: two agents, K = 2 (sample 0 meets, sample 1 does not); scene 1: one agent
    pred = torch.zeros(2, 2, 2, T, 2)
    pred[0, 0, :] = a
    pred[0, 1, 0], pred[0, 1, 1] = meet, far
    mask = torch.tensor([[True, True], [True, False]])
    hits, n = collisions(pred, mask, 0.1, (2, 3, 4))
    assert n == 2 and hits.tolist() == [0, 1, 1]  # the lone agent's scene is not counted
    truth = torch.stack([torch.stack([a, far]), torch.stack([a, a])])  # (B, A, T, 2); padding overlaps: ignored
    acc = MetricAccumulator(info)
    acc.update_tensors(pred, truth, mask, coherent=True)
    out = acc.compute()
    assert out["0.8"]["collision_rate"] == 0.0 and out["1.6"]["collision_rate"] == 0.5
    assert out["1.6"]["truth_collision_rate"] == 0.0
    acc = MetricAccumulator(info)
    acc.update_tensors(pred, truth, mask, coherent=False)  # per-agent selections: no joint forecast
    assert acc.compute()["1.6"]["collision_rate"] is None
