"""Best-of-K displacement metrics, per agent and per scene ("joint"), at several horizons.

Shapes: predictions ``(B, A, K, T, 2)``, truth ``(B, A, T, 2)``, ``agent_mask (B, A)``; errors
are in the dataset's unit (``DatasetInfo.unit``). A horizon of ``h`` steps uses future steps
``1..h`` (ADE@h: mean L2 over those steps; FDE@h: L2 at step ``h``).

Exactly how each number is formed:

* ``ade`` (minADE_K): for every real agent, the smallest ADE@h over its K samples. Averaged over
  **all real agents of all scenes** (not over scenes first).
* ``fde`` (minFDE_K): for every real agent, the smallest FDE@h over its K samples, the minimum
  taken **independently** of the ADE minimum (the best-FDE sample may differ from the best-ADE
  sample; this is the field's standard). Averaged over all real agents.
* ``joint_ade`` (scene-level minADE_K): for every scene, the one sample index ``k`` with the
  smallest mean ADE@h over the scene's real agents is chosen; each agent then contributes its
  ADE@h under that ``k``. Averaged over **all real agents** (so a scene counts in proportion to
  its agent count, and with one agent per scene ``joint_ade == ade``).
* ``joint_fde``: the same with FDE@h (its own scene-level choice of ``k``).

* ``collision_rate`` (scene-coherent forecasts only): the share of joint forecasts (scene x sample
  ``k``, over scenes with at least two real agents) in which two agents come closer than
  :func:`collision_threshold` at the same step within the horizon; ``truth_collision_rate`` is the
  same for the ground truth (one "forecast" per scene), the rate a perfect forecast would have.

The joint metrics are only meaningful when the K samples are **scene-coherent** (sample ``k``
of every agent comes from one joint draw of the scene). Every entry point therefore takes a
required ``coherent`` flag, and for incoherent predictions (e.g. per-agent k-means) the joint
values are ``None``: nothing ever pairs index ``k`` of unrelated reductions.

Padded agents (``agent_mask == False``) are excluded everywhere, whatever values they hold.
Sums and counts are kept in float64 so that :class:`MetricAccumulator` gives the same numbers
however a split is cut into batches.
"""

from __future__ import annotations

import torch

from lrvq.data.batch import DatasetInfo, SceneBatch

METRIC_NAMES = ("ade", "fde", "joint_ade", "joint_fde")

PROTOCOL = (
    "best-of-K; ade/fde: min over K per agent (ADE and FDE minima taken independently), "
    "averaged over all real agents; joint_ade/joint_fde: one sample per scene minimising the "
    "scene's mean ADE (resp. FDE), errors averaged over all real agents; "
    "horizon h: ADE over steps 1..h, FDE at step h"
)


def horizon_key(seconds: float) -> str:
    """Key used for a horizon in result dicts, e.g. 4.8 -> "4.8", 1 -> "1.0"."""
    return str(round(float(seconds), 1))


def _check(pred: torch.Tensor, truth: torch.Tensor, agent_mask: torch.Tensor) -> torch.Tensor:
    if pred.dim() == 4:  # a single deterministic prediction per agent
        pred = pred.unsqueeze(2)
    if pred.dim() != 5 or pred.shape[-1] != 2:
        raise ValueError(f"predictions must be (B, A, K, T, 2), got {tuple(pred.shape)}")
    B, A, _, T, _ = pred.shape
    if truth.shape != (B, A, T, 2) or agent_mask.shape != (B, A):
        raise ValueError(
            f"predictions {tuple(pred.shape)} do not match truth {tuple(truth.shape)} "
            f"and mask {tuple(agent_mask.shape)}"
        )
    return pred


def _distances(pred: torch.Tensor, truth: torch.Tensor, agent_mask: torch.Tensor) -> torch.Tensor:
    """L2 error of every sample at every step, (B, A, K, T), exactly zero on padded agents."""
    pred = _check(pred, truth, agent_mask)
    dist = torch.linalg.vector_norm(pred - truth[:, :, None], dim=-1)
    # Padding may hold anything (even inf/NaN): zero it before any reduction touches it.
    return torch.where(agent_mask.bool()[:, :, None, None], dist, torch.zeros((), dtype=dist.dtype))


def _errors(
    dist: torch.Tensor, agent_mask: torch.Tensor, steps: int, coherent: bool
) -> dict[str, torch.Tensor | None]:
    if not 1 <= steps <= dist.shape[-1]:
        raise ValueError(f"horizon of {steps} steps is outside the {dist.shape[-1]}-step future")
    per_sample = {"ade": dist[..., :steps].mean(-1), "fde": dist[..., steps - 1]}  # (B, A, K)
    n = agent_mask.sum(1).clamp(min=1).to(dist.dtype)  # (B,)
    out: dict[str, torch.Tensor | None] = {}
    for name, err in per_sample.items():
        out[name] = err.min(dim=2).values
        if not coherent:
            out[f"joint_{name}"] = None
            continue
        scene_mean = err.sum(1) / n[:, None]  # (B, K); padded rows are zero
        best = scene_mean.argmin(dim=1)  # (B,)
        out[f"joint_{name}"] = err.gather(2, best[:, None, None].expand(-1, err.shape[1], 1))[..., 0]
    return out


def collision_threshold(info: DatasetInfo) -> float:
    """The distance below which two agents at the same step count as colliding: 0.1 m for
    pedestrians (ETH/UCY and metre CSVs; "Joint Metrics Matter", ICCV 2023), 2.5 px for SDD
    (0.1 m at the median 0.04 m/px of SDD's H_SDD.txt) and pixel CSVs, 0.3 m for players (NBA,
    NFL: two centres closer than that overlap bodies)."""
    name = info.name.lower()
    if info.unit == "px":
        return 2.5
    if name.startswith(("nba", "nfl")):
        return 0.3
    return 0.1


def collisions(pred: torch.Tensor, agent_mask: torch.Tensor, threshold: float, steps: tuple[int, ...]
               ) -> tuple[torch.Tensor, int]:
    """``(len(steps),)`` counts of joint forecasts with a collision within the first ``s`` steps
    of each ``s`` in ``steps``, and the number of joint forecasts counted: ``pred (B, A, K, T, 2)``,
    scenes with fewer than two real agents left out."""
    B, A, K, T, _ = pred.shape
    mask = agent_mask.bool()
    many = mask.sum(1) >= 2
    counts = torch.zeros(len(steps), dtype=torch.int64)
    if A < 2 or not bool(many.any()):
        return counts, 0
    pred, mask = pred[many], mask[many]
    pair = mask[:, :, None] & mask[:, None, :] & torch.ones(A, A, dtype=torch.bool).triu(1)  # (b, A, A)
    closest = torch.full((pred.shape[0], K, A, A), float("inf"), dtype=pred.dtype)
    x = pred.permute(0, 2, 3, 1, 4)  # (b, K, T, A, 2)
    for t in range(max(steps)):
        closest = torch.minimum(closest, torch.cdist(x[:, :, t], x[:, :, t]))
        for i, s in enumerate(steps):
            if s == t + 1:
                hit = ((closest < threshold) & pair[:, None]).flatten(2).any(-1)  # (b, K)
                counts[i] = int(hit.sum())
    return counts, int(pred.shape[0]) * K


def agent_errors(
    pred: torch.Tensor, truth: torch.Tensor, agent_mask: torch.Tensor, steps: int, *, coherent: bool
) -> dict[str, torch.Tensor | None]:
    """Per-agent errors at a horizon of ``steps``: a dict of (B, A) tensors, zero on padding.

    Keys are :data:`METRIC_NAMES`; entry ``[b, a]`` is agent ``a``'s error in scene ``b``
    (for the joint metrics, under its scene's chosen sample; ``None`` unless ``coherent``).
    Useful for per-scene analysis.
    """
    return _errors(_distances(pred, truth, agent_mask), agent_mask, steps, coherent)


class MetricAccumulator:
    """Sums errors over batches; :meth:`compute` returns the averages described above.

    >>> acc = MetricAccumulator(info)
    >>> for batch in sceneset.batches(256):
    ...     acc.update(model.predict(batch, k=20), batch, coherent=True)
    >>> acc.compute()["4.8"]["ade"]

    The joint averages are ``None`` as soon as one batch was not scene-coherent.
    """

    def __init__(self, info: DatasetInfo, horizons: tuple[float, ...] | None = None) -> None:
        self.info = info
        self.horizons = tuple(horizons if horizons is not None else info.horizons)
        self.steps = {horizon_key(h): info.horizon_steps(h) for h in self.horizons}
        self.reset()

    def reset(self) -> None:
        self.sums = {key: torch.zeros(len(METRIC_NAMES), dtype=torch.float64) for key in self.steps}
        # joint forecasts with a collision (and the truth's), and how many were counted
        self.collisions = {"pred": torch.zeros(len(self.steps), dtype=torch.int64),
                           "truth": torch.zeros(len(self.steps), dtype=torch.int64), "forecasts": 0, "scenes": 0}
        self.num_agents = 0
        self.num_scenes = 0
        self.coherent = True  # stays True only while every batch was scene-coherent

    def update(self, pred: torch.Tensor, batch: SceneBatch, *, coherent: bool) -> None:
        """Add one batch of predictions ``(B, A, K, T, 2)`` for ``batch``; ``coherent``: whether
        sample k of every agent of a scene comes from one joint draw (see the module doc)."""
        self.update_tensors(pred, batch.future, batch.agent_mask, coherent=coherent)

    def update_tensors(
        self, pred: torch.Tensor, truth: torch.Tensor, agent_mask: torch.Tensor, *, coherent: bool
    ) -> None:
        if not isinstance(coherent, bool):
            raise TypeError(f"coherent must be True or False, got {coherent!r}")
        self.coherent = self.coherent and coherent
        dist = _distances(pred, truth, agent_mask)
        for key, steps in self.steps.items():
            errs = _errors(dist, agent_mask, steps, self.coherent)
            zero = torch.zeros((), dtype=torch.float64)
            totals = torch.stack([zero if errs[m] is None else errs[m].double().sum() for m in METRIC_NAMES])
            self.sums[key] += totals.cpu()
        if self.coherent:
            steps = tuple(self.steps.values())
            thr = collision_threshold(self.info)
            hits, n = collisions(pred.detach().cpu(), agent_mask.cpu(), thr, steps)
            true_hits, scenes = collisions(truth.detach().cpu()[:, :, None], agent_mask.cpu(), thr, steps)
            self.collisions["pred"] += hits
            self.collisions["truth"] += true_hits
            self.collisions["forecasts"] += n
            self.collisions["scenes"] += scenes
        self.num_agents += int(agent_mask.sum())
        self.num_scenes += int(agent_mask.any(dim=1).sum())

    def state_dict(self) -> dict:
        """The running sums and counts (what a resumable evaluation saves after each batch)."""
        return {"sums": dict(self.sums), "num_agents": self.num_agents, "num_scenes": self.num_scenes,
                "coherent": self.coherent, "collisions": dict(self.collisions)}

    def load_state_dict(self, state: dict) -> None:
        """Continue from :meth:`state_dict` of an accumulator with the same horizons."""
        self.sums = {key: state["sums"][key].to(torch.float64) for key in self.steps}
        self.num_agents, self.num_scenes = int(state["num_agents"]), int(state["num_scenes"])
        self.coherent = bool(state["coherent"])
        # a progress file written before collisions were counted: the rates stay unknown (None)
        self.collisions = dict(state["collisions"]) if "collisions" in state else None

    def compute(self) -> dict[str, dict[str, float | None]]:
        """``{horizon key: {ade, fde, joint_ade, joint_fde}}``; NaN if no agent was seen, the
        joint entries ``None`` if any batch was not scene-coherent."""
        n = self.num_agents

        def value(name: str, total: torch.Tensor) -> float | None:
            if name.startswith("joint_") and not self.coherent:
                return None
            return float(total) / n if n else float("nan")

        out = {key: {m: value(m, s[i]) for i, m in enumerate(METRIC_NAMES)} for key, s in self.sums.items()}
        c = self.collisions
        for i, key in enumerate(self.steps):
            known = self.coherent and c is not None
            out[key]["collision_rate"] = float(c["pred"][i]) / c["forecasts"] if known and c["forecasts"] else None
            out[key]["truth_collision_rate"] = float(c["truth"][i]) / c["scenes"] if known and c["scenes"] else None
        return out


def compute_metrics(
    pred: torch.Tensor, batch: SceneBatch, *, coherent: bool
) -> dict[str, dict[str, float | None]]:
    """Metrics of one batch (shortcut for a one-update :class:`MetricAccumulator`)."""
    acc = MetricAccumulator(batch.info)
    acc.update(pred, batch, coherent=coherent)
    return acc.compute()
