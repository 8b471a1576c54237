"""Codebooks of the VQ-VAE: static, full-rank instance-based, low-rank instance-based (LRVQ).

All three share one interface::

    e_c = codebook(h_ctx, agent_mask, lambda_xi)

with ``h_ctx`` the context features (B, A, Tp, d) and the result the per-agent conditioned
codebook (B, A, C, D_r) (the static one returns an expanded view of its (C, D_r) table; padded
agents of the instance codebooks get zeros). The same call on packed features (N, Tp, d) with an
:class:`~lrvq.models.blocks.AgentLayout` returns (N, C, D_r).

* :class:`StaticCodebook`: a learned table ``e`` (C x D_r) shared by all agents, with row-wise
  l2-normalised rows (``model.static_l2``, the paper's baseline: the low-rank codebook at
  ``lambda_xi = 0``) or used raw as in a standard VQ-VAE.
* :class:`FullRankCodebook`: C learned query tokens cross-attend to the agent's context tokens,
  go through a social-temporal block (self-attention among the C tokens, then across the agents
  of the scene), and a Linear to D_r gives the C rows directly; no shared table, ``lambda_xi``
  unused.
* :class:`LowRankCodebook` (the paper's contribution): r learned tokens ``B`` (r x d) become
  ``B_ctx = f_xi(B, h_ctx)`` the same way (cross-attention to the agent's context, then a
  social-temporal block among the r tokens), a Linear to D_r gives ``B_ctx`` (r x D_r), and with
  a learned ``A`` (r x C) the instance codebook is ``xi = A^T B_ctx`` (C x D_r). The conditioned
  codebook is ``e_c = l2norm(e) + lambda_xi * l2norm(xi)`` with row-wise l2 normalisation.

Also: :func:`lambda_xi` (the cosine ramp of the instance part), :func:`quantize`
(nearest codeword, straight-through estimator, embedding and commitment losses over real agents)
and :func:`codebook_usage` (perplexity and fraction of codewords used).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .blocks import AgentLayout, CrossAttentionBlock, SocialTemporalBlock, as_layout

__all__ = [
    "Codebook",
    "StaticCodebook",
    "FullRankCodebook",
    "LowRankCodebook",
    "build_codebook",
    "lambda_xi",
    "lambda_xi_schedule",
    "quantize",
    "lookup",
    "codebook_usage",
]


def lambda_xi(progress: float | Tensor) -> float | Tensor:
    """Cosine ramp of the instance codebook's weight: 0 at progress 0, 1 at progress >= 1."""
    if isinstance(progress, Tensor):
        return 0.5 * (1 - torch.cos(math.pi * progress.clamp(0.0, 1.0)))
    p = min(max(float(progress), 0.0), 1.0)
    return 0.5 * (1 - math.cos(math.pi * p))


lambda_xi_schedule = lambda_xi


class Codebook(nn.Module):
    """Base class: ``forward(h_ctx, agent_mask, lambda_xi) -> e_c``."""

    size: int  # C
    dim: int  # D_r
    conditioned: bool = False  # whether e_c depends on the context

    def forward(
        self, h_ctx: Tensor, agent_mask: Tensor | AgentLayout, lambda_xi: float | Tensor = 1.0
    ) -> Tensor:
        layout = as_layout(agent_mask)
        if h_ctx.dim() == 4:
            return layout.unpack(self.forward_packed(layout.pack(h_ctx), layout, lambda_xi))
        return self.forward_packed(h_ctx, layout, lambda_xi)

    def forward_packed(
        self, h_ctx: Tensor, layout: AgentLayout, lambda_xi: float | Tensor = 1.0
    ) -> Tensor:
        """Packed features (N, Tp, d) -> (N, C, D_r)."""
        raise NotImplementedError


class StaticCodebook(Codebook):
    """A learned (C, D_r) table shared by all agents: l2-normalised rows (``l2=True``, the
    paper's static baseline, equal to the low-rank codebook at lambda_xi = 0) or raw (a
    standard VQ-VAE)."""

    def __init__(self, size: int, dim: int, l2: bool = True, eps: float = 1e-6):
        super().__init__()
        self.size, self.dim, self.l2, self.eps = size, dim, l2, eps
        init = torch.randn(size, dim) if l2 else torch.empty(size, dim).uniform_(-1.0 / size, 1.0 / size)
        self.weight = nn.Parameter(init)

    def table(self) -> Tensor:
        return F.normalize(self.weight, dim=-1, eps=self.eps) if self.l2 else self.weight

    def forward(self, h_ctx, agent_mask, lambda_xi=1.0):
        if h_ctx.dim() == 4:
            B, A = h_ctx.shape[:2]
            return self.table().expand(B, A, self.size, self.dim)
        return self.table().expand(h_ctx.shape[0], self.size, self.dim)

    def forward_packed(self, h_ctx, layout, lambda_xi=1.0):
        return self.table().expand(h_ctx.shape[0], self.size, self.dim)


class _TokenConditioner(nn.Module):
    """f(tokens, h_ctx): learned tokens cross-attend to the agent's context, then go through
    social-temporal blocks (self-attention among the tokens, attention across agents, MLP), a
    LayerNorm and a Linear to ``out_dim``. Packed: h_ctx (N, Tp, d) -> (N, n_tokens, out_dim)."""

    def __init__(
        self,
        n_tokens: int,
        d: int,
        heads: int,
        mlp_dim: int,
        dropout: float,
        out_dim: int,
        layers: int = 1,
        social: bool = True,
    ):
        super().__init__()
        self.tokens = nn.Parameter(torch.randn(n_tokens, d) * 0.02)
        self.cross = nn.ModuleList(
            CrossAttentionBlock(d, heads, mlp_dim, dropout, mlp=False) for _ in range(layers)
        )
        self.blocks = nn.ModuleList(
            SocialTemporalBlock(d, heads, mlp_dim, dropout, social=social) for _ in range(layers)
        )
        self.norm = nn.LayerNorm(d)
        self.out = nn.Linear(d, out_dim)

    def forward(self, h_ctx: Tensor, layout: AgentLayout) -> Tensor:
        x = self.tokens.expand(h_ctx.shape[0], *self.tokens.shape)
        for cross, block in zip(self.cross, self.blocks):
            x = cross(x, h_ctx)
            x = block(x, layout)
        return self.out(self.norm(x))


class FullRankCodebook(Codebook):
    """C learned query tokens, conditioned on the agent's context, give all C rows directly."""

    conditioned = True

    def __init__(
        self,
        size: int,
        dim: int,
        d: int,
        heads: int,
        mlp_dim: int,
        dropout: float = 0.0,
        layers: int = 1,
        social: bool = True,
    ):
        super().__init__()
        self.size, self.dim = size, dim
        self.f = _TokenConditioner(size, d, heads, mlp_dim, dropout, dim, layers, social)

    def forward_packed(self, h_ctx, layout, lambda_xi=1.0):
        return self.f(h_ctx, layout)


class LowRankCodebook(Codebook):
    """e_c = l2norm(e) + lambda_xi * l2norm(A^T B_ctx), B_ctx = f_xi(B, h_ctx) (r x D_r)."""

    conditioned = True

    def __init__(
        self,
        size: int,
        dim: int,
        rank: int,
        d: int,
        heads: int,
        mlp_dim: int,
        dropout: float = 0.0,
        layers: int = 1,
        social: bool = True,
        eps: float = 1e-6,
    ):
        super().__init__()
        self.size, self.dim, self.rank, self.eps = size, dim, rank, eps
        self.weight = nn.Parameter(torch.randn(size, dim))  # e, the static part
        self.A = nn.Parameter(torch.randn(rank, size) / math.sqrt(rank))
        self.f = _TokenConditioner(rank, d, heads, mlp_dim, dropout, dim, layers, social)

    def instance(self, h_ctx: Tensor, layout: AgentLayout) -> Tensor:
        """xi = A^T B_ctx, packed (N, C, D_r) (not normalised)."""
        b_ctx = self.f(h_ctx, layout)  # (N, r, D_r)
        return torch.matmul(self.A.t(), b_ctx)  # (C, r) @ (N, r, D_r) -> (N, C, D_r)

    def forward_packed(self, h_ctx, layout, lambda_xi=1.0):
        e = F.normalize(self.weight, dim=-1, eps=self.eps)
        xi = F.normalize(self.instance(h_ctx, layout), dim=-1, eps=self.eps)
        return e + lambda_xi * xi


def build_codebook(cfg) -> Codebook:
    """The codebook named by ``cfg.codebook`` (a ModelConfig)."""
    kind = cfg.codebook
    C, D = cfg.codebook_size, cfg.code_dim
    layers = getattr(cfg, "codebook_layers", 1)
    social = getattr(cfg, "codebook_social", True)
    if kind == "static":
        return StaticCodebook(C, D, l2=getattr(cfg, "static_l2", True))
    if kind == "full_rank":
        return FullRankCodebook(
            C, D, cfg.d_model, cfg.heads, cfg.mlp_dim, cfg.dropout, layers, social
        )
    if kind == "low_rank":
        return LowRankCodebook(
            C, D, cfg.rank, cfg.d_model, cfg.heads, cfg.mlp_dim, cfg.dropout, layers, social
        )
    raise ValueError(f"unknown codebook {kind!r} (static | full_rank | low_rank)")


# -------------------------------------------------------------------- quantisation
def _mask_weights(shape_lead: torch.Size, agent_mask: Tensor | None, device) -> Tensor | None:
    if agent_mask is None:
        return None
    if agent_mask.shape != shape_lead:
        raise ValueError(
            f"agent_mask {tuple(agent_mask.shape)} does not match {tuple(shape_lead)}"
        )
    return agent_mask.to(device=device)


def _masked_mean(err: Tensor, mask: Tensor | None) -> Tensor:
    """Mean of err (..., T, D) over everything, counting only agents where mask (...) is True."""
    if mask is None:
        return err.mean()
    per_agent = err.mean(dim=(-2, -1))
    n = mask.sum().clamp_min(1)
    return (per_agent * mask).sum() / n


def quantize(
    z: Tensor, e_c: Tensor, agent_mask: Tensor | None = None
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Nearest-codeword quantisation of every step of every agent.

    z: (..., T, D) encoder outputs; e_c: (..., C, D) codebooks with the same leading dims
    (e.g. (B, A) or packed (N,)); agent_mask: (...) bool, True for real agents (None: all real).

    Returns ``(z_q_st, codes, emb_loss, commit_loss)``: the quantised vectors with the
    straight-through estimator ``z + (z_q - z).detach()``, the codes (..., T) long, the
    embedding loss mean ||sg[z] - e||^2 and the commitment loss mean ||z - sg[e]||^2, both
    averaged over the steps and dimensions of real agents only.
    """
    if z.shape[:-2] != e_c.shape[:-2] or z.shape[-1] != e_c.shape[-1]:
        raise ValueError(f"z {tuple(z.shape)} and e_c {tuple(e_c.shape)} do not match")
    with torch.no_grad():
        # ||z||^2 is constant per row, so argmin of ||e||^2 - 2 z.e is the nearest codeword.
        dist = (e_c * e_c).sum(-1).unsqueeze(-2) - 2 * torch.matmul(z, e_c.transpose(-1, -2))
        codes = dist.argmin(-1)  # (..., T)
    z_q = lookup(codes, e_c)
    mask = _mask_weights(z.shape[:-2], agent_mask, z.device)
    emb_loss = _masked_mean((z.detach() - z_q).pow(2), mask)
    commit_loss = _masked_mean((z - z_q.detach()).pow(2), mask)
    z_q_st = z + (z_q - z).detach()
    return z_q_st, codes, emb_loss, commit_loss


def lookup(codes: Tensor, e_c: Tensor) -> Tensor:
    """Codewords of ``codes`` (..., T) in per-agent codebooks ``e_c`` (..., C, D): (..., T, D)."""
    index = codes.unsqueeze(-1).expand(*codes.shape, e_c.shape[-1])
    return torch.gather(e_c.expand(*codes.shape[:-1], *e_c.shape[-2:]), -2, index)


@torch.no_grad()
def codebook_usage(codes: Tensor, agent_mask: Tensor | None, size: int) -> dict[str, Tensor]:
    """Perplexity (exp of the entropy of code frequencies) and fraction of codewords used.

    codes: (..., T) long; agent_mask: (...) bool or None (all real); size: C.
    """
    if agent_mask is not None:
        codes = codes[agent_mask.to(codes.device)]
    counts = torch.bincount(codes.reshape(-1), minlength=size).float()
    total = counts.sum()
    if total == 0:
        zero = counts.new_zeros(())
        return {"perplexity": zero, "usage": zero}
    p = counts / total
    entropy = -(p[p > 0] * p[p > 0].log()).sum()
    return {"perplexity": entropy.exp(), "usage": (counts > 0).float().mean()}
