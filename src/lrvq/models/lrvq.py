"""The whole forecaster: a frozen stage-1 VQ-VAE plus the stage-2 code prior.

Training (``forward``): the true future is encoded to its codes by the frozen VQ-VAE, noised
to a random diffusion step, and the denoiser learns to recover it (VQ-Diffusion loss).
Generation (``sample``): the past is encoded once per scene, S guesses per scene run the
reverse diffusion together as one batch, and the codes are looked up in that scene's
conditioned codebook and decoded. One checkpoint holds both networks, so a forecaster is one
file.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor, nn

from lrvq.data.augment import scene_centre
from lrvq.data.stats import scene_step_length
from lrvq.diffusion import MaskAndReplaceDiffusion
from lrvq.memory import retain_freed_memory
from lrvq.models.blocks import AgentLayout
from lrvq.models.prior import CodeDenoiser
from lrvq.models.vqvae import VQVAE
from lrvq.parallel import map_on_threads
from lrvq.rng import SceneRNG


class LRVQ(nn.Module):
    def __init__(self, vqvae: VQVAE, prior_cfg, lambda_xi: float):
        super().__init__()
        self.vqvae = vqvae.eval()
        for p in self.vqvae.parameters():
            p.requires_grad_(False)
        C = vqvae.codebook_size
        self.diffusion = MaskAndReplaceDiffusion(num_classes=C, steps=prior_cfg.steps, schedule=prior_cfg.schedule)
        self.denoiser = CodeDenoiser(C, vqvae.future_len, vqvae.cfg.d_model, prior_cfg)
        self.aux_weight = prior_cfg.aux_weight
        self.adaptive_aux = bool(getattr(prior_cfg, "adaptive_aux", False))
        self.context_dropout = float(getattr(prior_cfg, "context_dropout", 0.0))
        self.register_buffer("lambda_xi", torch.tensor(float(lambda_xi)))
        self.sample_steps = prior_cfg.sample_steps or prior_cfg.steps  # default reverse steps
        # x0 logits are divided by this at every reverse step (1: the paper's sampler; swept on
        # validation by bench/compare_on_val.py --temperatures, docs/study/BENCHMARKS.md; lrvq.load sets
        # a shipped model's validated one from weights/sample_steps.json)
        self.sample_temperature = 1.0
        # classifier-free guidance scale g: every reverse step uses log p_u + g (log p_c - log p_u),
        # p_c the prior given the scene's past, p_u with that context replaced by the null memory
        # (needs prior.context_dropout > 0 in training); 1: the plain conditional prior, the paper's
        self.guidance = 1.0
        # per-agent k-means weighs step t of T by (t / T) ** this (0: the paper's plain k-means;
        # lrvq.load sets a shipped model's validated one, see lrvq.sampling.select)
        self.kmeans_time_weight = 0.0
        # per-agent k-means keeps the lowest-inertia of this many k-means++ runs (1: one run)
        self.kmeans_restarts = 1
        # a scene whose agents' mean observed step length is above this (data units per step) is
        # forecast shrunk to it, the forecasts stretched back (None: never; see shrink_fast_scenes)
        self.speed_cap: float | None = None
        self.chunk_agent_samples = 2048  # sampling works on groups of scenes of about this size (2048: fastest of 512-4096 measured)
        self.chunk_tokens = 2048 * 12  # ... and denoiser calls of at most this many token rows (SDD: 2048 x 12)
        self.parallel_groups = True  # groups on single-threaded workers when scenes have their own generators
        # the trained N -> K reducer (stage 3, lrvq.models.reducer), or None; set by attach_reducer
        self.reducer: nn.Module | None = None
        self.reducer_scene = False  # whether it was also trained for the joint reduction (learned-scene)
        self.heads = max(prior_cfg.heads, vqvae.cfg.heads)  # for memory_estimate

    def attach_reducer(self, cfg) -> nn.Module:
        """Give this forecaster a fresh reducer of ``cfg`` (a ``ReducerConfig``); its weights then
        travel in the forecaster's checkpoint under ``model.reducer.*``."""
        from lrvq.models.reducer import Reducer

        vq = self.vqvae
        self.reducer = Reducer(cfg, vq.past_len, vq.future_len, 2 * vq.cfg.d_model, vq.scale)
        self.reducer_scene = bool(cfg.scene)
        return self.reducer

    def reducer_context(self, past: Tensor, agent_mask: Tensor) -> Tensor:
        """What the reducer knows of each agent's scene: the frozen VQ-VAE's context encoding at
        the last observed step and averaged over the past, ``(B, A, 2 d)``."""
        h = self.vqvae.encode_context(past, agent_mask)
        return torch.cat([h[:, :, -1], h.mean(2)], -1)

    def require_reducer(self) -> nn.Module:
        """The trained reducer, or the error that says how to get one (select learned / learned-scene)."""
        if self.reducer is None:
            raise ValueError("this forecaster has no trained reducer (select learned / learned-scene): "
                             "train one with `lrvq train reducer --model <forecaster>`, or use kmeans")
        return self.reducer

    def reduce_learned(self, guesses: Tensor, past: Tensor, agent_mask: Tensor, k: int, scene: bool = False,
                       generator=None, context: Tensor | None = None) -> Tensor:
        """K forecasts ``(B, A, K, T, 2)`` from guesses ``(B, A, N, T, 2)`` by the trained reducer:
        per agent (``learned``; a ``refine`` reducer starts from the per-agent k-means centroids,
        clustered as ``kmeans`` is) or, with ``scene``, refining the scene-level k-means centroids
        (``learned-scene``, scene-coherent). ``generator`` seeds those k-means."""
        from lrvq.sampling import scene_kmeans
        from lrvq.sampling import select as reduce_samples

        red = self.require_reducer()
        if scene and not self.reducer_scene:
            raise ValueError("this forecaster's reducer was trained per agent only (reducer.scene=false), "
                             "so it has no learned-scene reduction; use learned or kmeans-scene")
        if not red.uses_centroids and not scene and k != red.k:
            raise ValueError(f"this reducer (design {red.design}) makes K={red.k} forecasts, got k={k}")
        if scene:
            cent = scene_kmeans(guesses, k, agent_mask, generator)[0]
        elif red.uses_centroids:
            cent = reduce_samples(guesses, k, "kmeans", generator=generator, time_weight=self.kmeans_time_weight,
                                  restarts=self.kmeans_restarts)
        else:
            cent = None
        layout = AgentLayout(agent_mask)
        ctx = self.reducer_context(past, layout) if context is None else context
        out = red(layout.pack(guesses), layout.pack(past), layout.pack(ctx),
                  None if cent is None else layout.pack(cent), scene=scene)
        return layout.unpack(out)

    def memory_estimate(self, agents: int, samples: int) -> float:
        """About the bytes sampling one scene of ``agents`` agents with ``samples`` guesses needs
        at its peak: per guess, the x0 logits over the codebook (and their softmax), the codes
        and the decoded futures; per scene, the social attention over its agents (heads x steps x
        agents^2 scores, and their softmax), which no chunking of the guesses makes smaller."""
        T, steps = self.vqvae.future_len, max(self.vqvae.future_len, self.vqvae.past_len)
        per_guess = T * (2 * 4 * self.vqvae.codebook_size + 2 * 8 + 4 * 2 * 4)
        return float(agents) * samples * per_guess + 2 * 4 * self.heads * steps * float(agents) ** 2

    def check_memory(self, agent_mask: Tensor, samples: int) -> None:
        """Refuse, before any work, scenes whose sampling would need more than the memory limit
        (:func:`lrvq.checks.memory_limit_bytes`, ``$LRVQ_MEMORY_LIMIT_GB``): the error names the
        scene size, the estimate, the limit and how to change it."""
        from lrvq.checks import MEMORY_LIMIT_ENV, memory_limit_bytes

        if agent_mask.numel() == 0:
            return
        agents = int(agent_mask.sum(-1).max())
        need, limit = self.memory_estimate(agents, samples), memory_limit_bytes()
        if need > limit:
            raise ValueError(
                f"sampling a scene of {agents} agents with {samples} samples of {self.vqvae.future_len} steps needs "
                f"about {need / 1e9:.3g} GB, above the memory limit of {limit / 1e9:.3g} GB: give fewer agents per "
                f"scene (split the scene) or fewer samples, or raise the limit with {MEMORY_LIMIT_ENV}=<GB>")

    def train(self, mode: bool = True):
        super().train(mode)
        self.vqvae.eval()  # frozen: no dropout, ever
        return self

    @torch.no_grad()
    def encode(self, past: Tensor, future: Tensor, agent_mask: Tensor) -> dict[str, Tensor]:
        """Posterior codes of the true futures (the prior's targets), with h_ctx and e_c."""
        return self.vqvae.encode_codes(past, future, agent_mask, float(self.lambda_xi))

    def forward(self, batch, t: Tensor | None = None, generator: torch.Generator | None = None) -> dict[str, Tensor]:
        """Diffusion loss on a batch at random steps t (B,) (one step per scene).

        Returns dict(loss, acc): acc = fraction of real tokens whose argmax x0 prediction is
        the posterior code.
        """
        enc = self.encode(batch.past, batch.future, batch.agent_mask)
        codes, mask = enc["codes"], batch.agent_mask
        B = codes.shape[0]
        if t is None:
            t = torch.randint(1, self.diffusion.steps + 1, (B,), device=codes.device, generator=generator)
        x_t = self.diffusion.q_sample(codes, t, generator)
        drop = None
        if self.training and self.context_dropout > 0:  # classifier-free guidance's unconditional prior
            drop = torch.rand(B, device=codes.device, generator=generator) < self.context_dropout
        logits = self.denoiser(x_t, t, enc["h_ctx"], mask, drop_context=drop)  # (B, A, T, C)
        weight = mask[:, :, None].expand_as(codes)
        loss = self.diffusion.loss(logits, codes, x_t, t, aux_weight=self.aux_weight, weight=weight,
                                   adaptive_aux=self.adaptive_aux)
        with torch.no_grad():
            hit = (logits.argmax(-1) == codes) & weight
            acc = hit.sum() / weight.sum().clamp_min(1)
        return {"loss": loss, "acc": acc}

    @torch.no_grad()
    def sample(
        self,
        past: Tensor,
        agent_mask: Tensor,
        num_samples: int,
        steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """S futures per agent: past (B, A, Tp, 2) -> (B, A, S, T, 2) absolute positions.

        ``steps`` reverse steps (<= Psi; fewer skip steps: each skipped span uses the exact
        posterior q(x_s | x_t, x0) of one x0 prediction, an approximation of the Psi-step
        chain); None: the config's ``prior.sample_steps``.
        """
        codes, e_c, h, layout = self.sample_codes(past, agent_mask, num_samples, steps, generator)
        futures = self.vqvae.decode_codes(codes, e_c, h, past, layout)  # (B, S, A, T, 2)
        return futures.permute(0, 2, 1, 3, 4)

    @torch.no_grad()
    def sample_codes(
        self,
        past: Tensor,
        agent_mask: Tensor,
        num_samples: int,
        steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> tuple[Tensor, Tensor, Tensor, AgentLayout]:
        """The reverse chain alone: S code sequences per agent, (B, S, A, T) long, with the
        scene's conditioned codebooks e_c, context h and layout (what decoding needs)."""
        vq = self.vqvae
        if steps is not None and not 1 <= int(steps) <= self.diffusion.steps:
            raise ValueError(f"steps (reverse diffusion steps, --steps) must be in [1, {self.diffusion.steps}] "
                             f"for this model (it was trained with prior.steps={self.diffusion.steps}), got {steps}")
        layout = AgentLayout(agent_mask)
        B, A, S = layout.B, layout.A, num_samples
        h = vq.encode_context(past, layout)
        e_c = vq.codebook(h, layout, float(self.lambda_xi))
        h_p = layout.pack(h)
        ts = self.diffusion.timesteps(steps or self.sample_steps).tolist()
        # rows agent-major: an agent's S guesses are one block, so the context enters the
        # cross-attention as per-agent folded matrices computed once for the whole chain
        rep, source = layout.repeat(S, agent_major=True)
        if isinstance(generator, SceneRNG):  # each scene's rows draw from that scene's generator
            generator = scene_rows(generator, rep, S)
        h_agents = h_p.index_select(0, source[::S])
        folded = self.denoiser.fold_context(h_agents)
        guided = self.guidance != 1.0
        folded_null = self.denoiser.fold_context(h_agents, null=True) if guided else None
        retain_freed_memory()  # the chain allocates and frees the same large activations each step
        parts = self._guess_parts(layout, S, rep)
        x = torch.full((rep.N, vq.future_len), self.diffusion.mask_index, dtype=torch.long, device=past.device)
        for i, (t, t_prev) in enumerate(zip(ts[:-1], ts[1:])):
            logits = self._x0_logits(x, t, folded, parts, layout, S, first=i == 0)
            if guided:
                cond = logits.log_softmax(-1)
                uncond = self._x0_logits(x, t, folded_null, parts, layout, S, first=i == 0).log_softmax(-1)
                logits = uncond + self.guidance * (cond - uncond)
            if self.sample_temperature != 1.0:
                logits = logits / self.sample_temperature
            x = self.diffusion.reverse_step(logits, x, t, t_prev, generator=generator)
        codes = rep.unpack(x).view(B, S, A, -1)
        return codes, e_c, h, layout

    def _guess_parts(self, layout: AgentLayout, S: int, rep: AgentLayout) -> list[tuple[Tensor | None, AgentLayout]]:
        """How to split one denoiser call over the agent-major rows of S guesses per agent:
        ``[(rows, part_layout), ...]``, parts of s guesses of every agent, so that no call exceeds
        ``chunk_tokens`` token rows. A scene of many agents (NFL: 23) with 200 guesses makes
        activations of 100+ MB, which glibc maps and unmaps on every call (see lrvq.memory);
        each part is a valid sample layout, so every row's logits are the same as in one call."""
        T = self.vqvae.future_len
        s = max(1, min(S, self.chunk_tokens // max(1, layout.N * T)))
        if s == S:
            return [(None, rep)]
        base = torch.arange(layout.N, device=layout.device)[:, None] * S
        parts = []
        for start in range(0, S, s):
            stop = min(S, start + s)
            rows = (base + torch.arange(start, stop, device=layout.device)).reshape(-1)
            parts.append((rows, layout.repeat(stop - start, agent_major=True)[0]))
        return parts

    def _x0_logits(self, x: Tensor, t: int, folded, parts, layout: AgentLayout, S: int, first: bool) -> Tensor:
        """The denoiser's x0 logits of every guess row at step ``t`` given ``folded`` context."""
        if first:
            # every guess starts all-[MASK], so the S guesses of an agent get the same
            # logits: one denoiser row per agent (same order: agent-major), repeated S times
            one, _ = layout.repeat(1, agent_major=True)
            return self.denoiser.forward_samples(x[::S], t, folded, one).repeat_interleave(S, dim=0)
        return self._denoise(x, t, folded, parts)

    def _denoise(self, x: Tensor, t: int, folded, parts: list[tuple[Tensor | None, AgentLayout]]) -> Tensor:
        """Logits of every guess row, one denoiser call per part of :meth:`_guess_parts`."""
        if parts[0][0] is None:
            return self.denoiser.forward_samples(x, t, folded, parts[0][1])
        logits = torch.empty(*x.shape, self.denoiser.num_codes, device=x.device)
        for rows, part in parts:
            logits[rows] = self.denoiser.forward_samples(x[rows], t, folded, part)
        return logits

    @torch.no_grad()
    def forecast(
        self,
        past: Tensor,
        agent_mask: Tensor,
        k: int = 20,
        num_samples: int = 200,
        select: str = "kmeans",
        steps: int | None = None,
        generator: torch.Generator | SceneRNG | None = None,
    ) -> Tensor:
        """K predictions per agent (B, A, K, T, 2): N guesses reduced by ``select``.

        ``kmeans``: the K centroids of each agent's N guesses (the paper's protocol, N=200 ->
        K=20; not scene-coherent); ``kmeans-scene`` / ``medoid-scene``: K scene modes of the
        N joint guesses; ``uniform``: K of the N per scene at random; ``none``: N = K raw
        samples. :func:`lrvq.sampling.is_scene_coherent` says which keep scenes coherent.
        ``generator``: a :class:`lrvq.rng.SceneRNG` (one generator per scene: a scene's
        forecasts do not depend on the batch it is in) or a plain ``torch.Generator``
        (consumed in batch order).
        """
        return self.forecast_modes(past, agent_mask, k, num_samples, (select,), steps, generator)[select]

    @torch.no_grad()
    def forecast_modes(
        self,
        past: Tensor,
        agent_mask: Tensor,
        k: int,
        num_samples: int,
        selects: Sequence[str],
        steps: int | None = None,
        generator: torch.Generator | None = None,
    ) -> dict[str, Tensor]:
        """One draw of N guesses, reduced by every method in ``selects``: ``{method: (B, A, K, T, 2)}``.

        Sampling is the whole cost, so several reductions share it. Each reduction gets its
        own generator, seeded from one number drawn from ``generator`` after each group's
        sampling, so a method gives the same forecasts alone as beside others. ``none``
        (N = K, no reduction) is its own draw and cannot be combined with others.
        """
        from lrvq.sampling import LEARNED, is_scene_coherent
        from lrvq.sampling import select as reduce_samples

        selects = tuple(dict.fromkeys(selects))
        learned = [m for m in selects if m in LEARNED]
        if learned:
            self.require_reducer()
        for method in selects:
            is_scene_coherent(method)  # unknown names fail before any sampling
        if "none" in selects and len(selects) > 1:
            raise ValueError("select 'none' (N = K) is its own draw; evaluate it separately")
        n = k if selects == ("none",) else num_samples
        self.check_memory(agent_mask, n)
        outs = {m: past.new_zeros(*agent_mask.shape, k, self.vqvae.future_len, 2) for m in selects}
        budget = self.chunk_agent_samples if past.device.type == "cpu" else 1 << 20

        def forecast_group(idx: Tensor):
            # trim the padding slots after the group's last real agent (not the agent count: a
            # mask need not be packed first, e.g. [1, 0, 1])
            slots = agent_mask[idx].any(0).nonzero()
            if not len(slots):  # no real agent in these scenes: nothing to forecast
                return idx, 0, {}
            a = int(slots.max()) + 1
            mask = agent_mask[idx, :a]
            gen = generator.subset(idx.tolist()) if isinstance(generator, SceneRNG) else generator
            guesses = self.sample(past[idx, :a], mask, n, steps=steps, generator=gen)
            if selects == ("none",):
                return idx, a, {"none": guesses}
            streams = selection_streams(gen, past.device)
            preds = {m: reduce_samples(guesses, k, m, generator=streams(m, mask), agent_mask=mask,
                                       time_weight=self.kmeans_time_weight if m == "kmeans" else 0.0,
                                       restarts=self.kmeans_restarts if m == "kmeans" else 1)
                     for m in selects if m not in LEARNED}
            if learned:  # the reducer works in the data's own frame: the speed cap's shrinking undone
                g, p = stretch_back(guesses, idx), original_past[idx, :a]
                ctx = self.reducer_context(p, mask)
                for m in learned:
                    preds[m] = self.reduce_learned(g, p, mask, k, m == "learned-scene", streams(m, mask), ctx)
            return idx, a, preds

        original_past = past
        past, stretch_back = shrink_fast_scenes(past, agent_mask, self.speed_cap)
        groups = scene_chunks(agent_mask, n, budget)
        # groups with their own per-scene generators share nothing: run them side by side on
        # single-threaded workers (lrvq.parallel); a plain generator is consumed in group order
        parallel = self.parallel_groups and isinstance(generator, SceneRNG) and past.device.type == "cpu"
        for idx, a, preds in map_on_threads(forecast_group, groups, None if parallel else 1):
            mask = agent_mask[idx, :a, None, None, None]
            for method, pred in preds.items():
                if method not in LEARNED:  # those are in the data's own frame already
                    pred = stretch_back(pred, idx)
                outs[method][idx, :a] = torch.where(mask, pred, torch.zeros((), dtype=pred.dtype))
        if not all(bool(torch.isfinite(out).all()) for out in outs.values()):
            raise ValueError("the forecasts hold NaN or infinite values (the input past has non-finite "
                             "or extreme coordinates, or the weights are damaged); nothing was written")
        return outs


def shrink_fast_scenes(past: Tensor, agent_mask: Tensor, cap: float | None):
    """Map scenes faster than the training ever showed into its range: (shrunk past, stretch_back).

    A scene whose real agents' mean observed step length is above ``cap`` is scaled about the
    centre of their last observed positions by ``cap / speed``, so it moves at ``cap``;
    ``stretch_back(pred, idx)`` maps forecasts (n, a, ..., T, 2) of scenes ``idx`` back by the
    inverse scaling. Every other scene (and ``cap=None``) is left exactly as it was. The model
    only sees offsets, so this is a change of units per scene: a scene twice as fast as the cap
    is forecast as its half-size copy, which moves at the cap, and the forecasts doubled.
    """
    if cap is None:
        return past, lambda pred, idx: pred
    speed = scene_step_length(past, agent_mask)
    factor = torch.where(speed > cap, cap / speed.clamp_min(1e-12), torch.ones_like(speed))  # (B,)
    centre = scene_centre(past, agent_mask)[:, 0, 0]  # (B, 2)
    shrunk = torch.where((factor < 1)[:, None, None, None],
                         centre[:, None, None] + factor[:, None, None, None] * (past - centre[:, None, None]), past)

    def stretch_back(pred: Tensor, idx: Tensor) -> Tensor:
        f, c = factor[idx], centre[idx]
        shape = (len(idx),) + (1,) * (pred.dim() - 2) + (2,)
        out = c.view(shape) + (pred - c.view(shape)) / f.view(shape[:-1] + (1,))
        return torch.where((f < 1).view(shape[:-1] + (1,)), out, pred)

    return shrunk, stretch_back


def selection_streams(generator: torch.Generator | SceneRNG | None, device: torch.device):
    """``streams(method, mask)``: a fresh generator for each N -> K reduction of one draw, all
    seeded from one number per scene drawn after sampling, so that a method reduces a draw the
    same way alone or beside others. Per-agent k-means draws for each real agent (its rows of
    the ``(B * A)`` grid), the scene-level methods once per scene."""
    if isinstance(generator, SceneRNG):
        seeds = [int(torch.randint(0, 2**62, (1,), generator=g, device=g.device)) for g in generator.generators]

        def streams(method: str, mask: Tensor):
            rng = SceneRNG([torch.Generator(device=g.device).manual_seed(s)
                            for g, s in zip(generator.generators, seeds)])
            # per-agent k-means (and the learned reducer's, which starts from it) draws per agent
            return rng.rows_of(mask) if method in ("kmeans", "learned") else rng.rows([1] * len(seeds))

        return streams
    seed = int(torch.randint(0, 2**62, (1,), generator=generator, device=device))
    return lambda method, mask: torch.Generator(device=device).manual_seed(seed)


def scene_rows(generator: SceneRNG, rep: AgentLayout, samples: int):
    """The per-scene uniforms for the packed rows of ``rep`` (``samples`` copies of each scene):
    whatever the row layout, each scene's rows must be one contiguous block."""
    scene_of_row = torch.div(rep.scene, samples, rounding_mode="floor").cpu()
    scenes, rows = torch.unique_consecutive(scene_of_row, return_counts=True)
    if len(torch.unique(scenes)) != len(scenes):
        raise RuntimeError("sampler rows are not grouped by scene; per-scene generators need one block per scene")
    return generator.subset(scenes.tolist()).rows(rows.tolist())


def scene_chunks(agent_mask: Tensor, samples: int, budget: int) -> list[Tensor]:
    """Consecutive groups of scenes holding at most ``budget`` agent-samples each (at least one
    scene per group). Small groups keep the sampler's activations in cache: on 2 CPU cores a
    pass over ~2-4k agent-samples costs half as much per sample as one over 20k."""
    load = agent_mask.sum(1).cpu() * samples
    groups, start, used = [], 0, 0
    for i, x in enumerate(load.tolist()):
        if used and used + x > budget:
            groups.append(torch.arange(start, i))
            start, used = i, 0
        used += x
    groups.append(torch.arange(start, len(load)))
    return [g.to(agent_mask.device) for g in groups if len(g)]


class ForecastPredictor:
    """Adapter so the evaluation report can run a trained LRVQ like any baseline.

    ``select`` is one method or several (one draw of N guesses reduced each way, see
    :meth:`LRVQ.forecast_modes`); :meth:`predict` serves the single-method case.
    """

    stochastic = True

    def __init__(self, model: LRVQ, num_samples: int = 200, select: str | Sequence[str] = "kmeans",
                 steps: int | None = None):
        from lrvq.sampling import is_scene_coherent

        self.model, self.num_samples, self.steps = model, num_samples, steps
        self.selects = (select,) if isinstance(select, str) else tuple(dict.fromkeys(select))
        if not self.selects:
            raise ValueError("give at least one selection method")
        self.coherence = {m: is_scene_coherent(m) for m in self.selects}
        if {"learned", "learned-scene"} & set(self.selects):
            model.require_reducer()
        self.select = self.selects[0] if len(self.selects) == 1 else ",".join(self.selects)
        self.name = f"lrvq {num_samples}->K {self.select}" if self.selects != ("none",) else "lrvq N=K"

    @property
    def coherent(self) -> bool:
        """Whether the single method's K samples are scene-coherent (see :data:`SCENE_COHERENT`)."""
        if len(self.selects) != 1:
            raise ValueError("several selection methods: use predict_modes and coherence[method]")
        return self.coherence[self.selects[0]]

    def predict(self, batch, k: int, generator: torch.Generator | None = None) -> Tensor:
        """Forecasts of ``batch`` with one generator per scene, seeded from the run's seed (the
        seed ``generator`` was created with) and the scene's id in its split: the same scene
        gets the same forecasts whatever the batch size, ``--limit`` or scene order."""
        if len(self.selects) != 1:
            raise ValueError("several selection methods: use predict_modes")
        return self.predict_modes(batch, k, generator)[self.selects[0]]

    def predict_modes(self, batch, k: int, generator: torch.Generator | None = None) -> dict[str, Tensor]:
        """``{method: forecasts}`` of one draw, with per-scene generators as :meth:`predict`."""
        if isinstance(generator, torch.Generator):
            generator = SceneRNG.from_keys(generator.initial_seed(), batch.scene_ids.tolist(), generator.device)
        return self.model.forecast_modes(batch.past, batch.agent_mask, k, self.num_samples, self.selects,
                                         self.steps, generator)

    def params(self, select: str | None = None) -> dict:
        """The sampler's settings, for the results of ``select`` (default: this predictor's)."""
        select = select or self.select
        params = {"samples": self.num_samples, "select": select,
                  "steps": self.steps or self.model.sample_steps, "rng": "per-scene (lrvq.rng)"}
        if self.model.sample_temperature != 1.0:
            params["temperature"] = self.model.sample_temperature
        if self.model.guidance != 1.0:
            params["guidance"] = self.model.guidance
        if self.model.kmeans_time_weight and select == "kmeans":  # only per-agent k-means uses it
            params["kmeans_time_weight"] = self.model.kmeans_time_weight
        if self.model.kmeans_restarts != 1 and select == "kmeans":
            params["kmeans_restarts"] = self.model.kmeans_restarts
        if self.model.speed_cap is not None:
            params["speed_cap"] = self.model.speed_cap
        if select in ("learned", "learned-scene"):  # which trained reducer made them
            params["reducer"] = self.model.reducer.design
        return params
