import torch

from lrvq.models.blocks import (
    AgentLayout,
    CrossAttentionBlock,
    SocialTemporalBlock,
    TemporalEncoding,
    sinusoidal_encoding,
)

torch.set_num_threads(1)


def _mask():
    return torch.tensor([[1, 1, 0, 0], [1, 0, 0, 0], [1, 1, 1, 1]], dtype=torch.bool)


def test_layout_pack_unpack_roundtrip():
    mask = _mask()
    lay = AgentLayout(mask)
    x = torch.randn(3, 4, 5, 2)
    p = lay.pack(x)
    assert p.shape == (7, 5, 2)
    back = lay.unpack(p)
    assert torch.equal(back[mask], x[mask])
    assert torch.all(back[~mask] == 0)
    rep, src = lay.repeat(3)
    assert rep.N == 3 * lay.N and rep.B == 9
    xr = x.unsqueeze(1).expand(3, 3, 4, 5, 2).reshape(9, 4, 5, 2)
    assert torch.equal(rep.pack(xr), p[src])


def test_block_shapes_and_padding_does_not_leak():
    torch.manual_seed(0)
    block = SocialTemporalBlock(16, 4, 32, dropout=0.1).eval()
    mask = _mask()
    x = torch.randn(3, 4, 6, 16)
    y = block(x, mask)
    assert y.shape == x.shape and torch.isfinite(y).all()
    x2 = x.clone()
    x2[~mask] = torch.randn_like(x2[~mask]) * 100
    y2 = block(x2, mask)
    assert torch.allclose(y[mask], y2[mask], atol=1e-5)
    # packed call equals dense call
    lay = AgentLayout(mask)
    assert torch.allclose(lay.pack(y), block(lay.pack(x), lay), atol=1e-6)


def test_block_social_attention_mixes_agents():
    torch.manual_seed(0)
    block = SocialTemporalBlock(16, 4, 32).eval()
    mask = torch.ones(1, 2, dtype=torch.bool)
    x = torch.randn(1, 2, 5, 16)
    y = block(x, mask)
    x2 = x.clone()
    x2[0, 1] += torch.randn(5, 16)
    assert not torch.allclose(block(x2, mask)[0, 0], y[0, 0])
    # without social attention agents are independent
    solo = SocialTemporalBlock(16, 4, 32, social=False).eval()
    assert torch.allclose(solo(x2, mask)[0, 0], solo(x, mask)[0, 0], atol=1e-6)


def test_single_agent_scene_and_all_padded_scene_are_finite():
    block = SocialTemporalBlock(8, 2, 16)
    mask = torch.tensor([[True, False], [False, False]])
    x = torch.randn(2, 2, 3, 8, requires_grad=True)
    y = block(x, mask)
    y.sum().backward()
    assert torch.isfinite(y).all() and torch.isfinite(x.grad).all()
    y1 = block(torch.randn(2, 1, 3, 8), torch.ones(2, 1, dtype=torch.bool))
    assert y1.shape == (2, 1, 3, 8)


def test_adaln_conditioning():
    torch.manual_seed(0)
    block = SocialTemporalBlock(8, 2, 16, cond_dim=5).eval()
    mask = _mask()
    x = torch.randn(3, 4, 6, 8)
    c = torch.randn(3, 5)
    plain = block(x, mask, c)  # zero-initialised modulation: cond has no effect yet
    torch.nn.init.normal_(block.modulation.proj[1].weight)
    y1 = block(x, mask, c)
    y2 = block(x, mask, c + 1)
    assert not torch.allclose(y1[mask], y2[mask])
    assert torch.isfinite(plain).all()
    y3 = block(x, mask, c[:, None].expand(3, 4, 5))  # per-agent form of the same cond
    assert torch.allclose(y1, y3, atol=1e-6)
    cross = CrossAttentionBlock(8, 2, 16, cond_dim=5)
    mem = torch.randn(3, 4, 7, 8)
    assert cross(x, mem, c).shape == x.shape


def test_cross_attention_memory_index_matches_repeat():
    torch.manual_seed(0)
    cross = CrossAttentionBlock(8, 2, 16).eval()
    mem = torch.randn(3, 7, 8)
    idx = torch.tensor([0, 0, 2, 1, 2])
    x = torch.randn(5, 4, 8)
    assert torch.allclose(cross(x, mem, memory_index=idx), cross(x, mem[idx]), atol=1e-6)
    # per-agent: changing agent 1's memory does not change agent 0's output
    xd = torch.randn(1, 2, 4, 8)
    md = torch.randn(1, 2, 7, 8)
    md2 = md.clone()
    md2[0, 1] += torch.randn(7, 8)
    assert torch.allclose(cross(xd, md)[0, 0], cross(xd, md2)[0, 0], atol=1e-6)


def test_positional_encodings():
    pe = sinusoidal_encoding(10, 8)
    assert pe.shape == (10, 8)
    enc = TemporalEncoding(8, 10, "sinusoidal")
    x = torch.zeros(2, 3, 6, 8)
    assert torch.allclose(enc(x)[0, 0], pe[:6])
    learned = TemporalEncoding(8, 10)
    assert any(p.requires_grad for p in learned.parameters())


def test_block_equals_per_scene_reference():
    """Each scene computed alone (no padding) gives the same outputs as the padded batch."""
    torch.manual_seed(0)
    block = SocialTemporalBlock(16, 4, 32, dropout=0.1).eval()
    for mask in (
        torch.tensor([[1, 1, 0, 0], [1, 0, 0, 0], [1, 1, 1, 1], [0, 1, 0, 1]], dtype=torch.bool),
        torch.tensor([[1, 1, 0], [1, 1, 1]], dtype=torch.bool),  # all scenes social, padding
        torch.tensor([[1, 0], [1, 0]], dtype=torch.bool),  # only lone agents
    ):
        B, A = mask.shape
        x = torch.randn(B, A, 6, 16)
        y = block(x, mask)
        for b in range(B):
            real = mask[b].nonzero().squeeze(1)
            ref = block(x[b : b + 1, real], torch.ones(1, len(real), dtype=torch.bool))
            assert torch.allclose(y[b, real], ref[0], atol=1e-5)


def test_agent_major_repeat_groups_samples_and_sorts_scenes_by_agent_count():
    mask = torch.tensor([[1, 1, 1, 0], [1, 0, 0, 0], [1, 0, 1, 0]], dtype=torch.bool)
    lay = AgentLayout(mask)
    S = 2
    rep, src = lay.repeat(S, agent_major=True)
    x = torch.randn(3, 4, 5)
    xr = x.unsqueeze(1).expand(3, S, 4, 5).reshape(6, 4, 5)
    packed = rep.pack(xr)
    assert torch.equal(packed, lay.pack(x)[src])  # source: the same agent in the original packing
    assert torch.equal(rep.unpack(packed)[rep.agent_mask], xr[rep.agent_mask])
    # the S copies of an agent are adjacent; scenes come by agent count 1, 2, 3
    assert torch.equal(src[::S], src[1::S])
    assert rep.sample_blocks == (S, [(0, 2, 1), (2, 6, 2), (6, 12, 3)])
    # the generic (padded) social attention works on this order too
    torch.manual_seed(0)
    block = SocialTemporalBlock(16, 4, 32).eval()
    y = torch.randn(3, 4, 6, 16)
    yr = y.unsqueeze(1).expand(3, S, 4, 6, 16).reshape(6, 4, 6, 16)
    row_major, _ = lay.repeat(S)
    expected = row_major.unpack(block(row_major.pack(yr), row_major))
    got = rep.unpack(block(rep.pack(yr), rep))  # grad enabled: padded path
    with torch.no_grad():
        sliced = rep.unpack(block(rep.pack(yr), rep))  # per agent-count slices
    assert torch.allclose(got, expected, atol=1e-5) and torch.allclose(sliced, expected, atol=1e-5)


def test_lone_agents_attention_folds_into_one_linear():
    """An agent alone in its scene gets out(value(x)); without gradients it is computed as one
    folded Linear, which must equal the two projections."""
    torch.manual_seed(0)
    block = SocialTemporalBlock(16, 4, 32).eval()
    mask = torch.tensor([[1, 0], [1, 0], [0, 1]], dtype=torch.bool)  # every agent alone
    x = torch.randn(3, 2, 6, 16)
    expected = block(x, mask)  # grad enabled: value then output projection
    with torch.no_grad():
        got = block(x, mask)
    assert torch.allclose(got[mask], expected[mask], atol=1e-5)
    att = block.social
    w, b = att._value_out()
    v = torch.nn.functional.linear(x[mask], att.qkv.weight[32:], att.qkv.bias[32:])
    assert torch.allclose(torch.nn.functional.linear(x[mask], w, b), att.out(v), atol=1e-5)
