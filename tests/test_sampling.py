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


# --------------------------------------------------------------------------- scene-level selection


def _two_mode_scenes(B=3, N=40, T=4, seed=0):
    """B scenes of 2 agents whose N joint samples come from two scene modes: in mode 0 agent 0
    goes right while agent 1 goes up, in mode 1 agent 0 goes left while agent 1 goes down.
    Per agent both directions are equally common; only the pairing tells the modes apart."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(1, T + 1, dtype=torch.float32)[:, None]
    right, up = t * torch.tensor([1.0, 0.0]), t * torch.tensor([0.0, 1.0])
    modes = torch.stack([torch.stack([right, up]), torch.stack([-right, -up])])  # (2, A, T, 2)
    which = (torch.rand(B, N, generator=g) < 0.5).long()  # (B, N)
    samples = modes[which].permute(0, 2, 1, 3, 4) * 5.0  # (B, A, N, T, 2)
    samples = samples + 0.05 * torch.randn(samples.shape, generator=g)
    return samples, modes * 5.0


def test_selection_coherence_table():
    from lrvq.sampling import SCENE_COHERENT, is_scene_coherent

    assert [m for m in SCENE_COHERENT if not is_scene_coherent(m)] == ["kmeans", "learned"]
    with pytest.raises(ValueError, match="unknown method"):
        is_scene_coherent("kmeans-agent")
    with pytest.raises(ValueError, match="unknown method"):
        select(torch.zeros(1, 1, 4, 3, 2), 2, "bogus")


def test_uniform_shares_one_index_set_per_scene():
    B, A, N, T, K = 4, 3, 30, 5, 6
    # sample n of agent a holds the value 100 * a + n everywhere: the index can be read back
    samples = (100.0 * torch.arange(A)[:, None] + torch.arange(N)).view(1, A, N, 1, 1).expand(B, A, N, T, 2)
    out = select(samples.contiguous(), K, "uniform", generator=torch.Generator().manual_seed(0))
    idx = out[..., 0, 0] - 100.0 * torch.arange(A)[None, :, None]  # (B, A, K) sample indices
    assert torch.equal(idx, idx[:, :1].expand_as(idx))  # the same indices for every agent
    assert all(len(set(row.tolist())) == K for row in idx[:, 0])  # K distinct per scene
    assert not torch.equal(idx[0, 0], idx[1, 0])  # drawn per scene, not once for all


def test_scene_kmeans_finds_the_two_scene_modes():
    samples, modes = _two_mode_scenes()
    out = select(samples, 2, "kmeans-scene", generator=torch.Generator().manual_seed(1))  # (B, A, 2, T, 2)
    for b in range(out.shape[0]):
        found = out[b].permute(1, 0, 2, 3)  # (K, A, T, 2): each centroid is a whole scene
        err = (found[:, None] - modes[None]).abs().amax(dim=(2, 3, 4))  # (K, modes)
        assert err.min(1).values.max() < 0.1  # every centroid is one scene mode, pairing intact
        assert set(err.argmin(1).tolist()) == {0, 1}  # and both modes are found
    # medoid-scene returns real joint samples: every output is one input sample for all agents
    med = select(samples, 2, "medoid-scene", generator=torch.Generator().manual_seed(1))
    for b in range(med.shape[0]):
        for k in range(2):
            hits = (samples[b] == med[b, :, k : k + 1]).all(-1).all(-1).all(0)  # (N,)
            assert hits.any()
        assert torch.allclose(med[b], out[b], atol=0.3)  # near its centroid


def test_scene_kmeans_ignores_padding():
    samples, _ = _two_mode_scenes(B=2)
    B, A, N, T, D = samples.shape
    garbage = torch.randn(B, 1, N, T, D) * 1e6
    garbage[0, 0, 3] = float("nan")
    padded = torch.cat([samples[:, :1], garbage, samples[:, 1:]], dim=1)  # agent slot 1 is padding
    mask = torch.tensor([[True, False, True]] * B)
    ref = select(samples, 3, "kmeans-scene", generator=torch.Generator().manual_seed(2))
    got = select(padded, 3, "kmeans-scene", generator=torch.Generator().manual_seed(2), agent_mask=mask)
    assert torch.isfinite(got[:, [0, 2]]).all()
    assert torch.allclose(got[:, [0, 2]], ref, atol=1e-5)


def test_one_agent_scene_kmeans_is_per_agent_kmeans():
    x = torch.randn(5, 1, 60, 6, 2, generator=torch.Generator().manual_seed(3))
    scene = select(x, 4, "kmeans-scene", generator=torch.Generator().manual_seed(7))
    agent = select(x, 4, "kmeans", generator=torch.Generator().manual_seed(7))
    assert torch.allclose(scene, agent, atol=1e-6)
    # with padding slots around the one real agent too
    padded = torch.cat([torch.randn(5, 2, 60, 6, 2), x], dim=1)
    mask = torch.tensor([[False, False, True]] * 5)
    got = select(padded, 4, "kmeans-scene", generator=torch.Generator().manual_seed(7), agent_mask=mask)
    assert torch.allclose(got[:, 2:], agent, atol=1e-5)


def test_per_agent_kmeans_breaks_the_pairing_scene_kmeans_keeps():
    """The reason for kmeans-scene: per-agent centroids of the two-mode scenes are the right
    futures but centroid k of agent 0 and of agent 1 need not come from the same mode."""
    samples, modes = _two_mode_scenes(B=40, seed=5)
    per_agent = select(samples, 2, "kmeans", generator=torch.Generator().manual_seed(0))
    direction = per_agent[..., -1, :].sum(-1).sign()  # (B, A, K): +1 right/up (mode 0), -1 mode 1
    mixed = (direction[:, 0] != direction[:, 1]).any(-1)  # a centroid pairs right with down
    assert mixed.any()
    scene = select(samples, 2, "kmeans-scene", generator=torch.Generator().manual_seed(0))
    direction = scene[..., -1, :].sum(-1).sign()
    assert (direction[:, 0] == direction[:, 1]).all()


def test_time_weight_clusters_by_the_late_steps_and_keeps_plain_means():
    """Four guesses of one agent, T = 2: two pairs that part at the first step (by 3) and two
    that part at the last (by 2). Plain k-means (K = 2) splits by the larger, early gap; with
    time weight 2 the first step weighs 1/4, so the clusters split by the last step. Each
    centroid is the plain mean of its members' trajectories either way."""
    early = torch.tensor([[0.0, 0.0], [1.0, 0.0]])  # (T=2, 2)
    x = torch.stack([early + torch.tensor([[dx, 0.0], [0.0, dy]])
                     for dx, dy in ((0.0, 0.0), (0.0, 2.0), (3.0, 0.0), (3.0, 2.0))])  # (N=4, T, 2)
    samples = x[None, None]  # (B=1, A=1, N, T, 2)

    def clusters(weight):
        out = select(samples, 2, "kmeans", generator=torch.Generator().manual_seed(0), time_weight=weight)[0, 0]
        return sorted(tuple(c.flatten().tolist()) for c in out)

    by_first_step = sorted(tuple(x[list(ix)].mean(0).flatten().tolist()) for ix in ((0, 1), (2, 3)))
    by_last_step = sorted(tuple(x[list(ix)].mean(0).flatten().tolist()) for ix in ((0, 2), (1, 3)))
    assert torch.allclose(torch.tensor(clusters(0.0)), torch.tensor(by_first_step))
    assert torch.allclose(torch.tensor(clusters(2.0)), torch.tensor(by_last_step))


def test_time_weight_zero_is_the_papers_kmeans_and_bad_weights_are_refused():
    g = torch.Generator().manual_seed(3)
    samples = torch.randn(2, 3, 30, 6, 2, generator=g)
    plain = select(samples, 5, "kmeans", generator=torch.Generator().manual_seed(1))
    assert torch.equal(select(samples, 5, "kmeans", generator=torch.Generator().manual_seed(1), time_weight=0.0), plain)
    assert not torch.equal(select(samples, 5, "kmeans", generator=torch.Generator().manual_seed(1), time_weight=3.0),
                           plain)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="time_weight"):
            select(samples, 5, "kmeans", time_weight=bad)


def test_restarts_keep_the_lowest_inertia_run_and_the_first_run_is_the_single_one():
    """restarts=R runs k-means R times from k-means++ inits drawn one after another and keeps,
    per problem, the lowest-inertia run: never worse than one run (whose init it draws first),
    better on some problems of overlapping blobs, and a single run is unchanged."""
    g = torch.Generator().manual_seed(21)
    centres = 3.0 * torch.randn(12, 9, 4, generator=g)  # 9 overlapping blobs, 5 clusters
    x = blobs(12, 20, centres, 1.0, seed=22)
    one_c, one_l = kmeans(x, 5, generator=torch.Generator().manual_seed(3))
    again = kmeans(x, 5, generator=torch.Generator().manual_seed(3), restarts=1)
    assert torch.equal(one_c, again[0]) and torch.equal(one_l, again[1])
    best_c, best_l = kmeans(x, 5, generator=torch.Generator().manual_seed(3), restarts=6)
    assert torch.equal(torch.cdist(x, best_c).argmin(-1), best_l)  # labels belong to the kept centres
    one, best = inertia(x, one_c, one_l), inertia(x, best_c, best_l)
    assert (best <= one).all() and (best < one * 0.999).any()
    # each kept run is one of the runs: with restarts=6 from the same stream, the first run is the single one
    runs = []
    gen = torch.Generator().manual_seed(3)
    for _ in range(6):
        c, lab = kmeans(x, 5, generator=gen)
        runs.append(inertia(x, c, lab))
    assert torch.allclose(best, torch.stack(runs).min(0).values)


def test_restarts_are_refused_when_not_a_positive_integer_or_with_given_centres():
    x = torch.randn(2, 30, 4, generator=torch.Generator().manual_seed(0))
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match="restarts"):
            kmeans(x, 3, restarts=bad)
    with pytest.raises(ValueError, match="init"):
        kmeans(x, 3, restarts=2, init=x[:, :3].clone())


def test_select_passes_restarts_to_per_agent_kmeans():
    samples = torch.randn(2, 3, 40, 6, 2, generator=torch.Generator().manual_seed(5))
    one = select(samples, 5, "kmeans", generator=torch.Generator().manual_seed(1))
    assert torch.equal(select(samples, 5, "kmeans", generator=torch.Generator().manual_seed(1), restarts=1), one)
    many = select(samples, 5, "kmeans", generator=torch.Generator().manual_seed(1), restarts=4)
    flat = samples.reshape(6, 40, 12)

    def spread(cent):  # inertia of the centroids' own assignment
        c = cent.reshape(6, 5, 12)
        return inertia(flat, c, torch.cdist(flat, c).argmin(-1))

    assert (spread(many) <= spread(one) + 1e-4).all() and not torch.equal(many, one)
