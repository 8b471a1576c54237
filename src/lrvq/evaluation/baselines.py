"""Model-free baselines: constant velocity, deterministic and sampled.

They give every table a floor that needs no training, and check the metric pipeline end to end
(constant velocity on SDD test is a number anyone can recompute with numpy).

Every predictor has the same small interface, which the evaluation code relies on:
``name``, ``fit(train_set) -> self``, ``predict(batch, k, generator=None) -> (B, A, K, T, 2)``
and ``params() -> dict`` (what to record in a results file).
"""

from __future__ import annotations

import functools
import math
from typing import Iterable

import torch

from lrvq.data.batch import SceneBatch, SceneSet


def _last_position_and_velocity(past: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Last observed position and per-step velocity from the last two observed points."""
    last = past[..., -1, :]
    if past.shape[-2] < 2:
        return last, torch.zeros_like(last)
    return last, last - past[..., -2, :]


def _extrapolate(last: torch.Tensor, velocity: torch.Tensor, steps: int) -> torch.Tensor:
    """``last + t * velocity`` for t = 1..steps; ``(..., 2) -> (..., steps, 2)``."""
    t = torch.arange(1, steps + 1, dtype=last.dtype, device=last.device)[:, None]
    return last[..., None, :] + t * velocity[..., None, :]


class ConstantVelocity:
    """p_hat(t) = p_last + t * (p_last - p_prev): one deterministic future per agent."""

    name = "cv"
    stochastic = False
    coherent = True  # one deterministic future per agent: any sample index is the scene's

    def fit(self, train_set: SceneSet | None = None) -> "ConstantVelocity":
        return self

    def predict(
        self, batch: SceneBatch, k: int = 1, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """(B, A, k, T, 2); the k samples are identical copies (k=1 is the honest setting)."""
        last, vel = _last_position_and_velocity(batch.past)
        pred = _extrapolate(last, vel, batch.future.shape[2])  # (B, A, T, 2)
        return pred[:, :, None].expand(-1, -1, k, -1, -1)

    def params(self) -> dict:
        return {}


def _perturbed(
    last: torch.Tensor,
    vel: torch.Tensor,
    eps: torch.Tensor,
    sigma_speed: float,
    sigma_heading: float,
    steps: int,
) -> torch.Tensor:
    """Constant-velocity futures with speed x exp(sigma_s*eps0) and heading + sigma_h*eps1.

    last, vel: (..., 2); eps: (..., K, 2) standard normal; returns (..., K, steps, 2).
    """
    scale = torch.exp(sigma_speed * eps[..., 0])
    angle = sigma_heading * eps[..., 1]
    cos, sin = torch.cos(angle) * scale, torch.sin(angle) * scale
    vx, vy = vel[..., None, 0], vel[..., None, 1]
    v = torch.stack([cos * vx - sin * vy, sin * vx + cos * vy], dim=-1)  # (..., K, 2)
    return _extrapolate(last[..., None, :].expand_as(v), v, steps)


class SampledConstantVelocity:
    """Constant velocity with K samples of perturbed speed and heading.

    Sample j of an agent moves at the last observed velocity, its speed multiplied by
    ``exp(sigma_speed * e1)`` and its heading rotated by ``sigma_heading * e2`` radians
    (``e1, e2 ~ N(0, 1)``, fixed over the future).

    The two sigmas are fitted by :meth:`fit` with a grid search that minimises per-agent
    minADE_K at the full horizon on a random subset (default 5000 agents) of the split it is
    given; ``lrvq evaluate`` passes the ``fit`` split (train minus validation), so no
    hyper-parameter sees val or test.
    The search reuses one set of noise draws for every grid point (common random numbers), so
    the comparison between grid points is not blurred by sampling noise.
    """

    name = "cv-sampled"
    stochastic = True
    # Agents are perturbed independently, so sample k of every agent is one joint draw of a
    # model whose agents are independent: the joint metrics are those of that model.
    coherent = True

    # Coarse log-spaced grid (factor 2), then a finer one around its best point.
    SPEED_GRID = (0.03, 0.06, 0.125, 0.25, 0.5, 1.0)
    HEADING_GRID = (0.03, 0.06, 0.125, 0.25, 0.5, 1.0)  # radians
    REFINE = (0.7, 0.85, 1.0, 1.2, 1.4)

    def __init__(
        self, sigma_speed: float | None = None, sigma_heading: float | None = None
    ) -> None:
        self.sigma_speed = sigma_speed
        self.sigma_heading = sigma_heading
        self.fit_info: dict = {}

    @property
    def fitted(self) -> bool:
        return self.sigma_speed is not None and self.sigma_heading is not None

    def fit(
        self,
        train_set: SceneSet,
        k: int = 20,
        max_agents: int = 5000,
        seed: int = 0,
    ) -> "SampledConstantVelocity":
        """Choose the sigmas that minimise minADE_k on up to ``max_agents`` training agents."""
        scenes = train_set.scenes
        mask = scenes.agent_mask
        past, future = scenes.past[mask].float(), scenes.future[mask].float()  # (N, ., 2)
        if past.shape[0] == 0:
            raise ValueError("cannot fit sampled constant velocity on a split with no agents")
        g = torch.Generator().manual_seed(seed)
        if past.shape[0] > max_agents:
            keep = torch.randperm(past.shape[0], generator=g)[:max_agents]
            past, future = past[keep], future[keep]
        last, vel = _last_position_and_velocity(past)
        eps = torch.randn(past.shape[0], k, 2, generator=g)
        rel = (future - last[:, None])[:, None]  # (N, 1, T, 2): future relative to the last point
        t = torch.arange(1, future.shape[1] + 1, dtype=rel.dtype)
        # Transcendentals depend on one sigma each: compute them once per grid value.
        speed_of = functools.lru_cache(None)(lambda s: torch.exp(s * eps[..., 0]))
        turn_of = functools.lru_cache(None)(
            lambda h: (torch.cos(h * eps[..., 1]), torch.sin(h * eps[..., 1]))
        )

        def score(s: float, h: float) -> float:
            scale, (cos, sin) = speed_of(s), turn_of(h)
            vx = scale * (cos * vel[:, None, 0] - sin * vel[:, None, 1])  # (N, K)
            vy = scale * (sin * vel[:, None, 0] + cos * vel[:, None, 1])
            dx = vx[..., None] * t - rel[..., 0]  # (N, K, T)
            dy = vy[..., None] * t - rel[..., 1]
            ade = torch.sqrt(dx * dx + dy * dy).mean(-1)
            return float(ade.min(dim=1).values.mean())

        def search(speeds: Iterable[float], headings: Iterable[float]) -> tuple[float, float, float]:
            results = [(score(s, h), s, h) for s in speeds for h in headings]
            return min(results)

        best, s, h = search(self.SPEED_GRID, self.HEADING_GRID)
        best, s, h = search([s * f for f in self.REFINE], [h * f for f in self.REFINE])
        self.sigma_speed, self.sigma_heading = s, h
        self.fit_info = {
            "fit_split": train_set.split,
            "fit_agents": int(past.shape[0]),
            "fit_k": k,
            "fit_min_ade": best,
            "fit_objective": "per-agent minADE_K at the full horizon, grid search",
        }
        return self

    def predict(
        self, batch: SceneBatch, k: int = 20, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """(B, A, k, T, 2) samples; pass a seeded ``generator`` for reproducible draws."""
        if not self.fitted:
            raise RuntimeError("SampledConstantVelocity.predict called before fit()")
        last, vel = _last_position_and_velocity(batch.past)
        B, A = batch.past.shape[:2]
        device = generator.device if generator is not None else torch.device("cpu")
        eps = torch.randn(B, A, k, 2, generator=generator, device=device)
        eps = eps.to(device=batch.past.device, dtype=batch.past.dtype)
        return _perturbed(
            last, vel, eps, self.sigma_speed, self.sigma_heading, batch.future.shape[2]
        )

    def params(self) -> dict:
        return {
            "sigma_speed": self.sigma_speed,
            "sigma_heading_rad": self.sigma_heading,
            "sigma_heading_deg": None if self.sigma_heading is None else math.degrees(self.sigma_heading),
            **self.fit_info,
        }


BASELINES = {"cv": ConstantVelocity, "cv-sampled": SampledConstantVelocity}


def get_baseline(name: str):
    """A fresh, unfitted baseline predictor by name (``cv`` or ``cv-sampled``)."""
    try:
        return BASELINES[name]()
    except KeyError:
        raise ValueError(f"unknown baseline {name!r} (known: {', '.join(BASELINES)})") from None
