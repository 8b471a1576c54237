"""Training-time augmentation and batching order.

Rotation: a scene is turned as a whole about its centre, so relative geometry between agents
(what the social attention sees) is kept. Scaling: a scene is stretched about the same centre,
so every speed and every distance in it scales by one factor (walking speeds differ between
places: the ETH/UCY test scenes' mean speeds range from 0.19 to 0.52 m per step). Bucketing:
SDD scenes hold 1 to 21 agents; padding a random batch to its largest scene would waste most
of the compute, so training batches group scenes of similar size.
"""

from __future__ import annotations

import math
from dataclasses import replace

import torch

from lrvq.data.batch import SceneBatch


def scene_centre(past: torch.Tensor, agent_mask: torch.Tensor) -> torch.Tensor:
    """(B, 1, 1, 2): the mean last observed position of each scene's real agents."""
    m = agent_mask.unsqueeze(-1).to(past.dtype)  # (B,A,1)
    return ((past[:, :, -1] * m).sum(1) / m.sum(1).clamp_min(1))[:, None, None]



def rotate_scenes(batch: SceneBatch, max_degrees: float, generator: torch.Generator) -> SceneBatch:
    """Rotate each scene by an angle drawn uniformly from [0, max_degrees] about its centre."""
    if max_degrees <= 0:
        return batch
    B = batch.num_scenes
    angle = torch.rand(B, generator=generator) * math.radians(max_degrees)
    cos, sin = angle.cos(), angle.sin()
    rot = torch.stack([torch.stack([cos, -sin], -1), torch.stack([sin, cos], -1)], -2)  # (B,2,2)
    rot = rot.to(batch.past.device)
    centre = scene_centre(batch.past, batch.agent_mask)

    def turn(x: torch.Tensor) -> torch.Tensor:
        return torch.einsum("bij,batj->bati", rot, x - centre) + centre

    return replace(batch, past=turn(batch.past), future=turn(batch.future))


def scale_scenes(batch: SceneBatch, scale_range: tuple[float, float], generator: torch.Generator) -> SceneBatch:
    """Stretch each scene about its centre by a factor drawn log-uniformly from ``scale_range``.

    ``(1, 1)`` returns the batch unchanged and draws nothing from ``generator`` (so runs without
    scaling keep their random stream).
    """
    low, high = scale_range
    if low == high == 1.0:
        return batch
    u = torch.rand(batch.num_scenes, generator=generator)
    return stretch_scenes(batch, torch.exp(math.log(low) + u * (math.log(high) - math.log(low))))


def stretch_scenes(batch: SceneBatch, factor: torch.Tensor | float) -> SceneBatch:
    """Stretch scene b about its centre by ``factor[b]`` (or every scene by one number), past and future."""
    factor = torch.as_tensor(factor, dtype=batch.past.dtype, device=batch.past.device).expand(batch.num_scenes)
    factor = factor[:, None, None, None]
    centre = scene_centre(batch.past, batch.agent_mask)

    def stretch(x: torch.Tensor) -> torch.Tensor:
        return (x - centre) * factor + centre

    return replace(batch, past=stretch(batch.past), future=stretch(batch.future))


def bucketed_order(
    indices: torch.Tensor, agent_counts: torch.Tensor, batch_size: int, generator: torch.Generator
) -> list[torch.Tensor]:
    """Split ``indices`` into batches of scenes with similar agent counts, in random order.

    Indices are shuffled, stably sorted by agent count (so scenes of equal size stay in random
    order), cut into batches, and the batches are shuffled.
    """
    idx = indices[torch.randperm(len(indices), generator=generator)]
    idx = idx[torch.sort(agent_counts[idx], stable=True).indices]
    chunks = list(torch.split(idx, batch_size))
    order = torch.randperm(len(chunks), generator=generator).tolist()
    return [chunks[i] for i in order]
