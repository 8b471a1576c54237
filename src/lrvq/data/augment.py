"""Training-time augmentation and batching order.

Rotation: a scene is turned as a whole about its centre, so relative geometry between agents
(what the social attention sees) is kept. Bucketing: SDD scenes hold 1 to 21 agents; padding
a random batch to its largest scene would waste most of the compute, so training batches
group scenes of similar size.
"""

from __future__ import annotations

import math
from dataclasses import replace

import torch

from lrvq.data.batch import SceneBatch


def rotate_scenes(batch: SceneBatch, max_degrees: float, generator: torch.Generator) -> SceneBatch:
    """Rotate each scene by an angle drawn uniformly from [0, max_degrees] about its centre.

    The centre is the mean last observed position of the scene's real agents.
    """
    if max_degrees <= 0:
        return batch
    B = batch.num_scenes
    angle = torch.rand(B, generator=generator) * math.radians(max_degrees)
    cos, sin = angle.cos(), angle.sin()
    rot = torch.stack([torch.stack([cos, -sin], -1), torch.stack([sin, cos], -1)], -2)  # (B,2,2)
    rot = rot.to(batch.past.device)
    m = batch.agent_mask.unsqueeze(-1).float()  # (B,A,1)
    centre = (batch.past[:, :, -1] * m).sum(1) / m.sum(1).clamp_min(1)  # (B,2)
    centre = centre[:, None, None]

    def turn(x: torch.Tensor) -> torch.Tensor:
        return torch.einsum("bij,batj->bati", rot, x - centre) + centre

    return replace(batch, past=turn(batch.past), future=turn(batch.future))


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
