"""Social-temporal transformer blocks shared by the VQ-VAE, the codebooks and the prior.

Tokens of a scene batch have shape ``(B, A, T, d)`` with an ``agent_mask`` ``(B, A)``. Most of
the work (attention across time, the MLP, cross-attention to an agent's own context) is per
agent, so internally the blocks run on the *packed* real agents only, ``(N, T, d)`` with
``N = agent_mask.sum()``: padding costs nothing there, however large ``A`` is. Only the social
attention (across the agents of a scene at each step) goes back to the padded layout, with
padded agents masked out as keys. :class:`AgentLayout` holds that bookkeeping; build it once per
batch and pass it instead of the mask to skip re-deriving it in every block.

Every block accepts either layout:

* dense: ``x`` (B, A, T, d) and ``agent_mask`` (B, A) bool (or an AgentLayout); the output is
  dense again, with padded agents set to zero;
* packed: ``x`` (N, T, d) and an :class:`AgentLayout`; the output is packed.

Blocks are pre-norm (LayerNorm before each sub-layer, residual around it), which trains more
stably than post-norm; the networks built from them end with their own LayerNorm. With
``cond_dim`` set, every LayerNorm becomes an adaptive LayerNorm: scale, shift and a residual
gate come from a conditioning vector (e.g. the diffusion step embedding), from a zero-initialised
Linear so that the block starts as a plain pre-norm block.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = [
    "AgentLayout",
    "MultiHeadAttention",
    "SocialTemporalBlock",
    "CrossAttentionBlock",
    "TemporalEncoding",
    "sinusoidal_encoding",
    "as_layout",
]


class AgentLayout:
    """Where the real agents of a padded ``(B, A)`` batch are; packs ``(B, A, ...) <-> (N, ...)``.

    Packed agents are ordered scene by scene, agent by agent (row-major over the mask).
    """

    def __init__(self, agent_mask: Tensor, index: Tensor | None = None):
        """``index``: optional packing order, the flattened ``B*A`` position of each packed row
        (every real agent once); default row-major."""
        if agent_mask.dim() != 2:
            raise ValueError(f"agent_mask must be (B, A), got {tuple(agent_mask.shape)}")
        self.agent_mask = agent_mask.bool()
        self.B, self.A = agent_mask.shape
        flat = self.agent_mask.reshape(-1)
        row_major = index is None
        self.index = flat.nonzero().squeeze(1) if row_major else index  # (N,) positions in B*A
        self.N = int(self.index.numel())
        self.is_dense = row_major and self.N == self.B * self.A
        self.scene = torch.div(self.index, self.A, rounding_mode="floor")  # (N,) scene of agent
        self._social_cache: dict | None = None
        # set by repeat(agent_major=True): (S, [(row_start, row_stop, agents per scene), ...])
        self.sample_blocks: tuple[int, list[tuple[int, int, int]]] | None = None

    @property
    def device(self) -> torch.device:
        return self.agent_mask.device

    # ---------------------------------------------------------------- packing
    def pack(self, x: Tensor) -> Tensor:
        """(B, A, *rest) -> (N, *rest)."""
        x = x.reshape(self.B * self.A, *x.shape[2:])
        return x if self.is_dense else x.index_select(0, self.index)

    def unpack(self, x: Tensor, fill: float = 0.0) -> Tensor:
        """(N, *rest) -> (B, A, *rest); padded agents get ``fill``."""
        if not self.is_dense:
            out = x.new_full((self.B * self.A, *x.shape[1:]), fill)
            x = out.index_copy(0, self.index, x)
        return x.reshape(self.B, self.A, *x.shape[1:])

    def expand_cond(self, cond: Tensor | None) -> Tensor | None:
        """Per-scene (B, c) or per-agent (B, A, c) conditioning -> per packed agent (N, c)."""
        if cond is None:
            return None
        if cond.dim() == 2:
            return cond.index_select(0, self.scene)
        if cond.dim() == 3:
            return self.pack(cond)
        raise ValueError(f"cond must be (B, c) or (B, A, c), got {tuple(cond.shape)}")

    def repeat(self, samples: int, agent_major: bool = False) -> tuple["AgentLayout", Tensor]:
        """Layout of ``samples`` copies of every scene, scenes ordered (B, S) -> B*S.

        Returns the new layout and ``source`` (N*S,): for every packed agent of the new layout,
        the index of the same agent in this layout's packing (to gather per-agent tensors such
        as the context or the codebook without recomputing them). Packed rows are ordered
        scene copy by scene copy, or with ``agent_major`` agent by agent with the ``samples``
        copies of each agent adjacent (``source`` is then ``arange(N).repeat_interleave(S)``), so
        per-agent work can treat an agent's samples as one block (see ``fold_memory``).
        """
        mask = self.agent_mask.unsqueeze(1).expand(self.B, samples, self.A).reshape(self.B * samples, self.A)
        if agent_major:
            # scenes sorted by agent count, so scenes of equal count are one contiguous slice of
            # rows and the social attention runs per slice without padding or masks
            counts = self.agent_mask.sum(1)
            order = torch.sort(counts[self.scene], stable=True).indices  # packed agents
            pos = self.index.index_select(0, order)
            b = torch.div(pos, self.A, rounding_mode="floor")
            s = torch.arange(samples, device=self.device)
            index = ((b[:, None] * samples + s) * self.A + (pos % self.A)[:, None]).reshape(-1)
            rep = AgentLayout(mask, index)
            sizes = torch.unique_consecutive(counts[self.scene][order], return_counts=True)
            start, blocks = 0, []
            for count, agents in zip(*(v.tolist() for v in sizes)):
                blocks.append((start, start + agents * samples, count))
                start += agents * samples
            rep.sample_blocks = (samples, blocks)
            return rep, order.repeat_interleave(samples)
        rep = AgentLayout(mask)
        slot = torch.full((self.B * self.A,), -1, dtype=torch.long, device=self.device)
        slot[self.index] = torch.arange(self.N, device=self.device)
        b = torch.div(rep.scene, samples, rounding_mode="floor")
        a = rep.index % self.A
        return rep, slot[b * self.A + a]

    def _social(self) -> dict:
        """Scenes with at least two real agents (the only ones where social attention mixes)."""
        if self._social_cache is None:
            counts = self.agent_mask.sum(1)
            multi = counts >= 2
            if bool(multi.all()):
                rows, sub_mask = None, self.agent_mask
            else:
                rows = multi.index_select(0, self.scene).nonzero().squeeze(1)  # packed rows
                sub_mask = self.agent_mask[multi]
            m = sub_mask.shape[0]
            # position of each selected packed row in the (m, A) grid of multi-agent scenes
            # (any packing order: a scene's rank among the selected scenes, then the agent slot)
            rank = torch.cumsum(multi.long(), 0) - 1
            picked = self.index if rows is None else self.index.index_select(0, rows)
            scene = torch.div(picked, self.A, rounding_mode="floor")
            slot = rank.index_select(0, scene) * self.A + picked % self.A
            self._social_cache = dict(
                rows=rows,
                scenes=m,
                scene=torch.div(slot, self.A, rounding_mode="floor"),
                agent=slot % self.A,
                key_mask=None if bool(sub_mask.all()) else sub_mask,
                grids={},
            )
        return self._social_cache

    def social_grid(self, length: int) -> tuple[Tensor, Tensor | None]:
        """For social attention over ``length`` steps: the row of every (selected agent, step) in
        the (scenes*length*A) grid, and the boolean key mask (scenes*length, 1, A, A) (None when
        no padding): key agent real, or the query itself (so padded rows stay finite)."""
        so = self._social()
        g = so["grids"].get(length)
        if g is None:
            t = torch.arange(length, device=self.device)
            grid = (so["scene"][:, None] * length + t) * self.A + so["agent"][:, None]
            mask = None
            if so["key_mask"] is not None:
                eye = torch.eye(self.A, dtype=torch.bool, device=self.device)
                allowed = so["key_mask"][:, None, :] | eye  # (m, A_query, A_key)
                mask = allowed[:, None, None].expand(so["scenes"], length, 1, self.A, self.A)
                mask = mask.reshape(so["scenes"] * length, 1, self.A, self.A)
            g = so["grids"][length] = (grid.reshape(-1), mask)
        return g


def as_layout(agent_mask: Tensor | AgentLayout) -> AgentLayout:
    return agent_mask if isinstance(agent_mask, AgentLayout) else AgentLayout(agent_mask)


# -------------------------------------------------------------------- attention
class MultiHeadAttention(nn.Module):
    """Multi-head attention on top of ``scaled_dot_product_attention``.

    Self-attention uses one fused ``qkv`` Linear; cross-attention (``cross=True``) a ``q`` Linear
    for the queries and a fused ``kv`` Linear for the memory. ``dropout`` is the dropout on the
    attention weights; it defaults to 0 because on CPU any attention dropout sends SDPA to its
    slow reference path (the blocks put their dropout on the residual branches instead).
    """

    def __init__(self, d: int, heads: int, dropout: float = 0.0, cross: bool = False):
        super().__init__()
        if d % heads:
            raise ValueError(f"d_model {d} is not divisible by heads {heads}")
        self.d, self.heads, self.head_dim = d, heads, d // heads
        self.dropout = dropout
        self.cross = cross
        if cross:
            self.q = nn.Linear(d, d)
            self.kv = nn.Linear(d, 2 * d)
        else:
            self.qkv = nn.Linear(d, 3 * d)
        self.out = nn.Linear(d, d)

    def _heads(self, t: Tensor, parts: int) -> tuple[Tensor, ...]:
        """(n, L, parts*d) -> parts tensors of shape (n, H, L, hd)."""
        n, L, _ = t.shape
        t = t.view(n, L, parts, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
        return t.unbind(0)

    def _attend(self, q: Tensor, k: Tensor, v: Tensor, mask: Tensor | None) -> Tensor:
        p = self.dropout if self.training else 0.0
        return F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p)

    def _merge(self, o: Tensor) -> Tensor:
        """(n, H, L, hd) -> (n, L, d) through the output projection."""
        n, _, L, _ = o.shape
        return self.out(o.transpose(1, 2).reshape(n, L, self.d))

    def forward(self, x: Tensor, mask: Tensor | None = None) -> Tensor:
        """Self-attention over the second-to-last axis of ``x`` (n, L, d)."""
        if mask is None and not torch.is_grad_enabled():  # inference: see _attend_bmm
            n, L, _ = x.shape
            o = _attend_bmm(self.qkv(x).view(n, L, 3, self.heads, self.head_dim), L)
            return self.out(o.view(n, self.heads, L, self.head_dim).transpose(1, 2).reshape(n, L, self.d))
        q, k, v = self._heads(self.qkv(x), 3)
        return self._merge(self._attend(q, k, v, mask))

    def forward_cross(
        self, x: Tensor, memory: Tensor, memory_index: Tensor | None = None
    ) -> Tensor:
        """x (n, L, d) attends to memory (m, Lm, d); row i uses memory[memory_index[i]] (or i)."""
        kv = self.kv(memory)
        if memory_index is not None:
            kv = kv.index_select(0, memory_index)
        (q,) = self._heads(self.q(x), 1)
        k, v = self._heads(kv, 2)
        return self._merge(self._attend(q, k, v, None))

    def fold_memory(self, memory: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Fold the key/value projections of a memory (m, Lm, d) into the query and output
        projections, for many query rows per memory entry (S samples of one agent).

        With ``q_h = x Wq_h^T + bq_h`` the scores are ``q_h . k_hj = x (Wq_h^T k_hj) + bq_h . k_hj``
        and the output ``sum_hj p_hj (Wo_h v_hj) + bo``: per memory entry one (d, H*Lm) score
        matrix, its bias (H*Lm,) and one (H*Lm, d) value matrix, computed once and reused by
        every query row and every reverse step. The same function as ``forward_cross``,
        regrouped (equal up to float rounding). Returns ``(scores_w, scores_b, values)``.
        """
        m, Lm, d = memory.shape
        H, hd = self.heads, self.head_dim
        k, v = self.kv(memory).view(m, Lm, 2, H, hd).unbind(2)  # (m, Lm, H, hd)
        scale = hd**-0.5
        wq = self.q.weight.view(H, hd, d) * scale
        scores_w = torch.einsum("hcd,mjhc->mdhj", wq, k).reshape(m, d, H * Lm)
        scores_b = torch.einsum("hc,mjhc->mhj", self.q.bias.view(H, hd) * scale, k).reshape(m, 1, H * Lm)
        values = torch.einsum("ehc,mjhc->mhje", self.out.weight.view(d, H, hd), v).reshape(m, H * Lm, d)
        return scores_w, scores_b, values

    def forward_cross_folded(self, x: Tensor, folded: tuple[Tensor, Tensor, Tensor]) -> Tensor:
        """x (m*G, L, d), G consecutive rows per memory entry -> (m*G, L, d); ``folded`` from
        :meth:`fold_memory`. Two batched (G*L, d) matmuls per entry, no per-row gathers."""
        scores_w, scores_b, values = folded
        m, d, HL = scores_w.shape
        n, L, _ = x.shape
        scores = torch.baddbmm(scores_b, x.reshape(m, -1, d), scores_w)  # (m, G*L, H*Lm)
        p = torch.softmax(scores.view(m, -1, self.heads, HL // self.heads), dim=-1)
        o = torch.baddbmm(self.out.bias.view(1, 1, d), p.view(m, -1, HL), values)
        return o.view(n, L, d)

    def _social_blocks(self, x: Tensor, samples: int, blocks: list[tuple[int, int, int]]) -> Tensor:
        """Social attention on a sorted sample layout (``AgentLayout.repeat(agent_major=True)``):
        per slice of scenes with the same agent count A, rows (scenes, A, S, L) attend across A
        at each (sample, step), with no padding, mask or scatter."""
        L, d = x.shape[1], self.d
        H, hd = self.heads, self.head_dim
        outs = []
        for start, stop, count in blocks:
            xs = x[start:stop]
            if count == 1:  # lone agents: their value vector, through the output projection
                outs.append(F.linear(xs, *self._value_out()))
                continue
            scenes = (stop - start) // (count * samples)
            qkv = self.qkv(xs).view(scenes, count, samples * L, 3, H, hd)
            outs.append(self.out(_attend_across(qkv).reshape(stop - start, L, d)))
        return outs[0] if len(outs) == 1 else torch.cat(outs)

    def _value_out(self) -> tuple[Tensor, Tensor]:
        """Weight and bias of ``out(value(x))`` as one Linear (the attention output of an agent
        alone in its scene): ``Wo (Wv x + bv) + bo = (Wo Wv) x + (Wo bv + bo)``."""
        d = self.d
        wv, bv = self.qkv.weight[2 * d :], self.qkv.bias[2 * d :]
        return self.out.weight @ wv, torch.addmv(self.out.bias, self.out.weight, bv)

    def forward_social(self, x: Tensor, layout: AgentLayout) -> Tensor:
        """Attention across the agents of a scene at each step; x packed (N, L, d).

        Only scenes with two or more real agents are attended over (for a lone agent the
        softmax has one entry, so its output is exactly its value vector).
        """
        if layout.sample_blocks is not None and not torch.is_grad_enabled():
            return self._social_blocks(x, *layout.sample_blocks)
        N, L, d = x.shape
        H, hd, A = self.heads, self.head_dim, layout.A
        so = layout._social()
        w, b = self.qkv.weight, self.qkv.bias
        if not so["scenes"]:  # every agent is alone in its scene: only its value is needed
            if not torch.is_grad_enabled():
                return F.linear(x, *self._value_out())
            return self.out(F.linear(x, w[2 * d :], b[2 * d :]))
        rows = so["rows"]
        if rows is None:
            sel = self.qkv(x)
        else:
            sel = self.qkv(x.index_select(0, rows))
        grid, mask = layout.social_grid(L)
        n = so["scenes"] * L
        dense = sel.new_zeros(n * A, 3 * d).index_copy(0, grid, sel.reshape(-1, 3 * d))
        q, k, v = dense.view(n, A, 3, H, hd).permute(2, 0, 3, 1, 4).unbind(0)
        o = self._attend(q, k, v, mask)  # (n, H, A, hd)
        o = o.transpose(1, 2).reshape(n * A, d).index_select(0, grid).view(sel.shape[0], L, d)
        if rows is not None:  # lone agents: their value vector
            o = F.linear(x, w[2 * d :], b[2 * d :]).index_copy(0, rows, o)
        return self.out(o)


# -------------------------------------------------------------------- small attention
# The networks' heads are tiny (head_dim 8, 12 steps, a few agents): scaled_dot_product_attention
# then spends its time on per-(row, head) overhead. These inference-only forms give the same
# function (up to float rounding) at 1.3-6x less time on CPU (bench: docs/study/BENCHMARKS.md).


def _attend_bmm(qkv: Tensor, L: int) -> Tensor:
    """qkv (n, L, 3, H, hd) -> (n*H, L, hd): self-attention over L as two batched matmuls."""
    n, _, _, H, hd = qkv.shape
    q, k, v = qkv.permute(2, 0, 3, 1, 4).reshape(3, n * H, L, hd).unbind(0)
    scores = torch.baddbmm(q.new_empty(()), q, k.transpose(1, 2), beta=0.0, alpha=hd**-0.5)
    return torch.bmm(torch.softmax(scores, dim=-1), v)


def _attend_across(qkv: Tensor) -> Tensor:
    """qkv (scenes, A, P, 3, H, hd) -> (scenes, A, P, H, hd): attention across the A agents at
    each of the P positions. Few agents: broadcast products (no per-position matmul call), in
    tiles of P that keep the (scenes, A, A, tile, H, hd) product near 4 MB; more: batched matmuls."""
    m, A, P, _, H, hd = qkv.shape
    if A > 6:
        q, k, v = qkv.permute(3, 0, 2, 4, 1, 5).reshape(3, m * P * H, A, hd).unbind(0)
        scores = torch.baddbmm(q.new_empty(()), q, k.transpose(1, 2), beta=0.0, alpha=hd**-0.5)
        o = torch.bmm(torch.softmax(scores, dim=-1), v).view(m, P, H, A, hd)
        return o.permute(0, 3, 1, 2, 4)
    out = qkv.new_empty(m, A, P, H, hd)
    tile = max(16, (1 << 20) // (m * A * A * H * hd))
    for s in range(0, P, tile):
        q, k, v = qkv[:, :, s : s + tile].unbind(3)  # (m, A, p, H, hd)
        scores = (q.unsqueeze(2) * k.unsqueeze(1)).sum(-1).mul_(hd**-0.5)  # (m, A_q, A_k, p, H)
        p = torch.softmax(scores, dim=2)
        torch.sum(p.unsqueeze(-1) * v.unsqueeze(1), dim=2, out=out[:, :, s : s + tile])
    return out


# -------------------------------------------------------------------- helpers
def _broadcast_cond(cond: Tensor, x: Tensor) -> Tensor:
    """Reshape a conditioning tensor so it broadcasts over the token axis of ``x`` (..., L, d).

    ``cond`` has the leading dims of ``x`` (without L) or fewer (then it is per leading group, e.g.
    (B, c) for x (B, A, T, d)).
    """
    lead = x.dim() - 2
    if cond.dim() - 1 < lead:
        cond = cond.reshape(cond.shape[0], *([1] * (lead - cond.dim() + 1)), cond.shape[-1])
    return cond.unsqueeze(-2)


class _Modulation(nn.Module):
    """adaLN: (shift, scale, gate) per sub-layer from a conditioning vector; starts as identity."""

    def __init__(self, cond_dim: int, d: int, sublayers: int):
        super().__init__()
        self.sublayers = sublayers
        self.proj = nn.Sequential(nn.SiLU(), nn.Linear(cond_dim, 3 * sublayers * d))
        nn.init.zeros_(self.proj[1].weight)
        nn.init.zeros_(self.proj[1].bias)

    def forward(self, cond: Tensor, x: Tensor) -> list[tuple[Tensor, Tensor, Tensor]]:
        if cond.dim() == 2 and cond.shape[0] == 1:  # one vector for every row (the sampler's step)
            m = self.proj(cond)[0].chunk(3 * self.sublayers)  # 1-D: see _norm_modulate, _residual
        else:
            m = _broadcast_cond(self.proj(cond), x).chunk(3 * self.sublayers, dim=-1)
        return [(m[3 * i], 1 + m[3 * i + 1], 1 + m[3 * i + 2]) for i in range(self.sublayers)]


def _modulations(modulation, cond, x):
    if modulation is None:
        return None
    if cond is None:
        raise ValueError("this block was built with cond_dim and needs cond")
    return modulation(cond, x)


def _modulate(h: Tensor, mods, i: int) -> Tensor:
    """adaLN: scale and shift a normalised input (identity without conditioning)."""
    if mods is None:
        return h
    shift, scale, _ = mods[i]
    return h * scale + shift


def _modulated(h: Tensor, mods, i: int) -> Tensor:
    """Gate a sub-layer's output before the residual sum (identity without conditioning)."""
    return h if mods is None else h * mods[i][2]


def _norm_modulate(norm: nn.LayerNorm, h: Tensor, mods, i: int) -> Tensor:
    """``_modulate(norm(h))``; a shared (1-D) scale and shift become the LayerNorm's own affine,
    one pass over ``h`` instead of three."""
    if mods is not None and mods[i][0].dim() == 1 and not norm.elementwise_affine:
        shift, scale, _ = mods[i]
        return F.layer_norm(h, norm.normalized_shape, scale, shift, norm.eps)
    return _modulate(norm(h), mods, i)


def _residual(x: Tensor, h: Tensor, mods, i: int) -> Tensor:
    """``x + _modulated(h)``; with a shared (1-D) gate as one fused multiply-add."""
    if mods is not None and mods[i][2].dim() == 1:
        return torch.addcmul(x, h, mods[i][2])
    return x + _modulated(h, mods, i)


def _mlp(d: int, mlp_dim: int, dropout: float) -> nn.Sequential:
    # no dropout inside: on CPU every dropout mask costs about as much as a small matmul; the
    # blocks drop out the residual branches instead
    return nn.Sequential(nn.Linear(d, mlp_dim), nn.GELU(), nn.Linear(mlp_dim, d))


# -------------------------------------------------------------------- blocks
class SocialTemporalBlock(nn.Module):
    """Pre-norm block: temporal self-attention, social self-attention, position-wise MLP.

    forward(x, agent_mask, cond=None):
      * x (B, A, T, d) with agent_mask (B, A) bool or AgentLayout -> (B, A, T, d), padding zeroed;
      * x (N, T, d) packed with an AgentLayout -> (N, T, d).
    cond (only with ``cond_dim``): (B, cond_dim) or (B, A, cond_dim) in the dense form,
    (N, cond_dim) in the packed form (see ``AgentLayout.expand_cond``).
    ``social=False`` drops the social attention (a plain transformer layer per agent). Agents
    alone in their scene (all of them when A == 1) skip the attention itself: with one key the
    softmax is 1 and the output is the agent's projected value, computed directly. So results do
    not depend on how scenes are batched or padded.
    """

    def __init__(
        self,
        d: int,
        heads: int,
        mlp_dim: int,
        dropout: float = 0.0,
        cond_dim: int | None = None,
        social: bool = True,
        attn_dropout: float = 0.0,
    ):
        super().__init__()
        affine = cond_dim is None
        self.temporal = MultiHeadAttention(d, heads, attn_dropout)
        self.social = MultiHeadAttention(d, heads, attn_dropout) if social else None
        self.mlp = _mlp(d, mlp_dim, dropout)
        self.norm_t = nn.LayerNorm(d, elementwise_affine=affine)
        self.norm_s = nn.LayerNorm(d, elementwise_affine=affine) if social else None
        self.norm_m = nn.LayerNorm(d, elementwise_affine=affine)
        self.drop = nn.Dropout(dropout)
        self.modulation = _Modulation(cond_dim, d, 3) if cond_dim is not None else None

    def forward(
        self, x: Tensor, agent_mask: Tensor | AgentLayout, cond: Tensor | None = None
    ) -> Tensor:
        layout = as_layout(agent_mask)
        if x.dim() == 4:
            y = self._forward_packed(layout.pack(x), layout, layout.expand_cond(cond))
            return layout.unpack(y)
        if x.dim() != 3 or x.shape[0] != layout.N:
            raise ValueError(f"packed x must be (N={layout.N}, T, d), got {tuple(x.shape)}")
        return self._forward_packed(x, layout, cond)

    def _forward_packed(self, x: Tensor, layout: AgentLayout, cond: Tensor | None) -> Tensor:
        mods = _modulations(self.modulation, cond, x)
        x = _residual(x, self.drop(self.temporal(_norm_modulate(self.norm_t, x, mods, 0))), mods, 0)
        if self.social is not None:
            h = self.social.forward_social(_norm_modulate(self.norm_s, x, mods, 1), layout)
            x = _residual(x, self.drop(h), mods, 1)
        h = self.mlp(_norm_modulate(self.norm_m, x, mods, 2))
        return _residual(x, self.drop(h), mods, 2)


class CrossAttentionBlock(nn.Module):
    """Pre-norm block: cross-attention from an agent's tokens to a memory of the SAME agent, + MLP.

    forward(x, memory, cond=None, memory_index=None):
      x (..., L, d) and memory (..., Lm, d) with the same leading dims (e.g. (B, A) or (N,));
      or x (n, L, d), memory (m, Lm, d) and memory_index (n,) long: row i of x attends to
      memory[memory_index[i]] (the memory's K/V are projected once and gathered, e.g. to decode
      many samples of the same scene).
    cond (only with ``cond_dim``): x's leading dims or fewer, e.g. (B, c) for x (B, A, L, d).
    ``mlp=False`` keeps only the cross-attention sub-layer.
    """

    def __init__(
        self,
        d: int,
        heads: int,
        mlp_dim: int,
        dropout: float = 0.0,
        cond_dim: int | None = None,
        mlp: bool = True,
        attn_dropout: float = 0.0,
    ):
        super().__init__()
        affine = cond_dim is None
        self.attn = MultiHeadAttention(d, heads, attn_dropout, cross=True)
        self.norm_q = nn.LayerNorm(d, elementwise_affine=affine)
        self.norm_mem = nn.LayerNorm(d)
        self.mlp = _mlp(d, mlp_dim, dropout) if mlp else None
        self.norm_m = nn.LayerNorm(d, elementwise_affine=affine) if mlp else None
        self.drop = nn.Dropout(dropout)
        self.modulation = (
            _Modulation(cond_dim, d, 2 if mlp else 1) if cond_dim is not None else None
        )

    def fold(self, memory: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Per-entry tensors of a memory (m, Lm, d) for ``forward(..., folded=)``: compute once,
        then run any number of calls whose rows share the memory (see ``fold_memory``)."""
        return self.attn.fold_memory(self.norm_mem(memory))

    def forward(
        self,
        x: Tensor,
        memory: Tensor | None,
        cond: Tensor | None = None,
        memory_index: Tensor | None = None,
        folded: tuple[Tensor, Tensor, Tensor] | None = None,
    ) -> Tensor:
        """``folded`` (from :meth:`fold`, memory None): x (m*G, L, d), rows grouped G per entry."""
        if folded is not None:
            mods = _modulations(self.modulation, cond, x)
            h = self.attn.forward_cross_folded(_norm_modulate(self.norm_q, x, mods, 0), folded)
            x = _residual(x, self.drop(h), mods, 0)
            if self.mlp is not None:
                h = self.mlp(_norm_modulate(self.norm_m, x, mods, 1))
                x = _residual(x, self.drop(h), mods, 1)
            return x
        shape = x.shape
        xf = x.reshape(-1, shape[-2], shape[-1])
        mf = memory.reshape(-1, memory.shape[-2], memory.shape[-1])
        if memory_index is None and mf.shape[0] != xf.shape[0]:
            raise ValueError(
                f"x {tuple(shape)} and memory {tuple(memory.shape)} differ in leading dims; "
                "pass memory_index"
            )
        mods = _modulations(self.modulation, cond, x)
        h = _modulate(self.norm_q(x), mods, 0).reshape(xf.shape)
        h = self.attn.forward_cross(h, self.norm_mem(mf), memory_index).reshape(shape)
        x = x + _modulated(self.drop(h), mods, 0)
        if self.mlp is not None:
            h = self.mlp(_modulate(self.norm_m(x), mods, 1))
            x = x + _modulated(self.drop(h), mods, 1)
        return x


# -------------------------------------------------------------------- positions
def sinusoidal_encoding(length: int, d: int, base: float = 10000.0) -> Tensor:
    """The fixed (length, d) sinusoidal table of Vaswani et al."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, d, 2, dtype=torch.float32) * (-math.log(base) / d))
    pe = torch.zeros(length, d)
    pe[:, 0::2] = torch.sin(pos * freq)
    pe[:, 1::2] = torch.cos(pos * freq[: d // 2])
    return pe


class TemporalEncoding(nn.Module):
    """Adds a temporal positional encoding to tokens (..., L, d), L <= length.

    ``kind``: "learned" (a (length, d) table initialised from the sinusoidal one, so it starts
    informative) or "sinusoidal" (fixed).
    """

    def __init__(self, d: int, length: int, kind: str = "learned"):
        super().__init__()
        pe = sinusoidal_encoding(length, d)
        if kind == "learned":
            self.pe = nn.Parameter(pe)
        elif kind == "sinusoidal":
            self.register_buffer("pe", pe, persistent=False)
        else:
            raise ValueError(f"unknown positional encoding {kind!r}")

    def forward(self, x: Tensor) -> Tensor:
        return x + self.pe[: x.shape[-2]]
