import torch

import pytest

from lrvq.config import Config, ConfigError
from lrvq.data.augment import bucketed_order, rotate_scenes, scale_scenes
from tests.synthetic import scenes


def test_rotation_keeps_distances_between_agents_and_along_tracks():
    batch = scenes(12, max_agents=3).scenes
    turned = rotate_scenes(batch, 180.0, torch.Generator().manual_seed(0))
    assert not torch.allclose(turned.past, batch.past)
    both = lambda b: torch.cat([b.past, b.future], 2)  # noqa: E731
    x, y = both(batch), both(turned)
    for b in range(batch.num_scenes):
        pts = x[b][batch.agent_mask[b]].reshape(-1, 2)
        pts_r = y[b][batch.agent_mask[b]].reshape(-1, 2)
        dist = lambda p: (p[:, None] - p[None]).norm(dim=-1)  # noqa: E731
        assert torch.allclose(dist(pts), dist(pts_r), atol=1e-3)


def test_zero_rotation_is_identity():
    batch = scenes(4).scenes
    assert rotate_scenes(batch, 0.0, torch.Generator()) is batch


def test_scaling_stretches_every_distance_of_a_scene_by_one_factor_in_range():
    batch = scenes(12, max_agents=3).scenes
    stretched = scale_scenes(batch, (0.5, 2.0), torch.Generator().manual_seed(0))
    both = lambda b: torch.cat([b.past, b.future], 2)  # noqa: E731
    x, y = both(batch), both(stretched)
    factors = []
    for b in range(batch.num_scenes):
        pts = x[b][batch.agent_mask[b]].reshape(-1, 2)
        pts_s = y[b][batch.agent_mask[b]].reshape(-1, 2)
        dist = lambda p: (p[:, None] - p[None]).norm(dim=-1)  # noqa: E731
        d, d_s = dist(pts), dist(pts_s)
        f = (d_s.sum() / d.sum()).item()
        assert torch.allclose(d_s, f * d, atol=1e-3)  # one factor for the whole scene
        assert 0.5 - 1e-6 <= f <= 2.0 + 1e-6
        factors.append(f)
        # the centre (mean last observed position) stays put
        m = batch.agent_mask[b]
        assert torch.allclose(batch.past[b][m][:, -1].mean(0), stretched.past[b][m][:, -1].mean(0), atol=1e-4)
    assert max(factors) / min(factors) > 1.2  # factors differ between scenes


def test_unit_scale_is_identity_and_draws_nothing():
    batch = scenes(4).scenes
    gen = torch.Generator().manual_seed(3)
    state = gen.get_state()
    assert scale_scenes(batch, (1.0, 1.0), gen) is batch
    assert torch.equal(gen.get_state(), state)  # runs without scaling keep their random stream


@pytest.mark.parametrize("bad", [[2.0, 1.0], [0.0, 1.0], [1.0]])
def test_a_bad_scale_range_names_its_key(bad):
    with pytest.raises(ConfigError, match="train.scale_range"):
        Config.from_dict({"train": {"scale_range": bad}}).validate()


def test_bucketing_covers_every_scene_once_and_groups_sizes():
    sset = scenes(50, max_agents=5)
    counts = sset.scenes.agent_mask.sum(1)
    chunks = bucketed_order(torch.arange(50), counts, 8, torch.Generator().manual_seed(1))
    flat = torch.cat(chunks)
    assert sorted(flat.tolist()) == list(range(50))
    spread = sum(int(counts[c].max() - counts[c].min()) for c in chunks)
    assert spread <= 8  # sorted by size: only the batches at a size boundary mix sizes
