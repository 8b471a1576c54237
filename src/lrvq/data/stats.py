"""Counts and basic statistics of a SceneSet, for reports and for sanity checks of readers."""

from __future__ import annotations

import numpy as np
import torch

from .batch import SceneSet


def scene_step_length(past: torch.Tensor, agent_mask: torch.Tensor) -> torch.Tensor:
    """(B,) each scene's speed as the model sees it: its real agents' mean observed step length
    (unit per step; NaN steps count as 0, a scene without real agents is 0). What
    ``LRVQ.speed_cap`` compares with."""
    m = agent_mask.to(past.dtype)
    step = (past[:, :, 1:] - past[:, :, :-1]).norm(dim=-1).mean(-1)  # (B, A)
    return (torch.nan_to_num(step) * m).sum(1) / m.sum(1).clamp_min(1)


def describe(scenes: SceneSet) -> dict:
    """Scenes, agents, agents per scene and per-step speed (unit/s) over past+future.

    Speeds are ``|p[t+1] - p[t]| / step_seconds`` over every consecutive pair of the joined
    past and future of every real agent (so the past->future step is included).
    """
    b, info = scenes.scenes, scenes.info
    mask = b.agent_mask
    per_scene = mask.sum(1).to(torch.float64)
    traj = torch.cat([b.past, b.future], 2)[mask]  # (N, Tp+T, 2) real agents only
    speed = (traj[:, 1:] - traj[:, :-1]).norm(dim=-1).flatten().to(torch.float64)
    speed = (speed / info.step_seconds).numpy()
    empty = speed.size == 0

    def stat(fn):
        return float(fn(speed)) if not empty else float("nan")

    scene_step = scene_step_length(b.past, mask).to(torch.float64).numpy()

    def quantile(q):
        return round(float(np.quantile(scene_step, q)), 4) if len(scenes) else float("nan")

    return {
        "name": info.name,
        "split": scenes.split,
        "unit": info.unit,
        "step_seconds": info.step_seconds,
        "past_len": info.past_len,
        "future_len": info.future_len,
        "scenes": len(scenes),
        "agents": int(mask.sum()),
        "agents_per_scene": {
            "mean": float(per_scene.mean()) if len(scenes) else float("nan"),
            "min": int(per_scene.min()) if len(scenes) else 0,
            "max": int(per_scene.max()) if len(scenes) else 0,
        },
        "speed": {
            "mean": stat(np.mean),
            "p50": stat(lambda s: np.percentile(s, 50)),
            "p99": stat(lambda s: np.percentile(s, 99)),
            "max": stat(np.max),
        },
        "scene_step": {"p50": quantile(0.5), "p90": quantile(0.9), "p99": quantile(0.99), "max": quantile(1.0)},
    }
