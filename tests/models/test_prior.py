"""CodeDenoiser: the stage-2 network (x0 logits of the code tokens)."""

import torch

from lrvq.models.blocks import AgentLayout
from lrvq.models.prior import CodeDenoiser
from tests.synthetic import tiny_config

torch.set_num_threads(1)

C, T, TP, D_CTX = 8, 5, 4, 12


def _net(seed=0):
    torch.manual_seed(seed)
    return CodeDenoiser(C, T, D_CTX, tiny_config("prior.dropout=0.0").prior)


def _inputs(seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = torch.tensor([[1, 1, 0], [1, 0, 0], [1, 1, 1]], dtype=torch.bool)
    x_t = torch.randint(0, C + 1, (3, 3, T), generator=g)  # C is [MASK]
    t = torch.tensor([1, 5, 10])
    h = torch.randn(3, 3, TP, D_CTX, generator=g)
    return x_t, t, h, mask


def _perturb_modulations(net, seed=1):
    """adaLN starts as the identity (zero-init); give it weights so that t matters."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in net.named_parameters():
            if "modulation" in name:
                p.copy_(torch.randn(p.shape, generator=g) * 0.5)


def test_output_is_logits_per_agent_and_step():
    net = _net().eval()
    x_t, t, h, mask = _inputs()
    logits = net(x_t, t, h, mask)
    assert logits.shape == (3, 3, T, C)
    assert torch.isfinite(logits).all()
    assert (logits[~mask] == 0).all()  # padded agents are zero-filled


def test_padded_agents_do_not_influence_real_ones():
    net = _net().eval()
    _perturb_modulations(net)
    x_t, t, h, mask = _inputs()
    ref = net(x_t, t, h, mask)
    g = torch.Generator().manual_seed(7)
    x2, h2 = x_t.clone(), h.clone()
    x2[~mask] = torch.randint(0, C + 1, x2[~mask].shape, generator=g)
    h2[~mask] = torch.randn(h2[~mask].shape, generator=g) * 10
    out = net(x2, t, h2, mask)
    assert torch.allclose(ref[mask], out[mask], atol=1e-5)
    # ... whereas a real neighbour does influence them (the social attention is live)
    x3 = x_t.clone()
    x3[2, 2] = (x3[2, 2] + 1) % (C + 1)
    assert not torch.allclose(net(x3, t, h, mask)[2, 0], ref[2, 0], atol=1e-5)


def test_step_changes_the_output_once_adaln_is_nonzero():
    net = _net().eval()
    x_t, _, h, mask = _inputs()
    t1, t2 = torch.full((3,), 1), torch.full((3,), 9)
    # zero-initialised modulation: the step does not enter at all yet
    assert torch.allclose(net(x_t, t1, h, mask), net(x_t, t2, h, mask), atol=1e-6)
    _perturb_modulations(net)
    a, b = net(x_t, t1, h, mask), net(x_t, t2, h, mask)
    assert not torch.allclose(a[mask], b[mask], atol=1e-4)


def test_step_matters_after_a_few_training_steps():
    net = _net().train()
    x_t, _, h, mask = _inputs()
    target = torch.randint(0, C, x_t.shape, generator=torch.Generator().manual_seed(3))
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    for i in range(3):
        t = torch.tensor([1 + i, 4, 10 - i])
        loss = torch.nn.functional.cross_entropy(net(x_t, t, h, mask)[mask].reshape(-1, C), target[mask].reshape(-1))
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    a = net(x_t, torch.full((3,), 1), h, mask)
    b = net(x_t, torch.full((3,), 9), h, mask)
    assert not torch.allclose(a[mask], b[mask], atol=1e-5)


def test_gradients_reach_token_embedding_and_context():
    net = _net().train()
    x_t, t, h, mask = _inputs()
    net(x_t, t, h, mask)[mask].logsumexp(-1).sum().backward()
    grad = net.token.weight.grad
    assert grad is not None and grad.abs().sum() > 0
    used = torch.unique(x_t[mask])
    unused = torch.tensor([i for i in range(C + 1) if i not in used.tolist()], dtype=torch.long)
    assert (grad[used].abs().sum(1) > 0).all()
    if len(unused):  # tokens only present on padded agents get no gradient
        assert (grad[unused] == 0).all()
    assert net.context[0].weight.grad.abs().sum() > 0
    assert net.head.weight.grad.abs().sum() > 0


def test_sampling_form_equals_the_packed_form():
    """forward_samples (agent-major rows, folded context, one step vector, unpadded social
    attention) computes the same logits as forward_packed on the same guesses, for scenes of
    1, 2 and 8 agents (both social-attention paths) and gaps in the mask."""
    net = _net().eval()
    _perturb_modulations(net)
    g = torch.Generator().manual_seed(3)
    mask = torch.zeros(4, 8, dtype=torch.bool)
    mask[0, [0, 2]] = True
    mask[1, 0] = True
    mask[2] = True
    mask[3, [1, 3]] = True
    layout = AgentLayout(mask)
    h = torch.randn(layout.N, TP, D_CTX, generator=g)
    S = 3
    rep, source = layout.repeat(S, agent_major=True)
    x_t = torch.randint(0, C + 1, (rep.N, T), generator=g)
    reference = net.forward_packed(x_t, torch.full((rep.N,), 7), h, rep, memory_index=source)
    with torch.no_grad():
        fast = net.forward_samples(x_t, 7, net.fold_context(h.index_select(0, source[::S])), rep)
    assert torch.allclose(fast, reference, atol=1e-5), (fast - reference).abs().max()


def test_a_dropped_context_is_the_null_memory_whatever_the_past():
    """With prior.context_dropout > 0 the denoiser holds a learned null memory: a scene whose
    context is dropped gets the same logits whatever its past (the unconditional prior), the
    others still depend on theirs; without context dropout there is no null memory (older
    checkpoints load unchanged) and asking for it is refused."""
    import pytest

    torch.manual_seed(0)
    net = CodeDenoiser(C, T, D_CTX, tiny_config("prior.dropout=0.0", "prior.context_dropout=0.1").prior).eval()
    assert net.has_null_context and "null_context" in net.state_dict()
    x_t, t, h, mask = _inputs()
    drop = torch.tensor([True, False, True])
    other = h + 3 * torch.randn(h.shape, generator=torch.Generator().manual_seed(5))
    a, b = net(x_t, t, h, mask, drop_context=drop), net(x_t, t, other, mask, drop_context=drop)
    assert torch.allclose(a[0][mask[0]], b[0][mask[0]], atol=1e-6) and torch.allclose(a[2], b[2], atol=1e-6)
    assert not torch.allclose(a[1][mask[1]], b[1][mask[1]], atol=1e-4)
    assert torch.equal(a[1], net(x_t, t, h, mask)[1])  # a kept context is the plain forward
    plain = _net()
    assert not plain.has_null_context and "null_context" not in plain.state_dict()
    with pytest.raises(ValueError, match="context dropout"):
        plain.fold_context(h[mask], null=True)
