import itertools

import pytest
import torch

from lrvq.diffusion import MaskAndReplaceDiffusion, index_to_log_onehot

C, PSI = 4, 10
K = C + 1


@pytest.fixture(params=["linear", "cosine"])
def diff(request):
    return MaskAndReplaceDiffusion(C, PSI, schedule=request.param)


def one_step_matrix(d, t):
    """Q_t[i, j] = q(x_t=j | x_{t-1}=i) built from the per-step alpha/beta/gamma only."""
    a, b, g = (float(v[t]) for v in (d.alpha, d.beta, d.gamma))
    Q = torch.zeros(K, K, dtype=torch.float64)
    Q[:C, :C] = a * torch.eye(C, dtype=torch.float64) + b / C
    Q[:C, C] = g
    Q[C, C] = 1.0
    return Q


def cum_matrix(d, s, t):
    M = torch.eye(K, dtype=torch.float64)
    for k in range(s + 1, t + 1):
        M = M @ one_step_matrix(d, k)
    return M


def all_states():
    return torch.arange(K)


def test_schedule_endpoints_and_steps_sum_to_one(diff):
    assert diff.alpha_bar[1] == pytest.approx(0.99999)
    assert diff.alpha_bar[PSI] == pytest.approx(0.000009)
    assert diff.gamma_bar[1] == pytest.approx(0.000009)
    assert diff.gamma_bar[PSI] == pytest.approx(0.99999)
    s = diff.alpha + diff.beta + diff.gamma
    assert torch.allclose(s, torch.ones_like(s))
    assert (diff.beta >= 0).all() and (diff.alpha <= 1).all()
    assert (diff.alpha_bar[1:] < diff.alpha_bar[:-1]).all()


def test_q_xt_given_x0_matches_matrix_product(diff):
    log_x0 = index_to_log_onehot(all_states(), K).double()
    for t in [1, 2, 5, PSI]:
        got = diff.q_xt_given_x0(log_x0, t).exp()
        assert torch.allclose(got.sum(-1), torch.ones(K, dtype=torch.float64), atol=1e-9)
        assert torch.allclose(got, cum_matrix(diff, 0, t), atol=1e-9)
        # and equals repeated application of the one-step transition
        rep = log_x0
        for k in range(1, t + 1):
            rep = diff.q_xt_given_xtm1(rep, k)
        assert torch.allclose(rep.exp(), got, atol=1e-9)
        assert torch.allclose(diff.transition_matrix(0, t), got, atol=1e-9)


def test_one_step_sums_to_one_and_mask_absorbing(diff):
    log_x = index_to_log_onehot(all_states(), K).double()
    for t in range(1, PSI + 1):
        q = diff.q_xt_given_xtm1(log_x, t).exp()
        assert torch.allclose(q.sum(-1), torch.ones(K, dtype=torch.float64), atol=1e-9)
        assert q[C, C] == pytest.approx(1.0, abs=1e-12)
        assert torch.allclose(q, one_step_matrix(diff, t), atol=1e-9)
    q = diff.q_xt_given_x0(log_x, PSI).exp()
    assert q[C, C] == pytest.approx(1.0, abs=1e-12)


def test_default_schedules_valid():
    for sched in ["linear", "cosine"]:
        d = MaskAndReplaceDiffusion(16, 100, schedule=sched)
        assert (d.beta >= 0).all() and (d.gamma >= 0).all()
        assert torch.allclose(d.alpha_bar + d.beta_bar + d.gamma_bar, torch.ones(101, dtype=torch.float64))


def test_q_sample_extremes():
    d = MaskAndReplaceDiffusion(16, 100)
    g = torch.Generator().manual_seed(0)
    x0 = torch.randint(0, 16, (64, 200), generator=g)
    xT = d.q_sample(x0, 100, generator=g)
    assert (xT == 16).float().mean() > 0.99
    x1 = d.q_sample(x0, 1, generator=g)
    assert (x1 == x0).float().mean() > 0.999
    # per-batch t with shape (B,)
    t = torch.tensor([1] * 32 + [100] * 32)
    xt = d.q_sample(x0, t, generator=g)
    assert (xt[:32] == x0[:32]).float().mean() > 0.999
    assert (xt[32:] == 16).float().mean() > 0.99


def brute_posterior(d, x0_probs, xt, s, t):
    """sum_x0 p(x0) q(x_s|x0) q(x_t|x_s) / q(x_t|x0), by explicit matrices."""
    A = d.transition_matrix(0, s)
    B = d.transition_matrix(s, t)
    Mt = d.transition_matrix(0, t)
    out = torch.zeros(K, dtype=torch.float64)
    for i in range(C):
        if x0_probs[i] == 0:
            continue
        joint = A[i] * B[:, xt]
        out += x0_probs[i] * joint / Mt[i, xt]
    return out


def test_posterior_matches_bayes_bruteforce(diff):
    g = torch.Generator().manual_seed(1)
    for t, xt, i in itertools.product([1, 2, 6, PSI], range(K), range(C)):
        x0 = torch.zeros(C, dtype=torch.float64)
        x0[i] = 1
        ref = brute_posterior(diff, x0, xt, t - 1, t)
        if ref.sum() == 0:  # impossible (x0, x_t) pair, cannot happen here: all have mass
            continue
        got = diff.q_posterior(index_to_log_onehot(torch.tensor(i), K).double(), torch.tensor(xt), t).exp()
        assert got.sum() == pytest.approx(1.0, abs=1e-9)
        assert torch.allclose(got, ref / ref.sum(), atol=1e-7), (t, xt, i)
    # soft x0 (p_posterior) and multi-step posteriors
    for t, s, xt in itertools.product([2, 5, PSI], [0, 1, 3], range(K)):
        if s >= t:
            continue
        p = torch.rand(C, generator=g, dtype=torch.float64)
        p /= p.sum()
        ref = brute_posterior(diff, p, xt, s, t)
        got = diff.reverse_distribution(p.log(), torch.tensor(xt), t, s).exp()
        assert got.sum() == pytest.approx(1.0, abs=1e-9)
        assert torch.allclose(got, ref, atol=1e-7), (t, s, xt)
        if s == t - 1:
            pp = diff.p_posterior(p.log(), torch.tensor(xt), t).exp()
            assert torch.allclose(pp, ref, atol=1e-7)


def test_posterior_batched_float32_sums_to_one():
    d = MaskAndReplaceDiffusion(16, 100)
    g = torch.Generator().manual_seed(2)
    B, A, T = 6, 3, 5
    x0 = torch.randint(0, 16, (B, A, T), generator=g)
    t = torch.randint(1, 101, (B,), generator=g)
    xt = d.q_sample(x0, t, generator=g)
    logits = torch.randn(B, A, T, 16, generator=g)
    for lp in [d.p_posterior(logits, xt, t), d.q_posterior(index_to_log_onehot(x0, 17), xt, t),
               d.reverse_distribution(logits, xt, t, (t - 7).clamp_min(0)),
               d.q_xt_given_x0(index_to_log_onehot(x0, 17), t)]:
        assert lp.shape == (B, A, T, 17)
        assert torch.allclose(lp.exp().sum(-1), torch.ones(B, A, T), atol=1e-4)


def test_multistep_mask_absorbing_and_skip_equals_one_step(diff):
    logits = torch.randn(K, C, dtype=torch.float64)
    xt = all_states()
    for t in [2, 5, PSI]:
        one = diff.p_posterior(logits, xt, t)
        skip = diff.reverse_distribution(logits, xt, t, t - 1)
        assert torch.allclose(one, skip)
        # forward from MASK stays MASK over any span
        assert diff.transition_matrix(1, t)[C, C] == 1.0
        # reverse: a real x_t can never come from a MASK x_{t_prev}
        for s in range(1, t):
            lp = diff.reverse_distribution(logits, xt, t, s).exp()
            assert torch.all(lp[:C, C] < 1e-20)


def test_reverse_step_last_never_mask_and_timesteps():
    d = MaskAndReplaceDiffusion(8, 100)
    ts = d.timesteps(10)
    assert ts[0] == 100 and ts[-1] == 0 and len(ts) == 11
    assert (ts[1:] < ts[:-1]).all()
    assert torch.equal(d.timesteps(), torch.arange(100, -1, -1))
    g = torch.Generator().manual_seed(3)
    x = torch.full((4, 50), 8)
    for t, tp in zip(ts[:-1].tolist(), ts[1:].tolist()):
        logits = torch.randn(4, 50, 8, generator=g)
        x = d.reverse_step(logits, x, t, tp, generator=g)
    assert (x < 8).all()
    x2 = d.reverse_step(torch.randn(4, 50, 9, generator=g), torch.full((4, 50), 8), 3, 0, greedy_last=True)
    assert (x2 < 8).all()


def test_reverse_step_sharp_prediction_recovers_x0():
    d = MaskAndReplaceDiffusion(8, 100)
    g = torch.Generator().manual_seed(4)
    x0 = torch.randint(0, 8, (3, 40), generator=g)
    logits = 30.0 * torch.nn.functional.one_hot(x0, 8).float()
    x = torch.full_like(x0, 8)
    ts = d.timesteps(20)
    for t, tp in zip(ts[:-1].tolist(), ts[1:].tolist()):
        x = d.reverse_step(logits, x, t, tp, generator=g)
    assert torch.equal(x, x0)


def test_loss_properties():
    d = MaskAndReplaceDiffusion(16, 100)
    g = torch.Generator().manual_seed(5)
    B, L = 8, 12
    x0 = torch.randint(0, 16, (B, L), generator=g)
    t = torch.tensor([1, 2, 10, 50, 99, 100, 1, 30])
    xt = d.q_sample(x0, t, generator=g)
    logits = torch.randn(B, L, 16, generator=g, requires_grad=True)
    per = d.loss(logits, x0, xt, t, reduction="none")
    assert per.shape == (B, L) and torch.isfinite(per).all() and (per >= -1e-5).all()
    vb, ce = d.loss_terms(logits, x0, xt, t)
    assert (vb >= -1e-5).all() and (ce >= 0).all()
    loss = d.loss(logits, x0, xt, t)
    loss.backward()
    assert logits.grad is not None and torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0
    # a perfect prediction: KL ~ 0 for t > 1, NLL ~ 0 at t == 1
    perfect = 40.0 * torch.nn.functional.one_hot(x0, 16).float()
    vb, ce = d.loss_terms(perfect, x0, xt, t)
    assert vb.abs().max() < 1e-4 and ce.max() < 1e-4
    # padded tokens are excluded
    w = torch.ones(B, L)
    w[:, 6:] = 0
    m1 = d.loss(logits, x0, xt, t, weight=w)
    m2 = d.loss(logits[:, :6], x0[:, :6], xt[:, :6], t)
    assert m1.item() == pytest.approx(m2.item(), rel=1e-5)
    assert torch.all(d.loss(logits, x0, xt, t, weight=w, reduction="none")[:, 6:] == 0)
    # prefix-shaped weights (one per batch element) broadcast over the tokens
    wb = torch.tensor([1.0, 1, 1, 1, 0, 0, 0, 0])
    ref = d.loss(logits[:4], x0[:4], xt[:4], t[:4]).item()
    assert d.loss(logits, x0, xt, t, weight=wb).item() == pytest.approx(ref, rel=1e-5)
    # aux weight only on t > 1, adaptive variant finite
    no_aux = d.loss(logits, x0, xt, t, aux_weight=0.0, reduction="none")
    assert torch.allclose(no_aux[t == 1], per[t == 1])
    assert torch.isfinite(d.loss(logits, x0, xt, t, adaptive_aux=True))
