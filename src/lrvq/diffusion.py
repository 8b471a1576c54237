"""Mask-and-replace discrete diffusion (VQ-Diffusion, Gu et al., CVPR 2022), network-free.

This module holds only the math of the forward process, its posteriors, the x0-parametrised
reverse distribution, the training loss and a step-skipping reverse step; the denoiser that
predicts ``x0`` lives elsewhere (like a diffusers scheduler).

Conventions used everywhere in this module
------------------------------------------
* ``C`` real code classes ``0..C-1`` plus one absorbing ``[MASK]`` class with index ``C``;
  ``K = C + 1`` classes in all.
* Tokens are integer tensors of any shape ``S`` (e.g. ``(B, A, T)``).
* Distributions are **log-probabilities with the class axis last**: shape ``S + (K,)``
  (``torch.nn.functional.one_hot`` / ``log_softmax(dim=-1)`` layout). Where an ``x0``
  distribution is expected, a last axis of size ``C`` (real classes only) or ``K`` is accepted,
  and unnormalised logits are fine: they are renormalised over the ``C`` real classes (an
  ``x0`` is never ``[MASK]``).
* Diffusion steps are **1-based**: ``x_0`` is clean data, ``x_1 .. x_Psi`` are noised,
  ``x_Psi`` is (almost) all ``[MASK]``. ``t`` may be a Python int or a LongTensor whose shape
  is a prefix of the token shape (typically ``(B,)``, one step per batch element); it is
  broadcast over the remaining axes. ``t = 0`` means "no noise" where it makes sense.

Forward process: one step ``x_{t-1} -> x_t`` keeps a real token with prob. ``alpha_t``,
replaces it by a uniformly drawn real code with total prob. ``beta_t`` (``beta_t / C`` per
code, the original code included), masks it with prob. ``gamma_t``; ``[MASK]`` stays
``[MASK]``. Any span of steps ``s -> t`` has the same form, with keep prob.
``alpha_bar_t / alpha_bar_s``, survival of non-mask ``(1 - gamma_bar_t) / (1 - gamma_bar_s)``,
so the posterior ``q(x_s | x_t, x_0)`` of any span is exact, the multi-step one included
(the original's step skipping reuses the one-step likelihood instead). A chain that skips
steps is still an approximation of the full ``Psi``-step chain: each skipped span plugs one
``x_0`` prediction into ``q(x_s | x_t, x_0)`` where the full chain would re-predict ``x_0``
at every step in between.

Sampling loop (the caller owns the network)::

    diff = MaskAndReplaceDiffusion(num_classes=C, steps=100)
    x_t = torch.full(token_shape, diff.mask_index, dtype=torch.long)   # x_Psi: all [MASK]
    ts = diff.timesteps(num_inference_steps=25)                         # Psi, ..., 0
    for t, t_prev in zip(ts[:-1].tolist(), ts[1:].tolist()):
        logits_x0 = net(x_t, t)                        # S + (C,) or S + (C+1,)
        x_t = diff.reverse_step(logits_x0, x_t, t, t_prev, generator=g)
    codes = x_t                                        # t_prev == 0: real codes only, no [MASK]
"""

from __future__ import annotations

import math
from typing import Literal

import torch
import torch.nn.functional as F

from lrvq.rng import uniform

LOG_ZERO = math.log(1e-30)  # finite "log 0": keeps logaddexp and its gradients NaN-free

TimeArg = int | torch.Tensor


def index_to_log_onehot(x: torch.Tensor, num_classes: int) -> torch.Tensor:
    """Integer tokens ``S`` -> log one-hot ``S + (num_classes,)`` (zeros become ``LOG_ZERO``)."""
    onehot = F.one_hot(x.long(), num_classes).float()
    return torch.log(onehot.clamp_min(1e-30))


def log_onehot_to_index(log_x: torch.Tensor) -> torch.Tensor:
    """Log one-hot (or any log-distribution) ``S + (K,)`` -> most likely class ``S``."""
    return log_x.argmax(dim=-1)


def gumbel_sample(log_probs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """Draw one class per position from ``log_probs`` (``S + (K,)``) with the Gumbel-max trick.

    Unnormalised log-probabilities are fine. ``generator`` must live on ``log_probs.device``;
    a per-scene :class:`lrvq.rng.RowRNG` splits the first axis between scenes.
    """
    u = uniform(log_probs.shape, generator, log_probs.device).float()
    neg_log_u = (-torch.log(u.clamp(1e-20, 1.0))).clamp_min(1e-20)
    gumbel = -torch.log(neg_log_u)
    return (log_probs.float() + gumbel).argmax(dim=-1)


class MaskAndReplaceDiffusion:
    """Noise schedule and closed-form distributions of a mask-and-replace diffusion.

    Args:
        num_classes: ``C``, the number of real code classes ([MASK] is added as class ``C``).
        steps: ``Psi``, the number of diffusion steps.
        schedule: ``"linear"`` (VQ-Diffusion: cumulative keep ``alpha_bar`` falls linearly
            from ``att_1`` to ``att_T`` and cumulative mask ``gamma_bar`` rises linearly from
            ``ctt_1`` to ``ctt_T``) or ``"cosine"`` (the same end points, interpolated in the
            warped time ``u = sin^2(pi/2 * (t-1)/(Psi-1))``, so ``alpha_bar`` follows a cosine
            curve: little noise is added early and late, most in the middle).
        att_1, att_T, ctt_1, ctt_T: end points of the cumulative keep / mask probabilities.

    Attributes (float64, index ``t = 0..Psi``; index 0 is the identity, no noise):
        alpha, beta, gamma: per-step keep, total uniform-replace and mask probabilities,
            ``alpha + beta + gamma = 1``.
        alpha_bar, beta_bar, gamma_bar: the same for ``x_0 -> x_t``.
    """

    def __init__(
        self,
        num_classes: int,
        steps: int = 100,
        schedule: Literal["linear", "cosine"] = "linear",
        att_1: float = 0.99999,
        att_T: float = 0.000009,
        ctt_1: float = 0.000009,
        ctt_T: float = 0.99999,
    ) -> None:
        if num_classes < 1 or steps < 1:
            raise ValueError("num_classes and steps must be positive")
        self.num_classes = int(num_classes)
        self.steps = int(steps)
        self.schedule = schedule
        T = self.steps

        tau = torch.arange(T, dtype=torch.float64, device="cpu") / max(T - 1, 1)  # step 1 -> 0, step Psi -> 1
        if schedule == "linear":
            u = tau
        elif schedule == "cosine":
            u = torch.sin(0.5 * math.pi * tau) ** 2
        else:
            raise ValueError(f"unknown schedule {schedule!r} (linear | cosine)")
        att = att_1 + u * (att_T - att_1)
        ctt = ctt_1 + u * (ctt_T - ctt_1)
        one = torch.ones(1, dtype=torch.float64, device="cpu")
        self.alpha_bar = torch.cat([one, att])
        self.gamma_bar = torch.cat([0 * one, ctt])
        self.beta_bar = (1 - self.alpha_bar - self.gamma_bar).clamp_min(0.0)

        self.alpha = torch.cat([one, self.alpha_bar[1:] / self.alpha_bar[:-1]])
        self.gamma = torch.cat([0 * one, 1 - (1 - self.gamma_bar[1:]) / (1 - self.gamma_bar[:-1])])
        self.beta = (1 - self.alpha - self.gamma).clamp_min(0.0)
        if (1 - self.alpha - self.gamma).min() < -1e-9:
            raise ValueError("schedule gives a negative replace probability; adjust att/ctt")

        # Log cumulative tables; every span s -> t is derived from them in float64.
        self._log_abar = torch.log(self.alpha_bar)
        self._log_1m_gbar = torch.log1p(-self.gamma_bar)
        self._cache: dict[tuple[torch.device, torch.dtype], tuple[torch.Tensor, torch.Tensor]] = {}

    # ------------------------------------------------------------------ basics
    @property
    def mask_index(self) -> int:
        """Index of the [MASK] class (``C``)."""
        return self.num_classes

    @property
    def num_states(self) -> int:
        """``K = C + 1``: real classes plus [MASK]."""
        return self.num_classes + 1

    def timesteps(self, num_inference_steps: int | None = None) -> torch.Tensor:
        """Descending LongTensor ``[Psi, ..., 0]`` of ``num_inference_steps + 1`` boundaries.

        Consecutive pairs ``(t, t_prev)`` are the reverse steps, so the network is called
        ``num_inference_steps`` times. ``None`` or ``Psi`` gives every step.
        """
        n = self.steps if num_inference_steps is None else int(num_inference_steps)
        if not 1 <= n <= self.steps:
            raise ValueError(f"num_inference_steps must be in [1, {self.steps}], got {n}")
        ts = torch.linspace(self.steps, 0, n + 1, dtype=torch.float64).round().long()
        return ts

    def _tables(self, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
        key = (device, torch.float64)
        if key not in self._cache:
            self._cache[key] = (self._log_abar.to(device), self._log_1m_gbar.to(device))
        return self._cache[key]

    def _span(self, s: TimeArg, t: TimeArg, like: torch.Tensor, token_ndim: int):
        """Log coefficients of ``q(x_t | x_s)``: keep ``a``, per-class replace ``b``, mask ``c``.

        Returned tensors broadcast against ``S + (K,)`` where ``len(S) == token_ndim``.
        """
        device = like.device
        la, l1mg = self._tables(device)
        s = torch.as_tensor(s, device=device, dtype=torch.long)
        t = torch.as_tensor(t, device=device, dtype=torch.long)
        s, t = torch.broadcast_tensors(s, t)
        if device.type == "cpu" and t.numel():
            if t.max() > self.steps or s.min() < 0 or bool((s > t).any()):
                raise ValueError("need 0 <= s <= t <= Psi")
        log_a = la[t] - la[s]
        log_surv = l1mg[t] - l1mg[s]  # log(1 - c)
        a = log_a.exp()
        surv = log_surv.exp()
        c = (1 - surv).clamp_min(0)
        b = ((surv - a) / self.num_classes).clamp_min(0)
        log_c = torch.log(c.clamp_min(1e-30))
        log_b = torch.log(b.clamp_min(1e-30))
        log_a = log_a.clamp_min(LOG_ZERO)
        shape = tuple(t.shape) + (1,) * (token_ndim - t.dim() + 1)
        out = [v.to(like.dtype).reshape(shape) for v in (log_a, log_b, log_c, log_surv)]
        return out

    def _real_log_x0(self, log_x0: torch.Tensor) -> torch.Tensor:
        """Accept ``S + (C,)`` or ``S + (K,)`` logits; return log-probs over real classes."""
        if log_x0.shape[-1] == self.num_states:
            log_x0 = log_x0[..., : self.num_classes]
        elif log_x0.shape[-1] != self.num_classes:
            raise ValueError(f"x0 distribution needs a last axis of {self.num_classes} or {self.num_states}")
        if log_x0.dtype in (torch.float16, torch.bfloat16):  # posteriors need float32 range
            log_x0 = log_x0.float()
        return torch.log_softmax(log_x0, dim=-1)

    def _as_index(self, x: torch.Tensor) -> torch.Tensor:
        return log_onehot_to_index(x) if x.is_floating_point() else x.long()

    # ------------------------------------------------------------------ forward process
    def q_span(self, log_x_s: torch.Tensor, s: TimeArg, t: TimeArg) -> torch.Tensor:
        """``log q(x_t | x_s)`` for a distribution ``log_x_s`` over ``x_s`` (``S + (K,)``), s <= t."""
        C = self.num_classes
        log_a, log_b, log_c, _ = self._span(s, t, log_x_s, log_x_s.dim() - 1)
        real, mask = log_x_s[..., :C], log_x_s[..., C:]
        mass_real = torch.logsumexp(real, dim=-1, keepdim=True)
        out_real = torch.logaddexp(real + log_a, log_b + mass_real)
        out_mask = torch.logaddexp(log_c + mass_real, mask)
        return torch.cat([out_real, out_mask], dim=-1)

    def q_xt_given_x0(self, log_x0: torch.Tensor, t: TimeArg) -> torch.Tensor:
        """``log q(x_t | x_0)``, ``log_x0`` of shape ``S + (K,)`` (e.g. a log one-hot)."""
        return self.q_span(log_x0, 0, t)

    def q_xt_given_xtm1(self, log_x_tm1: torch.Tensor, t: TimeArg) -> torch.Tensor:
        """One forward step: ``log q(x_t | x_{t-1})``, ``t >= 1``."""
        t = torch.as_tensor(t, device=log_x_tm1.device, dtype=torch.long)
        return self.q_span(log_x_tm1, t - 1, t)

    def q_sample(self, x0: torch.Tensor, t: TimeArg, generator: torch.Generator | None = None) -> torch.Tensor:
        """Draw ``x_t ~ q(x_t | x_0)`` for integer tokens ``x0`` (shape ``S``)."""
        log_x0 = index_to_log_onehot(x0, self.num_states)
        return self.sample(self.q_xt_given_x0(log_x0, t), generator)

    @staticmethod
    def sample(log_probs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Categorical sample from ``log_probs`` (``S + (K,)``) -> tokens ``S``."""
        return gumbel_sample(log_probs, generator)

    # ------------------------------------------------------------------ posteriors
    def posterior(self, log_x0: torch.Tensor, x_t: torch.Tensor, t: TimeArg, t_prev: TimeArg) -> torch.Tensor:
        """``log sum_x0 p(x0) q(x_{t_prev} | x_t, x0)`` for any ``0 <= t_prev < t``.

        ``log_x0``: distribution (or logits) over the real classes of ``x0``, ``S + (C,)`` or
        ``S + (K,)``; with a one-hot it is the Bayes posterior ``q(x_{t_prev} | x_t, x0)``.
        ``x_t``: integer tokens ``S`` (or a log one-hot ``S + (K,)``). Marginalising over
        ``x0`` uses ``q(x_s|x_t,x0) = q(x_t|x_s) q(x_s|x0) / q(x_t|x0)``, which is linear in
        ``p(x0) / q(x_t|x0)``, so the sum is one forward application (as VQ-Diffusion does).
        With ``t_prev = 0`` the result is ``p(x0)`` itself (no [MASK] mass).
        """
        C = self.num_classes
        x_t = self._as_index(x_t)
        lp = self._real_log_x0(log_x0)  # S + (C,)
        nd = x_t.dim()
        la_t, lb_t, lc_t, _ = self._span(0, t, lp, nd)
        la_s, lb_s, lc_s, _ = self._span(0, t_prev, lp, nd)
        la_st, lb_st, lc_st, _ = self._span(t_prev, t, lp, nd)

        is_mask = (x_t == C).unsqueeze(-1)  # S + (1,)
        hit = F.one_hot(x_t.clamp_max(C - 1), C).bool() & ~is_mask  # x_t == j, real x_t only
        # log q(x_t | x0 = i), i real
        lq_t = torch.where(hit, torch.logaddexp(la_t, lb_t), lb_t)
        lq_t = torch.where(is_mask, lc_t.expand_as(lq_t), lq_t)
        log_w = lp - lq_t
        lse_w = torch.logsumexp(log_w, dim=-1, keepdim=True)
        # sum_i w_i q(x_s = j | x0 = i)
        m_real = torch.logaddexp(log_w + la_s, lb_s + lse_w)
        m_mask = lc_s + lse_w
        # likelihood q(x_t | x_s = j)
        lik_real = torch.where(hit, torch.logaddexp(la_st, lb_st), lb_st)
        lik_real = torch.where(is_mask, lc_st.expand_as(lik_real), lik_real)
        lik_mask = torch.where(is_mask, torch.zeros_like(m_mask), torch.full_like(m_mask, LOG_ZERO))
        out = torch.cat([m_real + lik_real, m_mask + lik_mask], dim=-1)
        return (out - torch.logsumexp(out, dim=-1, keepdim=True)).clamp_min(LOG_ZERO)

    def q_posterior(self, log_x0: torch.Tensor, log_xt: torch.Tensor, t: TimeArg) -> torch.Tensor:
        """``log q(x_{t-1} | x_t, x_0)`` (one step back), ``t >= 1``; at ``t = 1`` it is ``x_0``.

        ``log_x0``: ``S + (C,)`` or ``S + (K,)`` (one-hot or soft, see :meth:`posterior`);
        ``log_xt``: log one-hot ``S + (K,)`` or integer tokens ``S``.
        """
        t = torch.as_tensor(t, device=log_x0.device, dtype=torch.long)
        return self.posterior(log_x0, log_xt, t, t - 1)

    def p_posterior(self, log_x0_pred: torch.Tensor, x_t: torch.Tensor, t: TimeArg) -> torch.Tensor:
        """x0-parametrised reverse step ``log p(x_{t-1} | x_t) = sum_x0 p(x0|x_t) q(x_{t-1}|x_t,x0)``.

        ``log_x0_pred``: the network's logits/log-probs for ``x0`` (``S + (C,)`` or ``S + (K,)``).
        """
        return self.q_posterior(log_x0_pred, x_t, t)

    def reverse_distribution(
        self, log_x0_pred: torch.Tensor, x_t: torch.Tensor, t: TimeArg, t_prev: TimeArg
    ) -> torch.Tensor:
        """``log p(x_{t_prev} | x_t)`` for any ``t_prev < t``: the predicted ``x0`` through the
        exact span posterior ``q(x_{t_prev} | x_t, x0)`` (an approximation of running every step
        in between, which would re-predict ``x0`` each time)."""
        return self.posterior(log_x0_pred, x_t, t, t_prev)

    def reverse_step(
        self,
        log_x0_pred: torch.Tensor,
        x_t: torch.Tensor,
        t: TimeArg,
        t_prev: TimeArg,
        generator: torch.Generator | None = None,
        greedy_last: bool = False,
    ) -> torch.Tensor:
        """Sample ``x_{t_prev} ~ p(x_{t_prev} | x_t)`` (skipping ``t - t_prev - 1`` steps).

        Where ``t_prev == 0`` the result is a real code: a sample of the predicted ``x0``
        distribution, or its argmax with ``greedy_last``; [MASK] is never returned there.
        """
        log_p = self.reverse_distribution(log_x0_pred, x_t, t, t_prev)
        C = self.num_classes
        tp = torch.as_tensor(t_prev, device=log_p.device, dtype=torch.long)
        last = (tp == 0).reshape(tuple(tp.shape) + (1,) * (x_t.dim() - tp.dim() + 1))
        no_mask = torch.zeros_like(log_p)
        no_mask[..., C] = float("-inf")
        log_p = torch.where(last, log_p + no_mask, log_p)
        x = self.sample(log_p, generator)
        if greedy_last:
            x = torch.where(last.squeeze(-1), log_p.argmax(dim=-1), x)
        return x

    # ------------------------------------------------------------------ training loss
    def loss_terms(
        self,
        log_x0_pred: torch.Tensor,
        x0: torch.Tensor,
        x_t: torch.Tensor,
        t: TimeArg,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-token ``(vb, ce)``, both of token shape ``S`` (nats).

        ``vb``: ``KL(q(x_{t-1}|x_t,x0) || p(x_{t-1}|x_t))`` where ``t > 1`` and the decoder
        NLL ``-log p(x0|x_1)`` where ``t == 1``. ``ce``: cross-entropy ``-log p(x0|x_t)`` of
        the x0 prediction (VQ-Diffusion's auxiliary loss; for a one-hot x0 it equals the KL
        VQ-Diffusion writes).
        """
        x0 = x0.long()
        x_t = self._as_index(x_t)
        log_p = self.p_posterior(log_x0_pred, x_t, t)
        log_q = self.q_posterior(index_to_log_onehot(x0, self.num_states).to(log_p.dtype), x_t, t)
        kl = (log_q.exp() * (log_q - log_p)).sum(dim=-1)
        nll = -log_p.gather(-1, x0.unsqueeze(-1)).squeeze(-1)
        tt = torch.as_tensor(t, device=x0.device, dtype=torch.long)
        first = (tt == 1).reshape(tuple(tt.shape) + (1,) * (x0.dim() - tt.dim()))
        vb = torch.where(first, nll, kl)
        ce = -self._real_log_x0(log_x0_pred).gather(-1, x0.unsqueeze(-1)).squeeze(-1)
        return vb, ce

    def loss(
        self,
        log_x0_pred: torch.Tensor,
        x0: torch.Tensor,
        x_t: torch.Tensor,
        t: TimeArg,
        aux_weight: float = 1e-3,
        weight: torch.Tensor | None = None,
        reduction: Literal["mean", "sum", "none"] = "mean",
        adaptive_aux: bool = False,
    ) -> torch.Tensor:
        """The paper's stage-2 loss: ``L^0`` at ``t == 1``, else ``L^{t-1} + lambda * L^{c0}``.

        Args:
            log_x0_pred: network output for ``x0``, ``S + (C,)`` or ``S + (K,)`` (logits fine).
            x0: clean tokens ``S``; x_t: the noised tokens the network saw; t: their step.
            aux_weight: ``lambda`` (paper: 1e-3). ``adaptive_aux`` scales it by
                ``2 - (t-1)/Psi`` like VQ-Diffusion's adaptive auxiliary loss.
            weight: optional 0/1 (or soft) weights of shape ``S`` or a prefix of it (e.g.
                ``(B, A)`` agent validity for tokens ``(B, A, T)``); padded agents get 0 and
                are excluded from the loss and from the mean's denominator.
            reduction: ``"none"`` gives the per-token loss (already multiplied by ``weight``),
                ``"sum"`` its sum, ``"mean"`` its sum over the sum of weights.
        """
        vb, ce = self.loss_terms(log_x0_pred, x0, x_t, t)
        tt = torch.as_tensor(t, device=x0.device, dtype=torch.long)
        tt = tt.reshape(tuple(tt.shape) + (1,) * (x0.dim() - tt.dim()))
        lam = torch.full_like(vb, float(aux_weight))
        if adaptive_aux:
            lam = lam * (2.0 - (tt - 1).to(vb.dtype) / self.steps)
        per_token = vb + torch.where(tt == 1, torch.zeros_like(ce), lam * ce)
        if weight is None:
            w = torch.ones_like(per_token)
        else:
            w = weight.to(per_token.dtype)
            while w.dim() < per_token.dim():  # prefix shape, like t: (B, A) for tokens (B, A, T)
                w = w.unsqueeze(-1)
            w = w.expand_as(per_token)
        per_token = per_token * w
        if reduction == "none":
            return per_token
        if reduction == "sum":
            return per_token.sum()
        if reduction == "mean":
            return per_token.sum() / w.sum().clamp_min(1e-12)
        raise ValueError(f"unknown reduction {reduction!r}")

    # ------------------------------------------------------------------ explicit matrices
    def transition_matrix(self, s: int, t: int) -> torch.Tensor:
        """Dense ``(K, K)`` float64 matrix ``M[i, j] = q(x_t = j | x_s = i)`` (for tests, small C)."""
        C = self.num_classes
        a = float(self.alpha_bar[t] / self.alpha_bar[s])
        surv = float((1 - self.gamma_bar[t]) / (1 - self.gamma_bar[s]))
        M = torch.zeros(C + 1, C + 1, dtype=torch.float64)
        M[:C, :C] = (surv - a) / C
        M[:C, :C] += a * torch.eye(C, dtype=torch.float64)
        M[:C, C] = 1 - surv
        M[C, C] = 1.0
        return M
