import pytest
import torch

from lrvq.config import ModelConfig
from lrvq.data.batch import DatasetInfo, SceneBatch
from lrvq.models.vqvae import VQVAE

torch.set_num_threads(1)

TP, T = 4, 5


def _cfg(**kw):
    base = dict(d_model=16, heads=2, mlp_dim=32, dropout=0.0, codebook_size=8, code_dim=4, rank=2)
    base.update(kw)
    return ModelConfig(**base)


def _data(seed=0):
    g = torch.Generator().manual_seed(seed)
    mask = torch.tensor([[1, 1, 0], [1, 0, 0], [1, 1, 1]], dtype=torch.bool)
    past = torch.randn(3, 3, TP, 2, generator=g).cumsum(2) * 5 + 100
    future = past[:, :, -1:] + torch.randn(3, 3, T, 2, generator=g).cumsum(2) * 5
    return past, future, mask


@pytest.mark.parametrize("kind", ["static", "full_rank", "low_rank"])
def test_forward_shapes_and_gradients(kind):
    torch.manual_seed(0)
    model = VQVAE(_cfg(codebook=kind), TP, T, scale=10.0)
    past, future, mask = _data()
    out = model((past, future, mask), 0.5)
    assert out["recon"].shape == (3, 3, T, 2)
    assert out["codes"].shape == (3, 3, T) and out["codes"].dtype == torch.long
    for k in ("loss", "recon_loss", "emb_loss", "commit_loss"):
        assert out[k].dim() == 0 and torch.isfinite(out[k])
    out["loss"].backward()
    enc = model.enc_embed.weight.grad
    assert enc is not None and enc.abs().sum() > 0  # straight-through reaches the encoder
    assert model.ctx_embed.weight.grad.abs().sum() > 0
    # the public methods compose to the same reconstruction
    model.eval()
    out = model((past, future, mask), 0.5)
    h = model.encode_context(past, mask)
    e = model.codebook(h, mask, 0.5)
    z = model.encode_future(future, past, h, mask)
    assert z.shape == (3, 3, T, 4) and e.shape == (3, 3, 8, 4)
    y = model.decode_codes(out["codes"], e, h, past, mask)
    assert torch.allclose(y[mask], out["recon"][mask], atol=1e-4)


def test_scene_batch_input_and_scale_from_config():
    info = DatasetInfo("toy", 0.4, "px", TP, T, (2.0,), scale=7.0)
    past, future, mask = _data()
    batch = SceneBatch(past, future, mask, info)
    model = VQVAE(_cfg(), TP, T, scale=info.scale)
    assert model.scale == 7.0
    assert VQVAE(_cfg(scale=3.0), TP, T, scale=info.scale).scale == 3.0
    out = model(batch, 1.0)
    assert out["recon"].shape == (3, 3, T, 2)


def test_padded_agents_do_not_influence_real_ones():
    torch.manual_seed(0)
    model = VQVAE(_cfg(dropout=0.1), TP, T, scale=10.0).eval()
    past, future, mask = _data()
    out = model((past, future, mask), 1.0)
    p2, f2 = past.clone(), future.clone()
    p2[~mask] = torch.randn_like(p2[~mask]) * 1000
    f2[~mask] = torch.randn_like(f2[~mask]) * 1000
    out2 = model((p2, f2, mask), 1.0)
    assert torch.allclose(out["recon"][mask], out2["recon"][mask], atol=1e-4)
    assert torch.equal(out["codes"][mask], out2["codes"][mask])
    for k in ("loss", "recon_loss", "emb_loss", "commit_loss"):
        assert torch.allclose(out[k], out2[k], atol=1e-6)
    # NaN padding is harmless too
    p3 = past.clone()
    p3[~mask] = float("nan")
    out3 = model((p3, future, mask), 1.0)
    assert torch.allclose(out["recon"][mask], out3["recon"][mask], atol=1e-4)
    assert torch.isfinite(out3["loss"])


def test_decode_with_sample_dimension_matches_per_sample():
    torch.manual_seed(0)
    model = VQVAE(_cfg(), TP, T, scale=10.0).eval()
    past, future, mask = _data()
    h = model.encode_context(past, mask)
    e = model.codebook(h, mask, 1.0)
    codes = torch.randint(0, 8, (3, 4, 3, T))
    y = model.decode_codes(codes, e, h, past, mask)
    assert y.shape == (3, 4, 3, T, 2)
    for s in range(4):
        ys = model.decode_codes(codes[:, s], e, h, past, mask)
        assert torch.allclose(y[:, s][mask], ys[mask], atol=1e-5)
    # padded agents sit at their last observed position
    assert torch.allclose(y[:, 0][~mask], past[:, :, -1:][~mask].expand(-1, T, 2))


@pytest.mark.parametrize("decoder_context", [True, False])
def test_sampling_decode_equals_the_training_form(decoder_context):
    """Without gradients, S samples decode agent-major (social attention per agent-count slice,
    a lone agent's attention as one folded Linear, the context folded once per agent): the same
    futures as the gathered form used with gradients, and as decoding each sample alone."""
    torch.manual_seed(0)
    model = VQVAE(_cfg(decoder_context=decoder_context), TP, T, scale=10.0).eval()
    past, future, mask = _data()  # scenes of 2, 1 and 3 agents
    h = model.encode_context(past, mask)
    e = model.codebook(h, mask, 1.0)
    codes = torch.randint(0, 8, (3, 6, 3, T))
    reference = model.decode_codes(codes, e, h, past, mask)  # grad enabled: gathered form
    with torch.no_grad():
        fast = model.decode_codes(codes, e, h, past, mask)
        alone = model.decode_codes(codes[:, 2], e, h, past, mask)
    assert torch.allclose(fast, reference, atol=1e-5)
    assert torch.allclose(fast[:, 2], alone, atol=1e-5)
    assert not torch.allclose(fast[:, 0][mask], fast[:, 1][mask])  # the samples differ


def test_encode_codes_matches_forward():
    torch.manual_seed(0)
    model = VQVAE(_cfg(), TP, T, scale=10.0).eval()
    past, future, mask = _data()
    enc = model.encode_codes(past, future, mask, 1.0)
    out = model((past, future, mask), 1.0)
    assert torch.equal(enc["codes"][mask], out["codes"][mask])


def test_overfits_single_batch():
    torch.manual_seed(0)
    model = VQVAE(_cfg(dropout=0.0), TP, T, scale=10.0)
    past, future, mask = _data()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    first = None
    for step in range(100):
        out = model((past, future, mask), min(1.0, step / 50))
        opt.zero_grad()
        out["loss"].backward()
        opt.step()
        if first is None:
            first = out["recon_loss"].item()
    last = out["recon_loss"].item()
    assert last < 0.1 * first, (first, last)


def test_results_do_not_depend_on_batching():
    torch.manual_seed(0)
    model = VQVAE(_cfg(), TP, T, scale=10.0).eval()
    past, future, mask = _data()
    out = model((past, future, mask), 1.0)
    for b in range(3):
        real = mask[b].nonzero().squeeze(1)
        one = model((past[b : b + 1, real], future[b : b + 1, real], mask[b : b + 1, real]), 1.0)
        assert torch.allclose(one["recon"][0], out["recon"][b, real], atol=1e-4)
        assert torch.equal(one["codes"][0], out["codes"][b, real])


def test_context_sees_where_neighbours_are_but_not_absolute_position():
    torch.manual_seed(0)
    model = VQVAE(_cfg(), TP, T, scale=10.0).eval()
    past, _, mask = _data()
    h = model.encode_context(past, mask)
    shifted = model.encode_context(past + torch.tensor([30.0, -7.0]), mask)
    assert torch.allclose(h, shifted, atol=1e-4)  # translating the whole scene changes nothing
    moved = past.clone()
    moved[0, 1] += torch.tensor([15.0, 0.0])  # move agent 1 of scene 0 (same own motion)
    h_moved = model.encode_context(moved, mask)
    assert not torch.allclose(h[0, 0], h_moved[0, 0], atol=1e-4)  # agent 0 notices its neighbour
    assert torch.allclose(h[1:], h_moved[1:], atol=1e-5)  # other scenes do not


def _stretched(x, centre, c):
    return centre + c * (x - centre)


def test_speed_frame_makes_fast_scenes_speed_equivariant():
    """With model.speed_frame = f, a scene faster than f and its copy stretched c times (every
    offset and speed c times larger) are seen identically: the reconstruction is stretched by c."""
    torch.manual_seed(0)
    model = VQVAE(_cfg(speed_frame=0.5), TP, T, scale=10.0).eval()
    past, future, mask = _data()  # steps of ~5 units per step: every scene is faster than f
    centre = past[:, :1, -1:]  # any point of each scene: the frame is translation invariant
    with torch.no_grad():
        out = model((past, future, mask), 1.0)
        c = 2.5
        big = model((_stretched(past, centre, c), _stretched(future, centre, c), mask), 1.0)
    assert torch.equal(big["codes"], out["codes"])
    assert torch.allclose(big["recon"][mask], _stretched(out["recon"], centre, c)[mask], atol=1e-3)
    # so does decoding sampled codes (the sampler's path, S samples per scene)
    codes = torch.randint(0, 8, (3, 4, 3, T))
    with torch.no_grad():
        enc = model.encode_codes(past, future, mask)
        y = model.decode_codes(codes, enc["e_c"], enc["h_ctx"], past, mask)
        enc_big = model.encode_codes(_stretched(past, centre, c), _stretched(future, centre, c), mask)
        y_big = model.decode_codes(codes, enc_big["e_c"], enc_big["h_ctx"], _stretched(past, centre, c), mask)
    m = mask[:, None].expand(3, 4, 3)
    assert torch.allclose(y_big[m], _stretched(y, centre[:, None], c)[m], atol=1e-3)


def test_speed_frame_leaves_slow_scenes_and_the_default_alone():
    torch.manual_seed(0)
    plain = VQVAE(_cfg(), TP, T, scale=10.0).eval()
    framed = VQVAE(_cfg(speed_frame=1e3), TP, T, scale=10.0).eval()  # every scene slower than f
    framed.load_state_dict(plain.state_dict())
    past, future, mask = _data()
    with torch.no_grad():
        a, b = plain((past, future, mask), 1.0), framed((past, future, mask), 1.0)
    assert torch.equal(a["codes"], b["codes"]) and torch.allclose(a["recon"], b["recon"], atol=1e-5)
    # a fast scene is not equivariant without the frame (so the test above can fail)
    with torch.no_grad():
        c, centre = 2.5, past[:, :1, -1:]
        big = plain((_stretched(past, centre, c), _stretched(future, centre, c), mask), 1.0)
    assert not torch.allclose(big["recon"][mask], _stretched(a["recon"], centre, c)[mask], atol=1e-2)


def test_speed_frame_is_per_scene():
    """Stretching one scene changes nothing in the others (the speed is each scene's own)."""
    torch.manual_seed(0)
    model = VQVAE(_cfg(speed_frame=0.5), TP, T, scale=10.0).eval()
    past, future, mask = _data()
    past2, future2 = past.clone(), future.clone()
    centre = past[2:, :1, -1:]
    past2[2:], future2[2:] = _stretched(past[2:], centre, 3.0), _stretched(future[2:], centre, 3.0)
    with torch.no_grad():
        a, b = model((past, future, mask), 1.0), model((past2, future2, mask), 1.0)
    assert torch.allclose(a["recon"][:2][mask[:2]], b["recon"][:2][mask[:2]], atol=1e-5)


@pytest.mark.parametrize("cv_frame", [False, True])
def test_cv_frame_measures_futures_from_the_constant_velocity_extrapolation(cv_frame):
    """A decoder that outputs zero offsets forecasts the reference: the last observed position,
    or with model.cv_frame the constant-velocity extrapolation (the CV baseline's forecast)."""
    from lrvq.evaluation.baselines import ConstantVelocity

    torch.manual_seed(0)
    model = VQVAE(_cfg(cv_frame=cv_frame), TP, T, scale=10.0).eval()
    torch.nn.init.zeros_(model.dec_head.weight)
    torch.nn.init.zeros_(model.dec_head.bias)
    past, future, mask = _data()
    info = DatasetInfo("toy", 0.4, "px", TP, T, (2.0,), scale=10.0)
    cv = ConstantVelocity().predict(SceneBatch(past, future, mask, info), k=1)[:, :, 0]
    expected = cv if cv_frame else past[:, :, -1:].expand_as(future)
    with torch.no_grad():
        out = model((past, future, mask), 1.0)
        enc = model.encode_codes(past, future, mask)
        y = model.decode_codes(enc["codes"][:, None].repeat(1, 3, 1, 1), enc["e_c"], enc["h_ctx"], past, mask)
    assert torch.allclose(out["recon"][mask], expected[mask], atol=1e-4)
    assert torch.allclose(y[mask[:, None].expand(3, 3, 3)], expected[:, None].expand(3, 3, 3, T, 2)[mask[:, None].expand(3, 3, 3)], atol=1e-4)
    # the posterior encoder sees the deviation from the reference: the CV-frame model encodes a future
    # as the plain model (same weights) encodes that future minus its CV drift
    if cv_frame:
        plain = VQVAE(_cfg(), TP, T, scale=10.0).eval()
        plain.load_state_dict(model.state_dict())
        with torch.no_grad():
            h = model.encode_context(past, mask)
            drift = cv - past[:, :, -1:]
            assert torch.allclose(model.encode_future(future, past, h, mask)[mask],
                                  plain.encode_future(future - drift, past, h, mask)[mask], atol=1e-5)
            assert not torch.allclose(model.encode_future(future, past, h, mask)[mask],
                                      plain.encode_future(future, past, h, mask)[mask], atol=1e-3)
