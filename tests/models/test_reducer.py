"""The learned reducer: its coverage losses on hand-made cases, its frame, and that an untrained
refiner is exactly the paper's k-means."""

import math

import pytest
import torch

from lrvq.config import Config
from lrvq.models.reducer import Reducer, agent_frame, coverage_loss, from_frame, scene_coverage_loss, to_frame

torch.set_num_threads(1)


def straight(T=3, dx=1.0, offset=(0.0, 0.0)):
    t = torch.arange(1, T + 1, dtype=torch.float32)
    return torch.stack([t * dx + offset[0], torch.zeros(T) + offset[1]], -1)  # (T, 2)


def test_coverage_loss_is_the_winners_error_plus_a_small_share_of_the_others():
    truth = straight()[None]  # (1, T, 2)
    exact = straight()
    off = straight(offset=(0.0, 2.0))  # 2 away at every step: ADE 2, FDE 2
    pred = torch.stack([off, exact])[None]  # (1, K=2, T, 2)
    loss, winner = coverage_loss(pred, truth, relax=0.0, fde_weight=1.0)
    assert winner.tolist() == [1] and float(loss) == pytest.approx(0.0)
    loss, _ = coverage_loss(pred, truth, relax=0.1, fde_weight=1.0)
    # (1 - 0.1) * 0 + 0.1 * mean(4, 0) = 0.2
    assert float(loss) == pytest.approx(0.2)
    loss, _ = coverage_loss(pred, truth, relax=0.1, fde_weight=0.5)
    assert float(loss) == pytest.approx(0.1 * (2 + 1) / 2)


def test_outputs_that_never_win_get_gradient_only_when_relaxed():
    truth = straight()[None]
    far = straight(offset=(0.0, 50.0)).requires_grad_(True)
    near = straight(offset=(0.0, 0.5)).requires_grad_(True)
    for relax, far_moves in ((0.0, False), (0.05, True)):
        far.grad = near.grad = None
        loss, _ = coverage_loss(torch.stack([far, near])[None], truth, relax=relax)
        loss.backward()
        assert near.grad.abs().sum() > 0
        assert (far.grad.abs().sum() > 0) == far_moves
        if far_moves:  # the gradient pulls the loser toward the truth (its y is above)
            assert (far.grad[:, 1] > 0).all()


def test_scene_loss_takes_one_joint_forecast_per_scene():
    # two agents, K = 2: forecast 0 is exact for agent 0 only, forecast 1 for agent 1 only; per
    # agent both would be covered, jointly each forecast leaves one agent 2 away (ADE+FDE = 4)
    a0, a1 = straight(), straight(offset=(0.0, 10.0))
    truth = torch.stack([a0, a1])[None]  # (B=1, A=2, T, 2)
    shift = torch.tensor([0.0, 2.0])
    pred = torch.stack([torch.stack([a0, a0 + shift]), torch.stack([a1 + shift, a1])])[None]  # (1, 2, 2, T, 2)
    mask = torch.ones(1, 2, dtype=torch.bool)
    assert float(scene_coverage_loss(pred, truth, mask, relax=0.0)) == pytest.approx(2.0)  # mean of 0 and 4
    per_agent, _ = coverage_loss(pred[0], truth[0], relax=0.0)
    assert float(per_agent) == pytest.approx(0.0)
    # a padded third agent changes nothing, whatever it holds
    pad = torch.cat([pred, torch.full((1, 1, 2, 3, 2), 1e6)], 1)
    mask3 = torch.tensor([[True, True, False]])
    truth3 = torch.cat([truth, torch.zeros(1, 1, 3, 2)], 1)
    assert float(scene_coverage_loss(pad, truth3, mask3, relax=0.0)) == pytest.approx(2.0)


def test_agent_frame_round_trip_and_heading():
    past = torch.tensor([[[0.0, 0.0], [0.0, 1.0], [0.0, 2.0]], [[5.0, 5.0], [5.0, 5.0], [5.0, 5.0]]])
    origin, rot = agent_frame(past)
    assert torch.allclose(origin, past[:, -1])
    local = to_frame(past, origin, rot, 2.0)
    # agent 0 walks along +y: in its frame it walks along +x toward the origin
    assert torch.allclose(local[0], torch.tensor([[-1.0, 0.0], [-0.5, 0.0], [0.0, 0.0]]), atol=1e-6)
    # agent 1 never moved: the data's axes are kept
    assert torch.allclose(rot[1], torch.eye(2))
    assert torch.allclose(from_frame(local, origin, rot, 2.0), past, atol=1e-5)


def _reducer(design, seed=0, k=4):
    cfg = Config.load(None, [f"reducer.design={design}", f"reducer.k={k}", "reducer.d_model=16", "reducer.heads=2",
                             "reducer.mlp_dim=16", "reducer.layers=1", "reducer.min_samples=4", "reducer.scene=false"]).reducer
    torch.manual_seed(seed)
    return Reducer(cfg, past_len=3, future_len=5, context_dim=6, scale=2.0).eval()


@pytest.mark.parametrize("design", ["refine", "attend", "context"])
def test_forecasts_move_with_the_scene(design):
    """Translating and rotating the inputs translates and rotates the forecasts (the network
    works in each agent's own frame); the context vector is held fixed."""
    torch.manual_seed(1)
    P, N, K = 3, 7, 4
    past = torch.randn(P, 3, 2).cumsum(1)
    guesses = past[:, -1:, None] + torch.randn(P, N, 5, 2).cumsum(2)
    cent = guesses[:, :K]
    ctx = torch.randn(P, 6)
    red = _reducer(design, k=K)
    if design != "refine":
        cent = None
    with torch.no_grad():
        torch.nn.init.normal_(red.head.weight, std=0.1)  # a refiner that is not k-means yet
        out = red(guesses, past, ctx, cent)
        a = math.radians(37)
        R = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        move = lambda x: x @ R.T + torch.tensor([100.0, -30.0])  # noqa: E731
        out2 = red(move(guesses), move(past), ctx, None if cent is None else move(cent))
    assert out.shape == (P, K, 5, 2)
    assert torch.allclose(out2, move(out), atol=1e-3)


def test_context_design_ignores_the_guesses():
    red = _reducer("context")
    past = torch.randn(2, 3, 2)
    ctx = torch.randn(2, 6)
    with torch.no_grad():
        a = red(torch.randn(2, 7, 5, 2), past, ctx)
        b = red(torch.randn(2, 9, 5, 2), past, ctx)
    assert torch.equal(a, b)


def test_untrained_refiner_returns_its_centroids():
    red = _reducer("refine")
    guesses, past = torch.randn(2, 7, 5, 2), torch.randn(2, 3, 2)
    cent = guesses[:, :4]
    with torch.no_grad():
        assert torch.allclose(red(guesses, past, torch.randn(2, 6), cent), cent, atol=1e-5)
    with pytest.raises(ValueError, match="per agent only"):
        red(guesses, past, torch.randn(2, 6), cent, scene=True)


def test_joint_queries_of_an_attend_reducer_start_at_the_scene_centroids():
    cfg = Config.load(None, ["reducer.design=attend", "reducer.k=4", "reducer.d_model=16", "reducer.heads=2",
                             "reducer.mlp_dim=16", "reducer.layers=1", "reducer.min_samples=4"]).reducer
    red = Reducer(cfg, past_len=3, future_len=5, context_dim=6, scale=2.0).eval()
    guesses, past, ctx = torch.randn(2, 7, 5, 2), torch.randn(2, 3, 2), torch.randn(2, 6)
    cent = guesses[:, :4]
    with torch.no_grad():
        assert torch.allclose(red(guesses, past, ctx, cent, scene=True), cent, atol=1e-5)
        assert not torch.allclose(red(guesses, past, ctx), cent, atol=1e-2)  # per agent: its own trajectories


def test_config_refuses_scene_reduction_without_centroids():
    from lrvq.config import ConfigError

    with pytest.raises(ConfigError, match="reducer.scene"):
        Config.load(None, ["reducer.design=context"])
    Config.load(None, ["reducer.design=attend"])  # joint queries refine scene centroids with their own head
    with pytest.raises(ConfigError, match="reducer.k"):
        Config.load(None, ["reducer.k=30"])  # K above min_samples (20)
