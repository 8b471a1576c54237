"""The learned N -> K reducer (stage 3): K forecasts per agent from its N sampled guesses.

The paper reduces N = 200 guesses to K = 20 by per-agent k-means, which averages neighbouring
modes and pulls the ends of long forecasts inward; the guesses themselves hold far better
forecasts (best of 200 vs best of 20 centroids). The reducer is a small transformer decoder
trained for coverage on the training split: K query tokens attend to the agent's guesses and
context and each becomes one forecast. Three designs share this module (``ReducerConfig.design``):

- ``refine``: the queries are the K k-means centroids; each output is its centroid plus a
  learned residual (the residual head starts at zero, so an untrained refiner *is* k-means);
- ``attend``: K learned queries, no centroids: the K forecasts are built from the guesses;
- ``context``: K learned queries that see only the agent's own context (its past and the frozen
  VQ-VAE's scene encoding), no guesses: a plain K-head trained for coverage, the baseline that
  shows what the guesses add.

Everything happens in each agent's own frame (origin at its last observed position, x axis along
its observed heading, lengths divided by the model's coordinate scale), so the network is
invariant to where and which way a scene lies. ``scene=True`` marks joint queries (the K
scene-level k-means centroids of a scene's joint guesses, refined for the scene-level minimum,
with a residual head of their own, for the ``refine`` and ``attend`` designs): one learned offset
tells the decoder which objective its queries serve.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

DESIGNS = ("refine", "attend", "context")


def agent_frame(past: Tensor, eps: float = 1e-6) -> tuple[Tensor, Tensor]:
    """Origin ``(P, 2)`` (last observed position) and rotation ``(P, 2, 2)`` whose rows are the
    agent's heading (first to last observed position) and its left normal; an agent that has not
    moved keeps the data's axes."""
    origin = past[:, -1]
    d = past[:, -1] - past[:, 0]
    n = d.norm(dim=-1, keepdim=True)
    still = n < eps
    u = torch.where(still, torch.tensor([1.0, 0.0], dtype=past.dtype, device=past.device), d / n.clamp_min(eps))
    rot = torch.stack([u, torch.stack([-u[:, 1], u[:, 0]], -1)], 1)  # (P, 2, 2): rows u, u_perp
    return origin, rot


def to_frame(x: Tensor, origin: Tensor, rot: Tensor, scale: float) -> Tensor:
    """Positions ``(P, ..., 2)`` into each agent's frame (see :func:`agent_frame`)."""
    shape = (x.shape[0],) + (1,) * (x.dim() - 2) + (2,)
    rel = x - origin.view(shape)
    return torch.einsum("p...j,pij->p...i", rel, rot) / scale


def from_frame(x: Tensor, origin: Tensor, rot: Tensor, scale: float) -> Tensor:
    """The inverse of :func:`to_frame`."""
    shape = (x.shape[0],) + (1,) * (x.dim() - 2) + (2,)
    return torch.einsum("p...i,pij->p...j", x * scale, rot) + origin.view(shape)


class Reducer(nn.Module):
    """``forward(guesses, past, context, centroids=None, scene=False) -> (P, K, T, 2)``.

    ``guesses (P, N, T, 2)``, ``past (P, Tp, 2)`` and ``centroids (P, K, T, 2)`` are absolute
    positions of P agents; ``context (P, C)`` is the agent's frozen scene encoding. N may differ
    from the N it was trained with (attention over a set).
    """

    def __init__(self, cfg, past_len: int, future_len: int, context_dim: int, scale: float):
        super().__init__()
        if cfg.design not in DESIGNS:
            raise ValueError(f"reducer.design must be one of {', '.join(DESIGNS)}, got {cfg.design!r}")
        self.design, self.k, self.T, self.scale = cfg.design, cfg.k, future_len, float(scale)
        d = cfg.d_model
        self.past_in = nn.Sequential(nn.Linear(past_len * 2 + context_dim, d), nn.GELU(), nn.Linear(d, d))
        self.guess_in = nn.Sequential(nn.Linear(future_len * 2, d), nn.GELU(), nn.Linear(d, d))
        self.query_in = nn.Sequential(nn.Linear(future_len * 2 + 1, d), nn.GELU(), nn.Linear(d, d))
        self.slots = nn.Parameter(torch.randn(cfg.k, d) * 0.02)  # learned queries (attend, context)
        self.scene_flag = nn.Parameter(torch.zeros(d))  # added to joint (scene-level) queries
        layer = nn.TransformerDecoderLayer(d, cfg.heads, cfg.mlp_dim, dropout=0.0, batch_first=True, norm_first=True)
        self.decoder = nn.TransformerDecoder(layer, cfg.layers)
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, future_len * 2)
        # the joint (scene-level) queries always refine the scene k-means centroids: their own
        # residual head, so that an attend reducer's per-agent head can make whole trajectories
        self.scene_head = nn.Linear(d, future_len * 2) if cfg.scene else None
        for head in (self.head if self.design == "refine" else None, self.scene_head):
            if head is not None:  # residuals start at zero: the untrained refiner is k-means
                nn.init.zeros_(head.weight)
                nn.init.zeros_(head.bias)

    @property
    def uses_centroids(self) -> bool:
        """Whether its per-agent forecasts start from the per-agent k-means centroids."""
        return self.design == "refine"

    def forward(self, guesses: Tensor, past: Tensor, context: Tensor, centroids: Tensor | None = None,
                scene: bool = False) -> Tensor:
        P, N, T, _ = guesses.shape
        origin, rot = agent_frame(past)
        g = to_frame(guesses, origin, rot, self.scale)  # (P, N, T, 2)
        p = to_frame(past, origin, rot, self.scale)
        ctx = self.past_in(torch.cat([p.reshape(P, -1), context], -1))  # (P, d)
        if centroids is not None:
            c = to_frame(centroids, origin, rot, self.scale)  # (P, K, T, 2)
            # the share of guesses nearest each centroid: how much of the distribution it stands for
            d2 = ((g[:, :, None] - c[:, None]) ** 2).sum((-1, -2))  # (P, N, K)
            share = torch.zeros(P, c.shape[1], dtype=g.dtype, device=g.device)
            share.scatter_add_(1, d2.argmin(-1), torch.full((P, N), 1.0 / N, dtype=g.dtype, device=g.device))
            queries = self.query_in(torch.cat([c.reshape(P, c.shape[1], -1), share[..., None]], -1))
        else:
            c = None
            queries = self.slots.expand(P, -1, -1)
        queries = queries + ctx[:, None] + (self.scene_flag if scene else 0.0)
        memory = ctx[:, None]
        if self.design != "context":
            memory = torch.cat([memory, self.guess_in(g.reshape(P, N, -1))], 1)  # (P, 1 + N, d)
        if scene and self.scene_head is None:
            raise ValueError("this reducer was trained per agent only (reducer.scene=false): no joint queries")
        head = self.scene_head if scene else self.head
        out = head(self.norm(self.decoder(queries, memory))).view(P, -1, T, 2)
        if c is not None:
            out = c + out
        return from_frame(out, origin, rot, self.scale)


def coverage_loss(pred: Tensor, truth: Tensor, weight: Tensor | None = None, relax: float = 0.05,
                  fde_weight: float = 1.0) -> tuple[Tensor, Tensor]:
    """Relaxed winner-takes-all loss for K forecasts of each of P agents.

    ``pred (P, K, T, 2)``, ``truth (P, T, 2)``. Each forecast's error is its ADE plus
    ``fde_weight`` times its FDE (Euclidean, in the data's units); the loss is
    ``(1 - relax) * min_k error_k + relax * mean_k error_k``: the winner learns to cover the truth
    and every other forecast keeps a small gradient toward it, so a forecast that never wins is
    not left where it started (0: plain winner-takes-all). ``weight (P,)`` averages the agents
    (e.g. 0 for padding). Returns the loss and the winners ``(P,)``.
    """
    dist = (pred - truth[:, None]).norm(dim=-1)  # (P, K, T)
    err = dist.mean(-1) + fde_weight * dist[..., -1]  # (P, K)
    best, winner = err.min(-1)
    per_agent = (1 - relax) * best + relax * err.mean(-1)
    if weight is None:
        return per_agent.mean(), winner
    return (per_agent * weight).sum() / weight.sum().clamp_min(1e-12), winner


def scene_coverage_loss(pred: Tensor, truth: Tensor, agent_mask: Tensor, relax: float = 0.05,
                        fde_weight: float = 1.0) -> Tensor:
    """The joint version of :func:`coverage_loss`: ``pred (B, A, K, T, 2)``, ``truth (B, A, T, 2)``;
    each of the K joint forecasts is scored by the mean over the scene's real agents of their
    errors, and the scene's minimum over K is what counts (the joint metrics' minimum)."""
    m = agent_mask.float()
    dist = (pred - truth[:, :, None]).norm(dim=-1)  # (B, A, K, T)
    err = dist.mean(-1) + fde_weight * dist[..., -1]  # (B, A, K)
    scene_err = (err * m[..., None]).sum(1) / m.sum(1, keepdim=True).clamp_min(1)  # (B, K)
    per_scene = (1 - relax) * scene_err.min(-1).values + relax * scene_err.mean(-1)
    real = (m.sum(1) > 0).float()
    return (per_scene * real).sum() / real.sum().clamp_min(1)
