"""Stage 1 of LRVQ: a VQ-VAE over future trajectories, conditioned on the scene's past.

Normalisation: every agent is shifted so that its last observed position is the origin and
divided by ``scale``; with ``speed_frame = f > 0``, by ``scale * max(v, f) / f`` instead, ``v`` the
scene's mean observed step length (a speed-normalised frame: a scene faster than ``f`` is seen
moving at ``f``, so speeds beyond the training data's map into its range; slower scenes unchanged).
With ``cv_frame``, future offsets are taken from each agent's constant-velocity extrapolation
``last + t * v`` (``v`` its last observed step, as the CV baseline) instead of from ``last``: the
posterior encoder sees, and the decoder outputs, the deviation from constant velocity.

Networks (all pre-norm social-temporal transformer blocks, ``cfg.layers`` per network, see
:mod:`lrvq.models.blocks`):

* context encoder ``E_ctx``: Linear embedding of (relative position, velocity) of the past,
  plus an embedding of the agent's offset from the scene centre (so the social attention knows
  where the neighbours are; the per-agent frames alone hide it), learned temporal encoding,
  social-temporal blocks, LayerNorm -> ``h_ctx`` (B, A, Tp, d);
* posterior encoder ``E``: the same embedding of the future, then per layer a social-temporal
  block and a cross-attention block from the future tokens to the agent's ``h_ctx``, LayerNorm,
  Linear to ``D_r`` -> ``z`` (B, A, T, D_r);
* codebook (static | full_rank | low_rank) -> ``e_c`` (B, A, C, D_r); nearest-codeword
  quantisation with the straight-through estimator;
* decoder ``G``: Linear D_r -> d, learned temporal encoding, per layer a social-temporal block
  and (``decoder_context``, default on) a cross-attention block to the agent's ``h_ctx`` (the
  decoder then knows the past, which helps reconstruction), LayerNorm, Linear head to 2-D
  offsets from the last observed position (or its CV extrapolation) in normalised units;
  outputs are scaled back and shifted to absolute coordinates.

Loss: ``recon_loss + w * (emb_loss + beta * commit_loss)``, recon_loss the MSE in normalised
units over real agents (``recon_loss: l2``: the mean Euclidean error, the authors' choice), ``w``
the VQ-loss weight (1, or ramped by the training stage).

Internally everything runs on the packed real agents (see ``AgentLayout``); the public methods
take and return the padded (B, A, ...) layout, padded agents getting zeros (or the last observed
position, for trajectories).
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .blocks import (
    AgentLayout,
    CrossAttentionBlock,
    SocialTemporalBlock,
    TemporalEncoding,
    as_layout,
)
from .codebooks import build_codebook, codebook_usage, quantize

__all__ = ["VQVAE", "trajectory_features"]


def trajectory_features(rel: Tensor, start: Tensor | None = None) -> Tensor:
    """(n, T, 2) normalised positions -> (n, T, 4) [position, velocity].

    The first velocity is taken from ``start`` (n, 1, 2) (e.g. the origin for a future that
    continues from the last observed position), or zero when ``start`` is None.
    """
    prev = torch.cat([rel[:, :1] if start is None else start, rel[:, :-1]], dim=1)
    return torch.cat([rel, rel - prev], dim=-1)


def _unpack_inputs(batch_or_tensors: Any) -> tuple[Tensor, Tensor, Tensor]:
    if hasattr(batch_or_tensors, "past") and hasattr(batch_or_tensors, "agent_mask"):
        return batch_or_tensors.past, batch_or_tensors.future, batch_or_tensors.agent_mask
    if isinstance(batch_or_tensors, dict):
        return (
            batch_or_tensors["past"],
            batch_or_tensors["future"],
            batch_or_tensors["agent_mask"],
        )
    past, future, agent_mask = batch_or_tensors
    return past, future, agent_mask


def _scene_mean(values: Tensor, layout: AgentLayout) -> Tensor:
    """Packed per-agent values (N, ...) -> the mean over each agent's scene, per agent (N, ...)."""
    sums = values.new_zeros((layout.B,) + values.shape[1:]).index_add_(0, layout.scene, values)
    counts = torch.bincount(layout.scene, minlength=layout.B).clamp_min(1)
    return (sums / counts.view((-1,) + (1,) * (values.dim() - 1))).index_select(0, layout.scene)


class VQVAE(nn.Module):
    """The LRVQ VQ-VAE. ``VQVAE(cfg, past_len, future_len, scale)``.

    ``scale``: coordinate scale; ``cfg.scale`` wins when set, else this argument (the
    DatasetInfo's scale), else 1. Extra optional config fields read with defaults:
    ``decoder_context`` (True), ``pos_encoding`` ("learned"), ``codebook_layers`` (1),
    ``codebook_social`` (True), ``speed_frame`` (0: off), ``cv_frame`` (False).
    """

    def __init__(self, cfg, past_len: int, future_len: int, scale: float | None = None):
        super().__init__()
        self.cfg = cfg
        self.past_len, self.future_len = past_len, future_len
        s = cfg.scale if getattr(cfg, "scale", None) is not None else scale
        self.scale = float(s) if s is not None else 1.0
        self.beta = float(cfg.beta)
        self.speed_frame = float(getattr(cfg, "speed_frame", 0.0) or 0.0)
        self.cv_frame = bool(getattr(cfg, "cv_frame", False))
        self.decoder_context = bool(getattr(cfg, "decoder_context", True))
        d, h, m, p, L = cfg.d_model, cfg.heads, cfg.mlp_dim, cfg.dropout, cfg.layers
        pos = getattr(cfg, "pos_encoding", "learned")
        D = cfg.code_dim

        def st():
            return SocialTemporalBlock(d, h, m, p)

        def cross():
            return CrossAttentionBlock(d, h, m, p)

        # context encoder
        self.ctx_embed = nn.Linear(4, d)
        self.ctx_where = nn.Linear(2, d)  # agent's offset from the scene centre
        self.ctx_pos = TemporalEncoding(d, past_len, pos)
        self.ctx_blocks = nn.ModuleList(st() for _ in range(L))
        self.ctx_norm = nn.LayerNorm(d)
        # posterior encoder
        self.enc_embed = nn.Linear(4, d)
        self.enc_pos = TemporalEncoding(d, future_len, pos)
        self.enc_blocks = nn.ModuleList(st() for _ in range(L))
        self.enc_cross = nn.ModuleList(cross() for _ in range(L))
        self.enc_norm = nn.LayerNorm(d)
        self.enc_proj = nn.Linear(d, D)
        # codebook
        self.codebook_module = build_codebook(cfg)
        # decoder
        self.dec_embed = nn.Linear(D, d)
        self.dec_pos = TemporalEncoding(d, future_len, pos)
        self.dec_blocks = nn.ModuleList(st() for _ in range(L))
        self.dec_cross = (
            nn.ModuleList(cross() for _ in range(L)) if self.decoder_context else None
        )
        self.dec_norm = nn.LayerNorm(d)
        self.dec_head = nn.Linear(d, 2)

    @property
    def codebook_size(self) -> int:
        return self.cfg.codebook_size

    # ---------------------------------------------------------------- packed internals
    def _scale_packed(self, past_p: Tensor, layout: AgentLayout) -> Tensor | float:
        """The unit each packed agent's offsets are divided by: ``scale``, or (speed frame) an
        (N, 1, 1) tensor ``scale * max(v, f) / f`` with ``v`` its scene's mean observed step length
        (as ``lrvq.data.stats.scene_step_length``), the same for every agent of a scene."""
        if not self.speed_frame:
            return self.scale
        step = torch.nan_to_num((past_p[:, 1:] - past_p[:, :-1]).norm(dim=-1).mean(-1))  # (N,)
        v = _scene_mean(step, layout)
        return (self.scale * v.clamp_min(self.speed_frame) / self.speed_frame)[:, None, None]

    def _reference_packed(self, past_p: Tensor) -> Tensor:
        """What future offsets are measured from: the last observed position (N, 1, 2), or with
        ``cv_frame`` the constant-velocity extrapolation (N, T, 2) from it."""
        last = past_p[:, -1:, :]
        if not self.cv_frame:
            return last
        v = torch.nan_to_num(past_p[:, -1:, :] - past_p[:, -2:-1, :])
        t = torch.arange(1, self.future_len + 1, device=past_p.device, dtype=past_p.dtype)
        return last + t[None, :, None] * v

    def _context_packed(self, past_p: Tensor, layout: AgentLayout, scale: Tensor | float) -> Tensor:
        last = past_p[:, -1:, :]
        rel = (past_p - last) / scale
        x = self.ctx_pos(self.ctx_embed(trajectory_features(rel)))
        # Each agent's own frame hides where its neighbours are; tell every agent its offset from
        # the scene's centre (mean last position of the scene's real agents) so that the social
        # attention can reason about relative positions. Invariant to translating the scene.
        offset = (last - _scene_mean(last, layout)) / scale  # (N, 1, 2)
        x = x + self.ctx_where(offset)
        for block in self.ctx_blocks:
            x = block(x, layout)
        return self.ctx_norm(x)

    def _posterior_packed(
        self, future_p: Tensor, past_p: Tensor, h_ctx_p: Tensor, layout: AgentLayout, scale: Tensor | float
    ) -> Tensor:
        rel = (future_p - self._reference_packed(past_p)) / scale
        x = self.enc_pos(self.enc_embed(trajectory_features(rel, torch.zeros_like(rel[:, :1]))))
        for block, cross in zip(self.enc_blocks, self.enc_cross):
            x = block(x, layout)
            x = cross(x, h_ctx_p)
        return self.enc_proj(self.enc_norm(x))

    def _decode_packed(
        self,
        z_q: Tensor,
        h_ctx_p: Tensor,
        layout: AgentLayout,
        memory_index: Tensor | None = None,
        folded: list[tuple[Tensor, Tensor, Tensor]] | None = None,
    ) -> Tensor:
        """(n, T, D_r) quantised latents -> (n, T, 2) normalised offsets from the reference.

        ``folded``: per cross block, the context folded once per agent (``CrossAttentionBlock.fold``)
        for rows grouped agent-major (the sampler's layout); else row i attends to
        ``h_ctx_p[memory_index[i]]``."""
        x = self.dec_pos(self.dec_embed(z_q))
        for i, block in enumerate(self.dec_blocks):
            x = block(x, layout)
            if self.dec_cross is None:
                continue
            if folded is not None:
                x = self.dec_cross[i](x, None, folded=folded[i])
            else:
                x = self.dec_cross[i](x, h_ctx_p, memory_index=memory_index)
        return self.dec_head(self.dec_norm(x))

    # ---------------------------------------------------------------- public API
    def encode_context(self, past: Tensor, agent_mask: Tensor | AgentLayout) -> Tensor:
        """past (B, A, Tp, 2) absolute -> h_ctx (B, A, Tp, d) (zeros at padded agents)."""
        layout = as_layout(agent_mask)
        past_p = layout.pack(past)
        return layout.unpack(self._context_packed(past_p, layout, self._scale_packed(past_p, layout)))

    def codebook(
        self, h_ctx: Tensor, agent_mask: Tensor | AgentLayout, lambda_xi: float | Tensor = 1.0
    ) -> Tensor:
        """h_ctx (B, A, Tp, d) -> conditioned codebooks e_c (B, A, C, D_r)."""
        return self.codebook_module(h_ctx, agent_mask, lambda_xi)

    def encode_future(
        self, future: Tensor, past: Tensor, h_ctx: Tensor, agent_mask: Tensor | AgentLayout
    ) -> Tensor:
        """future (B, A, T, 2) absolute -> pre-quantisation latents z (B, A, T, D_r)."""
        layout = as_layout(agent_mask)
        past_p = layout.pack(past)
        z = self._posterior_packed(
            layout.pack(future), past_p, layout.pack(h_ctx), layout, self._scale_packed(past_p, layout)
        )
        return layout.unpack(z)

    def decode_codes(
        self,
        codes: Tensor,
        e_c: Tensor,
        h_ctx: Tensor,
        past: Tensor,
        agent_mask: Tensor | AgentLayout,
    ) -> Tensor:
        """Codes -> absolute futures.

        codes (B, A, T) -> (B, A, T, 2), or codes (B, S, A, T) (S samples per scene) ->
        (B, S, A, T, 2). ``e_c`` (B, A, C, D_r), ``h_ctx`` (B, A, Tp, d) and ``past``
        (B, A, Tp, 2) are per scene and are shared by the samples (gathered, not recomputed).
        Padded agents get their last observed position.
        """
        layout = as_layout(agent_mask)
        B, A = layout.B, layout.A
        sampled = codes.dim() == 4
        if not sampled:
            codes = codes.unsqueeze(1)
        S = codes.shape[1]
        if codes.shape[0] != B or codes.shape[2] != A:
            raise ValueError(f"codes {tuple(codes.shape)} do not match (B={B}, A={A})")
        e_p = layout.pack(e_c)  # (N, C, D)
        h_p = layout.pack(h_ctx)
        past_p = layout.pack(past)
        ref = self._reference_packed(past_p)  # (N, 1 or T, 2)
        scale = self._scale_packed(past_p, layout)  # a float, or (N, 1, 1)
        folded = None
        if S == 1:
            rep, src = layout, None
        elif torch.is_grad_enabled():
            rep, src = layout.repeat(S)
        else:
            # sampling: an agent's S samples as one block of rows (as in the prior's chain), so
            # the social attention runs over real agents only and the context enters the
            # cross-attention folded once per agent, not gathered per sample
            rep, src = layout.repeat(S, agent_major=True)
            if self.dec_cross is not None:
                h_agents = h_p.index_select(0, src[::S])
                folded = [cross.fold(h_agents) for cross in self.dec_cross]
        codes_p = rep.pack(codes.reshape(B * S, A, codes.shape[-1]))  # (M, T)
        C, D = e_p.shape[-2:]
        owner = torch.arange(layout.N, device=codes.device) if src is None else src
        rows = codes_p + (owner * C).unsqueeze(1)  # row of each code in the flat (N*C, D) table
        z_q = e_p.reshape(-1, D).index_select(0, rows.reshape(-1)).view(*codes_p.shape, D)
        if src is not None and not isinstance(scale, float):
            scale = scale.index_select(0, src)
        y = self._decode_packed(z_q, h_p, rep, memory_index=src, folded=folded) * scale
        y = y + (ref if src is None else ref.index_select(0, src))
        out = rep.unpack(y)  # (B*S, A, T, 2), zeros at padding
        # padded agents: their last observed position
        pad_last = past[:, :, -1:, :].unsqueeze(1).expand(B, S, A, 1, 2).reshape(B * S, A, 1, 2)
        out = torch.where(rep.agent_mask[:, :, None, None], out, pad_last)
        out = out.view(B, S, A, *out.shape[2:])
        return out if sampled else out[:, 0]

    def encode_codes(
        self,
        past: Tensor,
        future: Tensor,
        agent_mask: Tensor,
        lambda_xi: float | Tensor = 1.0,
    ) -> dict[str, Tensor]:
        """Codes of ground-truth futures (stage-2 targets), with the context and codebooks.

        Returns dict(codes (B, A, T) long, e_c (B, A, C, D_r), h_ctx (B, A, Tp, d)).
        """
        layout = as_layout(agent_mask)
        past_p, fut_p = layout.pack(past), layout.pack(future)
        scale = self._scale_packed(past_p, layout)
        h = self._context_packed(past_p, layout, scale)
        e = self.codebook_module.forward_packed(h, layout, lambda_xi)
        z = self._posterior_packed(fut_p, past_p, h, layout, scale)
        _, codes, _, _ = quantize(z, e)
        return {
            "codes": layout.unpack(codes),
            "e_c": layout.unpack(e),
            "h_ctx": layout.unpack(h),
        }

    def forward(
        self, batch_or_tensors: Any, lambda_xi: float | Tensor = 1.0, vq_weight: float = 1.0
    ) -> dict[str, Tensor]:
        """Reconstruct a batch (a SceneBatch, a dict or a (past, future, agent_mask) tuple).

        Returns dict(recon (B, A, T, 2) absolute, codes (B, A, T), loss, recon_loss,
        emb_loss, commit_loss, perplexity, usage). Padded agents: recon = last observed
        position, codes = 0.
        """
        past, future, agent_mask = _unpack_inputs(batch_or_tensors)
        layout = as_layout(agent_mask)
        past_p, fut_p = layout.pack(past), layout.pack(future)
        ref = self._reference_packed(past_p)
        scale = self._scale_packed(past_p, layout)
        target = (fut_p - ref) / scale

        h = self._context_packed(past_p, layout, scale)
        e = self.codebook_module.forward_packed(h, layout, lambda_xi)
        z = self._posterior_packed(fut_p, past_p, h, layout, scale)
        z_q, codes, emb_loss, commit_loss = quantize(z, e)
        y = self._decode_packed(z_q, h, layout)

        if not layout.N:
            recon_loss = y.sum() * 0
        elif getattr(self.cfg, "recon_loss", "mse") == "l2":
            recon_loss = (y - target).norm(dim=-1).mean()
        else:
            recon_loss = F.mse_loss(y, target)
        loss = recon_loss + vq_weight * (emb_loss + self.beta * commit_loss)
        recon = layout.unpack(y * scale + ref)
        recon = torch.where(layout.agent_mask[:, :, None, None], recon, past[:, :, -1:, :])
        usage = codebook_usage(codes, None, self.codebook_size)
        return {
            "recon": recon,
            "codes": layout.unpack(codes),
            "loss": loss,
            "recon_loss": recon_loss,
            "emb_loss": emb_loss,
            "commit_loss": commit_loss,
            "perplexity": usage["perplexity"],
            "usage": usage["usage"],
            "z": z,  # packed (N, T, D_r) pre-quantisation latents of the real agents
            "codes_packed": codes,
        }
