"""Reduce N sampled futures to K predictions (the paper's k-means "guesses" step).

Per agent (``kmeans``, the paper's choice) or per scene (``kmeans-scene``, ``medoid-scene``,
``uniform``): only the scene-level reductions keep the K samples *scene-coherent* (sample k of
every agent from one joint draw), which the joint metrics need; :data:`SCENE_COHERENT` records
which is which. All k-means problems (every agent, or every scene) are solved at once: the only
Python loops run over Lloyd iterations and over the K sequential picks of k-means++, each
batched over the P problems. The original code ran one problem at a time.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch

from lrvq.rng import uniform


def _sq_dist(x: torch.Tensor, c: torch.Tensor, x_sq: torch.Tensor | None = None) -> torch.Tensor:
    """Squared distances ``(P, N, K)`` via ``|x|^2 - 2 x.c + |c|^2`` (one batched matmul)."""
    if x_sq is None:
        x_sq = (x * x).sum(-1, keepdim=True)
    c_sq = (c * c).sum(-1).unsqueeze(1)  # (P, 1, K)
    d = torch.baddbmm(x_sq + c_sq, x, c.transpose(1, 2), beta=1.0, alpha=-2.0)
    return d.clamp_min_(0.0)


def _assign(x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """Nearest centre per point: argmin of ``|c|^2 - 2 x.c`` (``|x|^2`` does not change it)."""
    score = torch.baddbmm((c * c).sum(-1).unsqueeze(1), x, c.transpose(1, 2), alpha=-2.0)
    return score.min(-1).indices  # min() is faster than argmin() on a short last axis


def kmeans_plusplus(
    x: torch.Tensor,
    k: int,
    generator: torch.Generator | None = None,
    local_trials: int | None = None,
) -> torch.Tensor:
    """Seeded k-means++ initial centres ``(P, k, F)`` for ``x`` of shape ``(P, N, F)``.

    D^2 sampling by inverting the cumulative distribution with uniforms from ``generator``
    (a ``torch.Generator``, or a per-scene :class:`lrvq.rng.RowRNG` so that each problem's
    draws do not depend on the others in the batch); ``local_trials > 1`` is the greedy variant
    of scikit-learn (draw that many candidates, keep the one that lowers the potential most;
    ``None`` uses sklearn's default ``2 + int(log k)``).
    """
    P, N, Fdim = x.shape
    device = x.device
    L = 2 + int(math.log(k)) if local_trials is None else max(1, int(local_trials))
    x_sq = (x * x).sum(-1)  # (P, N)
    batch = torch.arange(P, device=device)
    first = (uniform((P,), generator, device) * N).long().clamp_max(N - 1)
    centres = torch.empty(P, k, Fdim, dtype=x.dtype, device=device)
    centres[:, 0] = x[batch, first]
    d2 = _sq_dist(x, centres[:, :1], x_sq.unsqueeze(-1)).squeeze(-1)  # (P, N)
    for j in range(1, k):
        probs = d2
        degenerate = probs.sum(-1, keepdim=True) <= 0  # all points already on a centre
        if bool(degenerate.any()):
            probs = torch.where(degenerate, torch.ones_like(probs), probs)
        cand = _draw(probs, L, generator)  # (P, L)
        cand_x = x[batch.unsqueeze(1), cand]  # (P, L, F)
        d_cand = _sq_dist(x, cand_x, x_sq.unsqueeze(-1))  # (P, N, L)
        new_d2 = torch.minimum(d2.unsqueeze(-1), d_cand)  # (P, N, L)
        best = new_d2.sum(1).argmin(-1) if L > 1 else torch.zeros(P, dtype=torch.long, device=device)
        centres[:, j] = cand_x[batch, best]
        d2 = new_d2[batch, :, best]
    return centres


def _draw(probs: torch.Tensor, n: int, generator) -> torch.Tensor:
    """``n`` indices per row drawn with replacement in proportion to ``probs`` (P, N)."""
    cdf = probs.cumsum(-1)
    total = cdf[:, -1:]
    target = uniform((probs.shape[0], n), generator, probs.device).to(cdf.dtype) * total
    target = torch.minimum(target, torch.nextafter(total, torch.zeros_like(total)))  # never past the end
    return torch.searchsorted(cdf, target, right=True).clamp_max(probs.shape[1] - 1)


def kmeans(
    x: torch.Tensor,
    k: int,
    iters: int = 20,
    generator: torch.Generator | None = None,
    init: torch.Tensor | None = None,
    local_trials: int | None = None,
    restarts: int = 1,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Batched Lloyd k-means on ``P`` independent problems.

    Args:
        x: ``(P, N, F)`` points (e.g. ``F = T * 2`` flattened trajectories).
        k: clusters per problem (``k <= N``).
        iters: fixed cap on Lloyd iterations; stops early once no label changes anywhere.
        generator: seeds the k-means++ initialisation (must live on ``x.device``).
        init: optional ``(P, k, F)`` initial centres (skips k-means++).
        local_trials: k-means++ candidates per pick, see :func:`kmeans_plusplus`.
        restarts: run k-means from this many k-means++ initialisations (drawn one after another
            from ``generator``) and keep, per problem, the one of lowest :func:`inertia`, as
            scikit-learn's ``n_init``; 1 is a single run. Not with ``init``.

    Returns:
        ``centroids (P, k, F)`` and ``labels (P, N)``, the labels being the nearest centroid
        of each point for the returned centroids. An empty cluster keeps its previous centre
        (with k-means++ seeding this is rare: every centre starts on a data point).
    """
    if x.dim() != 3:
        raise ValueError(f"x must be (P, N, F), got {tuple(x.shape)}")
    P, N, Fdim = x.shape
    if not 1 <= k <= N:
        raise ValueError(f"need 1 <= k <= N, got k={k}, N={N}")
    if isinstance(restarts, bool) or not isinstance(restarts, int) or restarts < 1:
        raise ValueError(f"restarts must be an integer >= 1, got {restarts!r}")
    work = x if x.dtype in (torch.float32, torch.float64) else x.float()
    if restarts > 1:
        if init is not None:
            raise ValueError("restarts > 1 draws its own initial centres: do not pass init")
        # one restart after another (memory stays that of one run); the loop is over restarts,
        # each batched over all P problems
        best_c, best_labels = kmeans(work, k, iters, generator, None, local_trials)
        best_inertia = inertia(work, best_c, best_labels)
        for _ in range(restarts - 1):
            c, labels = kmeans(work, k, iters, generator, None, local_trials)
            score = inertia(work, c, labels)
            better = score < best_inertia  # ties keep the earlier run
            best_c = torch.where(better[:, None, None], c, best_c)
            best_labels = torch.where(better[:, None], labels, best_labels)
            best_inertia = torch.minimum(score, best_inertia)
        return best_c.to(x.dtype), best_labels
    c = kmeans_plusplus(work, k, generator, local_trials) if init is None else init.to(work).clone()
    # A ones column makes one scatter_add_ give both the sums and the counts.
    aug = torch.cat([work, torch.ones_like(work[..., :1])], dim=-1)  # (P, N, F+1)
    acc = torch.empty(P, k, Fdim + 1, dtype=work.dtype, device=work.device)
    labels = _assign(work, c)
    for _ in range(iters):
        acc.zero_().scatter_add_(1, labels.unsqueeze(-1).expand(-1, -1, Fdim + 1), aug)
        counts = acc[..., Fdim:]
        c = torch.where(counts > 0, acc[..., :Fdim] / counts.clamp_min(1.0), c)
        new_labels = _assign(work, c)
        if torch.equal(new_labels, labels):
            break
        labels = new_labels
    return c.to(x.dtype), labels


def inertia(x: torch.Tensor, centroids: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Sum of squared distances to the assigned centroid, per problem: ``(P,)``."""
    assigned = torch.gather(centroids, 1, labels.unsqueeze(-1).expand(-1, -1, x.shape[-1]))
    return ((x - assigned) ** 2).sum(dim=(1, 2))


def uniform_indices(p: int, n: int, k: int, generator: torch.Generator | None = None,
                    device: torch.device | str | None = None) -> torch.Tensor:
    """``(p, k)`` distinct random indices in ``[0, n)`` per row (argsort of random keys)."""
    keys = uniform((p, n), generator, device)
    return keys.argsort(dim=-1)[:, :k]


# Every N -> K reduction, and whether its K samples are scene-coherent: sample k of every agent
# of a scene comes from one joint draw of the whole scene, so that pairing index k across
# agents (the joint metrics) means something.
SCENE_COHERENT: dict[str, bool] = {
    "kmeans": False,       # per agent: centroid k of two agents come from unrelated clusterings
    "kmeans-scene": True,  # the scene's N joint samples clustered as whole-scene vectors
    "medoid-scene": True,  # the real joint sample nearest each kmeans-scene centroid
    "uniform": True,       # one index set per scene, shared by its agents
    "learned": False,      # the trained reducer per agent (lrvq.models.reducer; LRVQ.reduce_learned)
    "learned-scene": True,  # the trained reducer refining kmeans-scene's joint centroids
    "none": True,          # N = K raw joint samples
}

LEARNED = ("learned", "learned-scene")  # the reductions a trained reducer makes (not this module's)

INCOHERENT_REASON = (
    "joint_ade/joint_fde are null for per-agent selection ({method}): sample k of two agents "
    "comes from unrelated reductions, so no sample index is one scene sample"
)


def is_scene_coherent(method: str) -> bool:
    """Whether :func:`select` with ``method`` keeps the K samples scene-coherent (the one place
    that says so: :data:`SCENE_COHERENT`)."""
    if method not in SCENE_COHERENT:
        raise ValueError(f"unknown method {method!r} ({' | '.join(SCENE_COHERENT)})")
    return SCENE_COHERENT[method]


def parse_selects(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"kmeans,kmeans-scene"`` (or a sequence) -> ``("kmeans", "kmeans-scene")``, each name
    checked; ``none`` (N = K) is its own draw and cannot be combined with others."""
    names = tuple(dict.fromkeys(n.strip() for n in (text.split(",") if isinstance(text, str) else text)))
    for name in names:
        if name not in SCENE_COHERENT:
            raise ValueError(f"unknown method {name!r}; choose from {', '.join(SCENE_COHERENT)}")
    if not names:
        raise ValueError("give at least one selection method")
    if "none" in names and len(names) > 1:
        raise ValueError("selection 'none' (N = K) is its own draw; run it separately")
    return names


def _scene_vectors(samples: torch.Tensor, agent_mask: torch.Tensor | None) -> torch.Tensor:
    """``(B, A, N, T, 2)`` -> ``(B, N, A*T*2)`` whole-scene vectors, padded agents set to 0.

    A padded agent is the same zero in every sample, so it adds nothing to any distance:
    the clustering sees the real agents only, whatever values the padding held.
    """
    B, A, N, T, D = samples.shape
    if agent_mask is not None:
        if agent_mask.shape != (B, A):
            raise ValueError(f"agent_mask {tuple(agent_mask.shape)} does not match samples {tuple(samples.shape)}")
        keep = agent_mask.bool()[:, :, None, None, None]
        samples = torch.where(keep, samples, torch.zeros((), dtype=samples.dtype, device=samples.device))
    return samples.permute(0, 2, 1, 3, 4).reshape(B, N, A * T * D)


def _from_scene_vectors(x: torch.Tensor, A: int, T: int, D: int) -> torch.Tensor:
    """``(B, K, A*T*2)`` -> ``(B, A, K, T, 2)``."""
    B, K, _ = x.shape
    return x.reshape(B, K, A, T, D).permute(0, 2, 1, 3, 4).contiguous()


def scene_kmeans(
    samples: torch.Tensor,
    k: int,
    agent_mask: torch.Tensor | None = None,
    generator: torch.Generator | None = None,
    iters: int = 20,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """K-means of each scene's N joint samples as whole-scene vectors (one problem per scene).

    Returns ``centroids (B, A, K, T, 2)``, ``labels (B, N)`` and ``medoids (B, K)``: per
    cluster, the index of its member nearest the centroid (the nearest sample overall for the
    rare empty cluster). Batched over scenes exactly like per-agent :func:`kmeans`; a scene of
    one agent gives the same centroids as per-agent k-means.
    """
    B, A, N, T, D = samples.shape
    x = _scene_vectors(samples, agent_mask)
    work = x if x.dtype in (torch.float32, torch.float64) else x.float()
    cent, labels = kmeans(work, k, iters=iters, generator=generator)
    d = _sq_dist(work, cent.to(work.dtype))  # (B, N, K)
    member = labels.unsqueeze(-1) == torch.arange(k, device=x.device)  # (B, N, K)
    inside = torch.where(member, d, torch.full((), float("inf"), dtype=d.dtype, device=d.device))
    medoids = torch.where(member.any(1), inside.argmin(1), d.argmin(1))  # (B, K)
    return _from_scene_vectors(cent.to(samples.dtype), A, T, D), labels, medoids


def take_scene_samples(samples: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Samples ``idx (B, K)`` of every agent of each scene: ``(B, A, N, T, 2) -> (B, A, K, T, 2)``."""
    B, A, N, T, D = samples.shape
    index = idx[:, None, :, None, None].expand(B, A, idx.shape[1], T, D)
    return torch.gather(samples, 2, index)


def time_weights(T: int, D: int, power: float, dtype=torch.float32, device=None) -> torch.Tensor:
    """``(T * D,)`` per-feature weights ``((t + 1) / T) ** power`` of a flattened trajectory: the
    distance per-agent k-means clusters by, with later steps counting more (``power = 0``: all 1,
    the paper's plain k-means)."""
    steps = torch.arange(1, T + 1, dtype=dtype, device=device) / T
    return (steps**power).repeat_interleave(D)


def select(
    samples: torch.Tensor,
    k: int,
    method: str = "kmeans",
    generator: torch.Generator | None = None,
    iters: int = 20,
    agent_mask: torch.Tensor | None = None,
    time_weight: float = 0.0,
    restarts: int = 1,
) -> torch.Tensor:
    """Turn ``(B, A, N, T, 2)`` sampled futures into ``(B, A, K, T, 2)`` predictions.

    ``kmeans``: the K centroids of each agent's N futures (the paper's choice; per agent, so
    **not** scene-coherent); ``kmeans-scene``: the K centroids of each scene's N joint futures
    (whole-scene vectors over the real agents of ``agent_mask``); ``medoid-scene``: the K real
    joint samples nearest those centroids; ``uniform``: K distinct sample indices per scene,
    shared by its agents (the paper's baseline); ``none``: requires ``N == K`` and returns
    ``samples`` unchanged. :func:`is_scene_coherent` says which keep scenes coherent.

    ``time_weight`` (``kmeans`` only): per-agent k-means clusters the guesses with step ``t`` of
    ``T`` scaled by ``(t / T) ** time_weight``, so that guesses which part late, where minFDE is
    measured, fall in different clusters; each centroid is still the plain mean of its members'
    trajectories. 0 (the default) is the paper's k-means. ``restarts`` (``kmeans`` only): keep
    the lowest-inertia of that many k-means runs per agent (see :func:`kmeans`; 1: one run).
    """
    if samples.dim() != 5:
        raise ValueError(f"samples must be (B, A, N, T, 2), got {tuple(samples.shape)}")
    is_scene_coherent(method)  # unknown methods fail here, before any work
    if method in LEARNED:
        raise ValueError(f"select {method!r} needs the model's trained reducer: use LRVQ.forecast_modes")
    B, A, N, T, D = samples.shape
    if method == "none":
        if N != k:
            raise ValueError(f"method 'none' needs N == K, got N={N}, K={k}")
        return samples
    if k > N:
        raise ValueError(f"cannot select K={k} of N={N} samples")
    if not (math.isfinite(time_weight) and time_weight >= 0):
        raise ValueError(f"time_weight must be a finite number >= 0, got {time_weight!r}")
    if method == "kmeans":
        flat = samples.reshape(B * A, N, T * D)
        if time_weight == 0:
            cent, _ = kmeans(flat, k, iters=iters, generator=generator, restarts=restarts)
        else:  # cluster weighted positions; the mean of weighted members / w is the plain mean
            w = time_weights(T, D, time_weight, torch.float32, samples.device)
            cent, _ = kmeans(flat.float() * w, k, iters=iters, generator=generator, restarts=restarts)
            cent = (cent / w).to(samples.dtype)
        return cent.reshape(B, A, k, T, D)
    if method == "uniform":
        return take_scene_samples(samples, uniform_indices(B, N, k, generator, samples.device))
    centroids, _, medoids = scene_kmeans(samples, k, agent_mask, generator, iters)
    if method == "kmeans-scene":
        return centroids
    return take_scene_samples(samples, medoids)  # medoid-scene
