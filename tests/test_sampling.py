import pytest
import torch

from lrvq.sampling import inertia, kmeans, kmeans_plusplus, select, uniform_indices


def blobs(P, per, centres, std, seed):
    """P problems, each with len(centres) well-separated blobs of `per` points."""
    g = torch.Generator().manual_seed(seed)
    k, F = centres.shape[1:]
    pts = centres.unsqueeze(2) + std * torch.randn(P, k, per, F, generator=g)
    pts = pts.reshape(P, k * per, F)
    perm = torch.rand(P, k * per, generator=g).argsort(-1)
    return torch.gather(pts, 1, perm.unsqueeze(-1).expand(-1, -1, F))


def test_shapes_and_labels_consistent():
    x = torch.randn(7, 50, 6, generator=torch.Generator().manual_seed(0))
    c, lab = kmeans(x, 5, generator=torch.Generator().manual_seed(1))
    assert c.shape == (7, 5, 6) and lab.shape == (7, 50)
    assert lab.min() >= 0 and lab.max() < 5
    nearest = torch.cdist(x, c).argmin(-1)
    assert torch.equal(nearest, lab)
    with pytest.raises(ValueError):
        kmeans(x, 51)


def test_recovers_blob_centres():
    g = torch.Generator().manual_seed(2)
    P, k, F = 10, 6, 4
    centres = 20.0 * torch.randn(P, k, F, generator=g)
    x = blobs(P, 30, centres, 0.1, seed=3)
    c, _ = kmeans(x, k, generator=torch.Generator().manual_seed(4))
    # match each true centre to its nearest found centroid
    d = torch.cdist(centres, c)  # (P, k, k)
    assert d.min(-1).values.max() < 0.2
    assert torch.equal(d.argmin(-1).sort(-1).values, torch.arange(k).expand(P, k))


def test_agrees_with_sklearn_inertia():
    sk = pytest.importorskip("sklearn.cluster")
    g = torch.Generator().manual_seed(5)
    P, k, F = 6, 5, 6
    centres = 3.0 * torch.randn(P, 8, F, generator=g)  # 8 overlapping blobs, 5 clusters
    x = blobs(P, 25, centres, 1.0, seed=6)
    seeds = range(8)
    ours = torch.stack([
        inertia(x, *kmeans(x, k, iters=100, generator=torch.Generator().manual_seed(s))) for s in seeds
    ])
    ref = torch.tensor([
        [sk.KMeans(k, n_init=1, random_state=s).fit(x[p].double().numpy()).inertia_ for p in range(P)]
        for s in seeds
    ])
    # best over the same number of restarts: a local optimum as good as sklearn's
    assert (ours.min(0).values <= ref.min(0).values * 1.03).all(), (ours.min(0), ref.min(0))
    # a single run is as good as a single sklearn run on average
    assert ours.mean() <= ref.mean() * 1.05


def test_deterministic_under_seed():
    x = torch.randn(5, 40, 3, generator=torch.Generator().manual_seed(8))
    a = kmeans(x, 4, generator=torch.Generator().manual_seed(9))
    b = kmeans(x, 4, generator=torch.Generator().manual_seed(9))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


def test_batched_equals_separate_with_same_init():
    x = torch.randn(6, 60, 4, generator=torch.Generator().manual_seed(10))
    init = kmeans_plusplus(x, 5, torch.Generator().manual_seed(11))
    cb, lb = kmeans(x, 5, iters=50, init=init)
    for p in range(6):
        cs, ls = kmeans(x[p : p + 1], 5, iters=50, init=init[p : p + 1])
        assert torch.allclose(cs[0], cb[p], atol=1e-5)
        assert torch.equal(ls[0], lb[p])


def test_plusplus_picks_distinct_points_and_handles_duplicates():
    x = torch.randn(4, 12, 2, generator=torch.Generator().manual_seed(12))
    init = kmeans_plusplus(x, 12, torch.Generator().manual_seed(13), local_trials=1)
    # with k == N every point must be picked exactly once
    d = torch.cdist(init, x)
    assert torch.equal(d.argmin(-1).sort(-1).values, torch.arange(12).expand(4, 12))
    same = torch.ones(2, 10, 3)  # degenerate: all points equal
    c, lab = kmeans(same, 3, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(c, torch.ones(2, 3, 3)) and torch.isfinite(c).all()


def test_select_methods():
    g = torch.Generator().manual_seed(14)
    s = torch.randn(2, 3, 30, 5, 2, generator=g)
    out = select(s, 4, "kmeans", generator=torch.Generator().manual_seed(0))
    assert out.shape == (2, 3, 4, 5, 2)
    u = select(s, 4, "uniform", generator=torch.Generator().manual_seed(0))
    assert u.shape == (2, 3, 4, 5, 2)
    # uniform picks are actual, distinct samples of the same agent
    flat = s.reshape(6, 30, 10)
    d = ((u.reshape(6, 4, 1, 10) - flat.unsqueeze(1)) ** 2).sum(-1)
    idx = d.argmin(-1)
    assert torch.all(d.min(-1).values == 0)
    assert all(len(set(r.tolist())) == 4 for r in idx)
    assert torch.equal(select(s[:, :, :4], 4, "none"), s[:, :, :4])
    with pytest.raises(ValueError):
        select(s, 4, "none")
    with pytest.raises(ValueError):
        select(s, 4, "bogus")


def test_uniform_indices_distinct():
    idx = uniform_indices(50, 20, 20, torch.Generator().manual_seed(1))
    assert torch.equal(idx.sort(-1).values, torch.arange(20).expand(50, 20))
