"""Stage 2 network: the denoiser of the discrete-diffusion code prior.

It reads the noised code tokens of every agent of a scene (C codes + [MASK]), the diffusion
step and the frozen stage-1 context ``h_ctx``, and predicts logits of the clean codes ``x0``
(the x0-parametrisation of VQ-Diffusion). Per layer: a social-temporal block over the code
tokens (time within each agent, then across the agents of the scene), then cross-attention
from each agent's tokens to its own context tokens; the step enters every sub-layer by
adaptive LayerNorm. The diffusion math lives in :mod:`lrvq.diffusion`.

With ``prior.context_dropout > 0`` it also holds a learned null memory that stands in for a
dropped context: the same network is then the unconditional prior of classifier-free guidance
(Ho & Salimans 2022; for VQ-Diffusion, Tang et al. 2022), see ``LRVQ.sample_codes``.

Everything runs on packed real agents (:class:`AgentLayout`); ``forward_packed`` also takes
``memory_index`` so that S samples of a scene share one context (sampling draws 200 guesses
per scene without re-encoding the past).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .blocks import AgentLayout, CrossAttentionBlock, SocialTemporalBlock, TemporalEncoding, as_layout, sinusoidal_encoding


class StepEmbedding(nn.Module):
    """Diffusion step t (LongTensor) -> conditioning vector, sinusoidal then an MLP."""

    def __init__(self, d: int, max_steps: int):
        super().__init__()
        self.register_buffer("table", sinusoidal_encoding(max_steps + 1, d), persistent=False)
        self.mlp = nn.Sequential(nn.Linear(d, 2 * d), nn.SiLU(), nn.Linear(2 * d, d))

    def forward(self, t: Tensor) -> Tensor:
        return self.mlp(self.table[t])


class CodeDenoiser(nn.Module):
    """``CodeDenoiser(num_codes, future_len, context_dim, prior_cfg)`` -> x0 logits (.., T, C)."""

    def __init__(self, num_codes: int, future_len: int, context_dim: int, cfg):
        super().__init__()
        d = cfg.d_model
        self.num_codes = num_codes
        self.token = nn.Embedding(num_codes + 1, d)  # + [MASK]
        self.pos = TemporalEncoding(d, future_len)
        self.step = StepEmbedding(d, cfg.steps)
        self.context = nn.Sequential(nn.Linear(context_dim, d), nn.LayerNorm(d))
        # the memory of a dropped context (every context token replaced by it); only in models
        # trained with context dropout, so older checkpoints load unchanged
        self.null_context = nn.Parameter(torch.randn(d)) if getattr(cfg, "context_dropout", 0.0) > 0 else None
        self.blocks = nn.ModuleList(
            SocialTemporalBlock(d, cfg.heads, cfg.mlp_dim, cfg.dropout, cond_dim=d) for _ in range(cfg.layers)
        )
        self.cross = nn.ModuleList(
            CrossAttentionBlock(d, cfg.heads, cfg.mlp_dim, cfg.dropout, cond_dim=d) for _ in range(cfg.layers)
        )
        self.norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, num_codes)

    def forward_packed(
        self,
        x_t: Tensor,
        t: Tensor,
        h_ctx: Tensor,
        layout: AgentLayout,
        memory_index: Tensor | None = None,
        drop_context: Tensor | None = None,
    ) -> Tensor:
        """x_t (n, T) tokens, t (n,) steps, h_ctx (m, Tp, d_ctx) -> logits (n, T, C).

        Row i's context is ``h_ctx[memory_index[i]]`` (or ``h_ctx[i]`` without an index);
        ``drop_context`` (m,) bool replaces those contexts by the null memory.
        """
        x = self.pos(self.token(x_t))
        cond = self.step(t)
        memory = self.context(h_ctx)
        if drop_context is not None:
            memory = torch.where(drop_context[:, None, None], self._null_memory(memory), memory)
        for block, cross in zip(self.blocks, self.cross):
            x = block(x, layout, cond)
            x = cross(x, memory, cond, memory_index=memory_index)
        return self.head(self.norm(x))

    def _null_memory(self, like: Tensor) -> Tensor:
        if self.null_context is None:
            raise ValueError("this prior was trained without context dropout (prior.context_dropout=0), "
                             "so it has no unconditional form: classifier-free guidance needs a prior "
                             "trained with prior.context_dropout > 0")
        return self.null_context.to(like.dtype).expand_as(like)

    @property
    def has_null_context(self) -> bool:
        """Whether this prior can run without context (trained with context dropout)."""
        return self.null_context is not None

    def fold_context(self, h_ctx: Tensor, null: bool = False) -> list[tuple[Tensor, Tensor, Tensor]]:
        """Per-agent context tensors of every cross-attention layer (m, Tp, d_ctx) -> folded
        keys/values (see ``CrossAttentionBlock.fold``): the sampler computes them once per
        agent for all its guesses and all reverse steps. ``null``: those of the null memory
        instead (the unconditional prior), in the same shapes."""
        memory = self.context(h_ctx)
        if null:
            memory = self._null_memory(memory)
        return [cross.fold(memory) for cross in self.cross]

    def forward_samples(
        self, x_t: Tensor, t: int, folded: list[tuple[Tensor, Tensor, Tensor]], layout: AgentLayout
    ) -> Tensor:
        """Sampling form of ``forward_packed``: x_t (m*S, T) tokens of S guesses per agent, rows
        agent-major (``AgentLayout.repeat(S, agent_major=True)``), all at the same step ``t``;
        ``folded`` from :meth:`fold_context` -> logits (m*S, T, C). The step embedding and its
        modulations are computed once, not per row."""
        x = self.pos(self.token(x_t))
        cond = self.step(torch.full((1,), int(t), dtype=torch.long, device=x_t.device))
        for block, cross, fold in zip(self.blocks, self.cross, folded):
            x = block(x, layout, cond)
            x = cross(x, None, cond, folded=fold)
        return self.head(self.norm(x))

    def forward(self, x_t: Tensor, t: Tensor, h_ctx: Tensor, agent_mask: Tensor | AgentLayout,
                drop_context: Tensor | None = None) -> Tensor:
        """Padded form: x_t (B, A, T), t (B,), h_ctx (B, A, Tp, d_ctx) -> logits (B, A, T, C);
        ``drop_context`` (B,) bool: those scenes' contexts are replaced by the null memory."""
        layout = as_layout(agent_mask)
        t_agents = t.index_select(0, layout.scene)
        drop = drop_context.index_select(0, layout.scene) if drop_context is not None else None
        logits = self.forward_packed(layout.pack(x_t), t_agents, layout.pack(h_ctx), layout, drop_context=drop)
        return layout.unpack(logits)
