"""LRVQ: frozen VQ-VAE + code prior (training loss, sampling, forecasting, chunking)."""

import pytest
import torch

from lrvq.models.lrvq import LRVQ, ForecastPredictor, scene_chunks
from lrvq.models.vqvae import VQVAE
from tests.synthetic import INFO, scenes, tiny_config

torch.set_num_threads(1)

T = INFO.future_len


def _model(seed=0):
    torch.manual_seed(seed)
    cfg = tiny_config()
    vq = VQVAE(cfg.model, INFO.past_len, INFO.future_len, INFO.scale)
    return LRVQ(vq, cfg.prior, 1.0)


def _batch(n=4, seed=0):
    return scenes(n, max_agents=3, seed=seed).scenes


def test_forward_loss_acc_and_frozen_vqvae():
    model = _model().train()
    batch = _batch()
    out = model(batch, generator=torch.Generator().manual_seed(0))
    assert out["loss"].dim() == 0 and torch.isfinite(out["loss"])
    assert 0.0 <= float(out["acc"]) <= 1.0
    out["loss"].backward()
    assert all(not p.requires_grad and p.grad is None for p in model.vqvae.parameters())
    grads = [p.grad for p in model.denoiser.parameters()]
    assert all(g is not None for g in grads)
    assert any(g.abs().sum() > 0 for g in grads)
    assert not model.vqvae.training  # train() keeps the frozen VQ-VAE in eval mode


def test_forward_with_fixed_steps_is_deterministic():
    model = _model().eval()
    batch = _batch()
    t = torch.tensor([1, 3, 5, 10])
    a = model(batch, t=t, generator=torch.Generator().manual_seed(1))
    b = model(batch, t=t, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a["loss"], b["loss"]) and torch.equal(a["acc"], b["acc"])


def test_sample_shape_and_seeding():
    model = _model().eval()
    batch = _batch()
    B, A = batch.agent_mask.shape

    def run(seed, steps=None):
        return model.sample(batch.past, batch.agent_mask, 3, steps=steps, generator=torch.Generator().manual_seed(seed))

    a, b, c = run(0), run(0), run(1)
    assert a.shape == (B, A, 3, T, 2) and torch.isfinite(a).all()
    assert torch.equal(a, b)
    assert not torch.equal(a[batch.agent_mask], c[batch.agent_mask])
    few = run(0, steps=3)  # fewer reverse steps than Psi = 10
    assert few.shape == (B, A, 3, T, 2) and torch.isfinite(few).all()
    with pytest.raises(ValueError):
        run(0, steps=model.diffusion.steps + 1)


@pytest.mark.parametrize("select, n", [("kmeans", 6), ("kmeans-scene", 6), ("medoid-scene", 6),
                                       ("uniform", 6), ("none", 2)])
def test_forecast_shapes_per_selection(select, n):
    model = _model().eval()
    batch = _batch()
    B, A = batch.agent_mask.shape
    gen = torch.Generator().manual_seed(0)
    out = model.forecast(batch.past, batch.agent_mask, k=2, num_samples=n, select=select, steps=2, generator=gen)
    assert out.shape == (B, A, 2, T, 2)
    assert torch.isfinite(out).all()
    assert (out[~batch.agent_mask] == 0).all()
    assert (out[batch.agent_mask].abs().sum((-1, -2)) > 0).all()


def test_forecast_none_ignores_num_samples():
    model = _model().eval()
    batch = _batch()
    out = model.forecast(batch.past, batch.agent_mask, k=3, num_samples=50, select="none", steps=2,
                         generator=torch.Generator().manual_seed(0))
    assert out.shape[2] == 3
    # select none with N = K is the raw sampler output
    ref = model.sample(batch.past, batch.agent_mask, 3, steps=2, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(out, ref)


@pytest.mark.parametrize("budget", [1, 7, 4096])
def test_forecast_under_any_chunk_budget(budget):
    model = _model().eval()
    model.chunk_agent_samples = budget
    batch = _batch(5)
    B, A = batch.agent_mask.shape
    out = model.forecast(batch.past, batch.agent_mask, k=2, num_samples=3, select="uniform", steps=2,
                         generator=torch.Generator().manual_seed(0))
    assert out.shape == (B, A, 2, T, 2)
    assert torch.isfinite(out).all() and (out[~batch.agent_mask] == 0).all()
    assert (out[batch.agent_mask].abs().sum((-1, -2)) > 0).all()


def test_scene_chunks_partition_in_order_within_budget():
    mask = torch.tensor([[1, 1, 0], [1, 0, 0], [1, 1, 1], [1, 0, 0], [1, 1, 0]], dtype=torch.bool)
    loads = mask.sum(1) * 2  # 4, 2, 6, 2, 4 agent-samples
    for budget in (1, 4, 6, 8, 100):
        groups = scene_chunks(mask, 2, budget)
        assert torch.equal(torch.cat(groups), torch.arange(5))  # all scenes, in order, once
        for g in groups:
            assert len(g) >= 1
            assert torch.equal(g, torch.arange(int(g[0]), int(g[-1]) + 1))  # consecutive
            assert len(g) == 1 or int(loads[g].sum()) <= budget
    assert len(scene_chunks(mask, 2, 1)) == 5  # over budget: one scene per group
    assert len(scene_chunks(mask, 2, 100)) == 1
    assert [g.tolist() for g in scene_chunks(mask, 2, 8)] == [[0, 1], [2, 3], [4]]


def test_forecast_predictor_adapter():
    model = _model().eval()
    batch = _batch()
    p = ForecastPredictor(model, num_samples=4, select="kmeans", steps=2)
    out = p.predict(batch, 2, generator=torch.Generator().manual_seed(0))
    assert out.shape == (*batch.agent_mask.shape, 2, T, 2)
    assert p.params() == {"samples": 4, "select": "kmeans", "steps": 2, "rng": "per-scene (lrvq.rng)"}
    assert ForecastPredictor(model, select="none").params()["steps"] == model.diffusion.steps
    assert p.coherent is False and ForecastPredictor(model, select="kmeans-scene").coherent is True
    several = ForecastPredictor(model, 4, ("kmeans", "uniform"), steps=2)
    assert several.coherence == {"kmeans": False, "uniform": True}
    with pytest.raises(ValueError, match="several"):
        several.predict(batch, 2)


@pytest.mark.parametrize("budget", [1, 4096])
def test_forecast_with_gaps_in_the_agent_mask(budget):
    """Real agents need not come first in their scene: none may be dropped by the chunk trim."""
    model = _model().eval()
    model.chunk_agent_samples = budget
    batch = _batch()
    mask = torch.tensor([[1, 0, 1], [0, 1, 0], [1, 1, 1], [0, 0, 1]], dtype=torch.bool)
    out = model.forecast(batch.past, mask, k=2, num_samples=3, select="uniform", steps=2,
                         generator=torch.Generator().manual_seed(0))
    assert (out[mask].abs().sum((-1, -2, -3)) > 0).all()


def test_forecast_with_scene_generators_does_not_depend_on_chunking():
    """Per-scene generators: chunks of one scene or of all scenes give the same draws."""
    from lrvq.rng import SceneRNG

    model = _model().eval()
    batch = _batch()
    outs = []
    for budget in (1, 1 << 20):
        model.chunk_agent_samples = budget
        rng = SceneRNG.from_keys(4, range(batch.num_scenes))
        outs.append(model.forecast(batch.past, batch.agent_mask, k=2, num_samples=5, select="kmeans", steps=2,
                                   generator=rng))
    m = batch.agent_mask
    torch.testing.assert_close(outs[0][m], outs[1][m], atol=1e-4, rtol=0)


def test_several_selections_from_one_draw_match_each_alone():
    """forecast_modes samples once; each method's forecasts equal those of a run of it alone
    (each reduction has its own stream seeded after sampling), under any chunking."""
    model = _model().eval()
    model.chunk_agent_samples = 7  # several chunks
    batch = _batch(5)
    modes = ("kmeans", "kmeans-scene", "medoid-scene", "uniform")
    together = model.forecast_modes(batch.past, batch.agent_mask, 2, 6, modes, steps=2,
                                    generator=torch.Generator().manual_seed(3))
    assert list(together) == list(modes)
    for m in modes:
        alone = model.forecast(batch.past, batch.agent_mask, 2, 6, m, steps=2, generator=torch.Generator().manual_seed(3))
        assert torch.equal(together[m], alone), m
    assert not torch.equal(together["kmeans"], together["kmeans-scene"])
    with pytest.raises(ValueError, match="own draw"):
        model.forecast_modes(batch.past, batch.agent_mask, 2, 6, ("none", "kmeans"))
    with pytest.raises(ValueError, match="unknown method"):
        model.forecast_modes(batch.past, batch.agent_mask, 2, 6, ("kmeans", "nope"))


def test_first_reverse_step_runs_one_denoiser_row_per_agent():
    """Every guess starts all-[MASK], so the first step computes one row per agent and shares
    it; the chain must equal the one that runs every guess row through the denoiser."""
    from lrvq.models.blocks import AgentLayout

    model, batch, S, steps = _model().eval(), _batch(), 5, 4
    rows = []
    forward = model.denoiser.forward_samples
    model.denoiser.forward_samples = lambda x, *a: rows.append(x.shape[0]) or forward(x, *a)
    got = model.sample_codes(batch.past, batch.agent_mask, S, steps, torch.Generator().manual_seed(0))[0]
    agents = int(batch.agent_mask.sum())
    assert rows == [agents] + [agents * S] * (steps - 1)

    # reference: the chain with every guess row through the denoiser at every step
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        layout = AgentLayout(batch.agent_mask)
        h = model.vqvae.encode_context(batch.past, layout)
        rep, source = layout.repeat(S, agent_major=True)
        folded = model.denoiser.fold_context(layout.pack(h).index_select(0, source[::S]))
        x = torch.full((rep.N, T), model.diffusion.mask_index, dtype=torch.long)
        ts = model.diffusion.timesteps(steps).tolist()
        for t, t_prev in zip(ts[:-1], ts[1:]):
            x = model.diffusion.reverse_step(forward(x, t, folded, rep), x, t, t_prev, generator=gen)
    want = rep.unpack(x).view(layout.B, S, layout.A, -1)
    assert torch.equal(got, want)


def test_denoiser_calls_split_over_guesses_give_the_same_chain():
    """A token budget below one call's rows splits the guesses into parts (every agent's s
    guesses per part); each row's logits, and so the chain, stay the same."""
    model, batch = _model().eval(), _batch()
    whole = model.sample_codes(batch.past, batch.agent_mask, 7, 3, torch.Generator().manual_seed(1))[0]
    agents = int(batch.agent_mask.sum())
    model.chunk_tokens = 3 * agents * T  # parts of 3, 3 and 1 guesses
    from lrvq.models.blocks import AgentLayout

    parts = model._guess_parts(AgentLayout(batch.agent_mask), 7, None)
    assert [len(rows) for rows, _ in parts] == [3 * agents, 3 * agents, agents]
    split = model.sample_codes(batch.past, batch.agent_mask, 7, 3, torch.Generator().manual_seed(1))[0]
    assert torch.equal(whole, split)


@pytest.mark.parametrize("select", ["kmeans", "kmeans-scene", "none"])
def test_scene_groups_on_worker_threads_give_the_same_forecasts(select):
    """With per-scene generators the groups run side by side on single-threaded workers: the
    forecasts are bit for bit those of the plain loop on one thread (a 2-thread loop differs by
    float rounding, which can flip a sampled code, so it is not compared), and the caller's
    thread count is left as it was."""
    from lrvq.rng import SceneRNG

    model = _model().eval()
    model.chunk_agent_samples = 4  # several groups
    batch = _batch(6)
    before = torch.get_num_threads()
    outs = []
    try:
        for threads, parallel in ((1, False), (2, True)):
            torch.set_num_threads(threads)
            model.parallel_groups = parallel
            rng = SceneRNG.from_keys(1, range(batch.num_scenes))
            outs.append(model.forecast(batch.past, batch.agent_mask, k=2, num_samples=5, select=select, steps=2,
                                       generator=rng))
            assert torch.get_num_threads() == threads
    finally:
        torch.set_num_threads(before)
    assert torch.equal(outs[0], outs[1])
    assert (outs[1][batch.agent_mask].abs().sum((-1, -2, -3)) > 0).all()


def test_sampling_temperature_sharpens_the_code_draws():
    """x0 logits / T: T = 1 is the default chain bit for bit; a small T concentrates each reverse
    step on the denoiser's likeliest codes, so an agent's guesses use fewer distinct codes per
    position than at T = 1 (not one: when a token is unmasked, and the replace noise, stay random)."""
    model = _model().eval()
    batch = _batch()

    def distinct_codes(temperature):
        model.sample_temperature = temperature
        codes = model.sample_codes(batch.past, batch.agent_mask, 32, steps=5,
                                   generator=torch.Generator().manual_seed(0))[0]  # (B, S, A, T)
        per_token = codes.permute(0, 2, 3, 1)[batch.agent_mask]  # (agents, T, S)
        used = torch.nn.functional.one_hot(per_token, model.diffusion.num_classes + 1).amax(-2)
        return codes, used.sum(-1).float().mean()

    default, spread = distinct_codes(1.0)
    assert torch.equal(default, distinct_codes(1.0)[0])
    assert distinct_codes(1e-4)[1] < 0.75 * spread
    model.sample_temperature = 1.0
    assert ForecastPredictor(model).params().get("temperature") is None
    model.sample_temperature = 0.5
    assert ForecastPredictor(model).params()["temperature"] == 0.5


def _speeds(past, mask):
    from lrvq.data.stats import scene_step_length

    return scene_step_length(past, mask)


def test_shrink_fast_scenes_moves_only_scenes_above_the_cap_and_is_undone_exactly():
    from lrvq.models.lrvq import shrink_fast_scenes

    batch = _batch(6, seed=3)
    past, mask = batch.past * torch.tensor([1.0, 4.0, 1.0, 6.0, 0.5, 3.0])[:, None, None, None], batch.agent_mask
    speed = _speeds(past, mask)
    cap = float(speed.median())
    shrunk, back = shrink_fast_scenes(past, mask, cap)
    fast = speed > cap
    assert fast.any() and (~fast).any()
    assert torch.equal(shrunk[~fast], past[~fast])  # slower scenes: bit for bit
    torch.testing.assert_close(_speeds(shrunk, mask)[fast], torch.full((int(fast.sum()),), cap))
    # each scene's centre stays put; the undo maps the shrunk past back onto the past
    m = mask[..., None].float()
    centre = lambda p: (p[:, :, -1] * m).sum(1) / m.sum(1)  # noqa: E731
    torch.testing.assert_close(centre(shrunk), centre(past))
    idx = torch.arange(len(past))
    undone = back(shrunk[:, :, None], idx)[:, :, 0]  # (B, A, 1, Tp, 2): a forecast-shaped tensor
    torch.testing.assert_close(undone[mask], past[mask], atol=1e-5, rtol=0)
    same, back_none = shrink_fast_scenes(past, mask, None)
    assert same is past and back_none(past, idx) is past


def test_a_speed_cap_forecasts_fast_scenes_as_their_shrunk_copies_and_leaves_the_rest():
    """With a cap, a fast scene's forecasts are the stretched-back forecasts of the scene shrunk to the
    cap (same per-scene seeds); a scene below the cap gets the forecasts it gets without one."""
    from lrvq.models.lrvq import shrink_fast_scenes
    from lrvq.rng import SceneRNG

    model = _model().eval()
    batch = _batch(4, seed=5)
    past = batch.past * torch.tensor([1.0, 5.0, 1.0, 5.0])[:, None, None, None]
    mask = batch.agent_mask
    speed = _speeds(past, mask)
    cap = float(speed[[0, 2]].max()) * 1.01  # scenes 1 and 3 are above it, 0 and 2 below

    def run(p, cap):
        model.speed_cap = cap
        rng = SceneRNG.from_keys(7, range(len(p)))
        return model.forecast(p, mask, k=2, num_samples=5, select="kmeans", steps=2, generator=rng)

    plain, capped = run(past, None), run(past, cap)
    shrunk, back = shrink_fast_scenes(past, mask, cap)
    by_hand = back(run(shrunk, None), torch.arange(4))
    slow, fast = mask.clone(), mask.clone()
    slow[[1, 3]] = False
    fast[[0, 2]] = False
    assert torch.equal(capped[slow], plain[slow])
    torch.testing.assert_close(capped[fast], by_hand[fast], atol=1e-4, rtol=0)
    assert not torch.allclose(capped[fast], plain[fast])
    assert (capped[~mask] == 0).all()  # padding stays zero
    model.speed_cap = None


def _guided_model(seed=0):
    torch.manual_seed(seed)
    cfg = tiny_config("prior.context_dropout=0.5")
    vq = VQVAE(cfg.model, INFO.past_len, INFO.future_len, INFO.scale)
    return LRVQ(vq, cfg.prior, 1.0)


def test_context_dropout_trains_the_null_memory_and_only_in_training():
    """A training forward drops whole scenes' contexts (seeded by the generator), so the null
    memory gets a gradient; in eval mode (validation loss) nothing is dropped."""
    model, batch = _guided_model().train(), _batch(8)
    out = model(batch, generator=torch.Generator().manual_seed(0))
    out["loss"].backward()
    assert model.denoiser.null_context.grad is not None and model.denoiser.null_context.grad.abs().sum() > 0
    model.eval()
    t = torch.full((8,), 5)
    a = model(batch, t=t, generator=torch.Generator().manual_seed(1))["loss"]
    model.context_dropout = 0.0
    assert torch.equal(a, model(batch, t=t, generator=torch.Generator().manual_seed(1))["loss"])


def test_guidance_one_is_the_plain_chain_zero_ignores_the_past_and_others_differ():
    """g = 1 is the conditional chain bit for bit (no second pass); g = 0 samples the
    unconditional prior, whose codes do not depend on the past; g = 2 is another chain from the
    same seed; the results' params record g; a prior without a null memory cannot be guided."""
    model, batch = _guided_model().eval(), _batch()

    def codes(g, past=batch.past):
        model.guidance = g
        return model.sample_codes(past, batch.agent_mask, 6, steps=4, generator=torch.Generator().manual_seed(3))[0]

    calls = []
    forward = model.denoiser.forward_samples
    model.denoiser.forward_samples = lambda x, *a: calls.append(1) or forward(x, *a)
    plain = codes(1.0)
    assert len(calls) == 4  # one denoiser pass per reverse step
    model.denoiser.forward_samples = forward
    moved = batch.past + 0.5 * torch.randn(batch.past.shape, generator=torch.Generator().manual_seed(4))
    assert not torch.equal(plain, codes(1.0, moved))
    assert torch.equal(codes(0.0), codes(0.0, moved))
    assert not torch.equal(plain, codes(2.0))
    assert ForecastPredictor(model).params()["guidance"] == 2.0
    model.guidance = 1.0
    assert "guidance" not in ForecastPredictor(model).params()
    unguidable = _model().eval()
    unguidable.guidance = 2.0
    with pytest.raises(ValueError, match="context dropout"):
        unguidable.sample_codes(batch.past, batch.agent_mask, 2, steps=2)
