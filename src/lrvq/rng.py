"""Random numbers that belong to scenes, not to batches.

With one generator for a whole run, a scene's forecasts depend on which scenes were sampled
before it: changing ``--batch-size``, ``--limit`` or the row order of an input CSV changed the
forecasts of the same scene under the same seed. Here each scene gets its own
``torch.Generator``, seeded from the run seed and a *scene key* (its index in the published
split, or for CSV input its scene label and first frame), so a scene draws the same numbers
wherever it sits in a batch.

:class:`SceneRNG` holds the generators of the scenes of a batch. The sampler asks it for
uniforms laid out as its tensors are: :meth:`SceneRNG.rows` for a tensor whose first axis
holds each scene's rows block after block (the packed agent-samples of the reverse
diffusion), :meth:`SceneRNG.rows_of` for a padded ``(B * A)`` grid where only real agents draw
(k-means and uniform selection). :func:`uniform` draws from either, or from a plain
``torch.Generator`` (then results depend on batch order, as before). The one Python loop here
runs over the scenes of a batch, once per draw, to call each generator: the numbers
themselves are drawn in one call per scene.
"""

from __future__ import annotations

import hashlib
from typing import Hashable, Sequence

import torch


def scene_seed(seed: int, key: Hashable) -> int:
    """A 63-bit seed for scene ``key`` under run ``seed`` (BLAKE2, stable across runs and machines)."""
    digest = hashlib.blake2b(f"{int(seed)}|{key}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") & ((1 << 63) - 1)


class SceneRNG:
    """One generator per scene of a batch, seeded from ``(seed, key)``."""

    def __init__(self, generators: Sequence[torch.Generator]):
        self.generators = list(generators)

    @classmethod
    def from_keys(cls, seed: int, keys: Sequence[Hashable], device: torch.device | str = "cpu") -> "SceneRNG":
        return cls([torch.Generator(device=device).manual_seed(scene_seed(seed, k)) for k in keys])

    def __len__(self) -> int:
        return len(self.generators)

    def subset(self, index: torch.Tensor | Sequence[int]) -> "SceneRNG":
        """The generators of some scenes (the same objects: their streams continue)."""
        return SceneRNG([self.generators[int(i)] for i in index])

    def rows(self, counts: torch.Tensor | Sequence[int]) -> "RowRNG":
        """Uniforms for a tensor whose first axis holds ``counts[b]`` rows of scene ``b``, in order."""
        return RowRNG(self.generators, [int(c) for c in counts])

    def rows_of(self, agent_mask: torch.Tensor) -> "RowRNG":
        """Uniforms for a ``(B * A, ...)`` grid of scenes x agent slots: real agents draw, in
        scene order; padding slots get zeros and take nothing from any stream."""
        index = agent_mask.reshape(-1).nonzero().squeeze(1)
        return RowRNG(self.generators, agent_mask.sum(1).tolist(), size=agent_mask.numel(), index=index)


class RowRNG:
    """Per-scene uniforms for one row layout (see :meth:`SceneRNG.rows` and :meth:`SceneRNG.rows_of`)."""

    def __init__(self, generators: Sequence[torch.Generator], counts: Sequence[int],
                 size: int | None = None, index: torch.Tensor | None = None):
        if len(generators) != len(counts):
            raise ValueError(f"{len(generators)} scene generators for {len(counts)} scenes")
        self.generators, self.counts = generators, [int(c) for c in counts]
        self.size = sum(self.counts) if size is None else int(size)
        self.index = index

    def rand(self, shape: Sequence[int], device: torch.device | str | None = None) -> torch.Tensor:
        shape = tuple(shape)
        if shape[0] != self.size:
            raise ValueError(f"rows of {self.size} expected, got shape {shape}")
        tail = shape[1:]
        parts = [torch.rand((n, *tail), generator=g, device=g.device) for g, n in zip(self.generators, self.counts)]
        u = torch.cat(parts) if parts else torch.empty((0, *tail))
        if device is not None:
            u = u.to(device)
        if self.index is None:
            return u
        out = torch.zeros(shape, device=u.device)
        out[self.index.to(u.device)] = u
        return out


def uniform(shape: Sequence[int], generator: torch.Generator | RowRNG | None,
            device: torch.device | str | None = None) -> torch.Tensor:
    """Uniforms in [0, 1) of ``shape`` from a per-scene :class:`RowRNG` or a plain generator."""
    if isinstance(generator, RowRNG):
        return generator.rand(shape, device)
    return torch.rand(tuple(shape), generator=generator, device=device)
