import torch

from lrvq.data.augment import bucketed_order, rotate_scenes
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


def test_bucketing_covers_every_scene_once_and_groups_sizes():
    sset = scenes(50, max_agents=5)
    counts = sset.scenes.agent_mask.sum(1)
    chunks = bucketed_order(torch.arange(50), counts, 8, torch.Generator().manual_seed(1))
    flat = torch.cat(chunks)
    assert sorted(flat.tolist()) == list(range(50))
    spread = sum(int(counts[c].max() - counts[c].min()) for c in chunks)
    assert spread <= 8  # sorted by size: only the batches at a size boundary mix sizes
