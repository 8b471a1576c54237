import math

import pytest
import torch

from lrvq.models.blocks import AgentLayout
from lrvq.models.codebooks import (
    FullRankCodebook,
    LowRankCodebook,
    StaticCodebook,
    codebook_usage,
    lambda_xi,
    lookup,
    quantize,
)

torch.set_num_threads(1)

C, D, d = 6, 4, 16


def _books():
    return {
        "static": StaticCodebook(C, D),
        "full_rank": FullRankCodebook(C, D, d, 4, 32),
        "low_rank": LowRankCodebook(C, D, 3, d, 4, 32),
    }


def _ctx():
    torch.manual_seed(1)
    mask = torch.tensor([[1, 1, 0], [1, 0, 0]], dtype=torch.bool)
    return torch.randn(2, 3, 5, d), mask


@pytest.mark.parametrize("kind", ["static", "full_rank", "low_rank"])
def test_shapes_and_gradients(kind):
    torch.manual_seed(0)
    book = _books()[kind]
    h, mask = _ctx()
    e = book(h, mask, 0.5)
    assert e.shape == (2, 3, C, D)
    (e[mask] ** 2).sum().backward()
    for name, p in book.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    # packed form
    lay = AgentLayout(mask)
    assert torch.allclose(book(lay.pack(h), lay, 0.5), e[mask], atol=1e-6)


@pytest.mark.parametrize("kind", ["static", "full_rank", "low_rank"])
def test_conditioning_on_context(kind):
    torch.manual_seed(0)
    book = _books()[kind].eval()
    h, mask = _ctx()
    e1 = book(h, mask, 1.0)
    e2 = book(h + torch.randn_like(h), mask, 1.0)
    changed = not torch.allclose(e1[mask], e2[mask])
    assert changed == (kind != "static")


def test_low_rank_structure():
    torch.manual_seed(0)
    book = LowRankCodebook(C, D, 3, d, 4, 32)
    h, mask = _ctx()
    e0 = book(h, mask, 0.0)
    static = torch.nn.functional.normalize(book.weight, dim=-1)
    assert torch.allclose(e0[mask], static.expand(3, C, D), atol=1e-6)
    lay = AgentLayout(mask)
    xi = book.instance(lay.pack(h), lay)
    assert xi.shape == (3, C, D)
    # rank of the instance part is at most r
    assert torch.linalg.matrix_rank(xi[0]) <= 3
    e1 = book(h, mask, 1.0)[mask]
    assert torch.allclose(e1, static + torch.nn.functional.normalize(xi, dim=-1), atol=1e-5)


def test_lambda_ramp():
    assert lambda_xi(0.0) == 0.0
    assert lambda_xi(0.5) == pytest.approx(0.5)
    assert lambda_xi(1.0) == pytest.approx(1.0)
    assert lambda_xi(2.0) == pytest.approx(1.0) and lambda_xi(-1) == 0.0
    assert lambda_xi(0.25) == pytest.approx(0.5 * (1 - math.cos(math.pi / 4)))
    assert float(lambda_xi(torch.tensor(0.5))) == pytest.approx(0.5)


def test_quantize_nearest_and_losses():
    torch.manual_seed(0)
    z = torch.randn(2, 3, 7, D)
    e = torch.randn(2, 3, C, D)
    mask = torch.tensor([[1, 1, 0], [1, 0, 0]], dtype=torch.bool)
    zq, codes, emb, com = quantize(z, e, mask)
    brute = torch.cdist(z.reshape(6, 7, D), e.reshape(6, C, D)).argmin(-1).reshape(2, 3, 7)
    assert torch.equal(codes, brute)
    assert torch.allclose(zq, lookup(codes, e))
    ref = ((z - lookup(codes, e)) ** 2)[mask].mean()
    assert torch.allclose(emb, ref) and torch.allclose(com, ref)
    # padded agents do not count
    z2 = z.clone()
    z2[~mask] += 100
    assert torch.allclose(quantize(z2, e, mask)[2], emb)


def test_straight_through_and_loss_gradients():
    torch.manual_seed(0)
    z = torch.randn(1, 2, 5, D, requires_grad=True)
    e = torch.randn(1, 2, C, D, requires_grad=True)
    zq, _, emb, com = quantize(z, e)
    zq.sum().backward(retain_graph=True)
    assert torch.allclose(z.grad, torch.ones_like(z))
    assert e.grad is None or e.grad.abs().sum() == 0
    z.grad = None
    emb.backward(retain_graph=True)
    assert z.grad is None or z.grad.abs().sum() == 0
    assert e.grad.abs().sum() > 0
    e.grad = None
    com.backward()
    assert z.grad.abs().sum() > 0 and (e.grad is None or e.grad.abs().sum() == 0)


def test_static_expanded_codebook_quantizes():
    book = StaticCodebook(C, D)
    h, mask = _ctx()
    e = book(h, mask)
    z = torch.randn(2, 3, 4, D)
    _, codes, _, _ = quantize(z, e, mask)
    brute = torch.cdist(z.reshape(-1, D), book.table()).argmin(-1).reshape(2, 3, 4)
    assert torch.equal(codes, brute)


def test_static_codebook_rows_are_l2_normalised_like_low_rank_at_lambda_zero():
    """The paper's static baseline is the low-rank codebook with the instance part off."""
    h, mask = _ctx()
    static = StaticCodebook(C, D)
    assert torch.allclose(static(h, mask).norm(dim=-1), torch.ones(2, 3, C), atol=1e-5)
    low = LowRankCodebook(C, D, 2, h.shape[-1], 4, 16)
    low.weight.data.copy_(static.weight.data)
    assert torch.allclose(low(h, mask, 0.0)[mask], static(h, mask)[mask], atol=1e-6)
    raw = StaticCodebook(C, D, l2=False)
    assert torch.equal(raw(h, mask)[0, 0], raw.weight)


def test_usage():
    codes = torch.tensor([[[0, 1], [2, 2]], [[3, 3], [0, 0]]])
    mask = torch.tensor([[True, False], [True, False]])
    u = codebook_usage(codes, mask, 4)  # real codes: 0, 1, 3, 3
    assert float(u["usage"]) == pytest.approx(0.75)
    p = torch.tensor([0.25, 0.25, 0.5])
    assert float(u["perplexity"]) == pytest.approx(float(torch.exp(-(p * p.log()).sum())))
