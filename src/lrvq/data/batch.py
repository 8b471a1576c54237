"""The one typed scene structure every reader returns and every model and metric consumes.

A *scene* is a group of agents observed over the same frames. Scenes have different agent
counts, so agents are padded to a common ``A`` and an ``agent_mask`` marks the real ones.
Coordinates are absolute, in the dataset's unit (pixels for SDD, metres elsewhere); models do
their own normalisation.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Iterator

import numpy as np
import torch


@dataclass(frozen=True)
class DatasetInfo:
    """Facts about a dataset that metrics, models and reports need."""

    name: str
    step_seconds: float  # time between two steps
    unit: str  # unit of coordinates and metrics, e.g. "px" or "m"
    past_len: int  # Tp
    future_len: int  # T
    horizons: tuple[float, ...]  # seconds at which ADE/FDE are reported
    scale: float = 1.0  # coordinate scale used by models for normalisation (authors' values)

    def horizon_steps(self, seconds: float) -> int:
        """Number of future steps covering ``seconds`` (e.g. 4.8 s at 0.4 s/step -> 12)."""
        steps = int(round(seconds / self.step_seconds))
        if not 1 <= steps <= self.future_len:
            raise ValueError(f"horizon {seconds}s is outside the {self.future_len}-step future")
        return steps


@dataclass
class SceneBatch:
    """A batch of B scenes with up to A agents each.

    past:       (B, A, Tp, 2) float32, observed positions
    future:     (B, A, T, 2)  float32, positions to predict
    agent_mask: (B, A) bool, True for real agents, False for padding
    info:       the dataset's facts (step, unit, horizons)
    scene_ids:  (B,) int64 index of each scene in its published split (kept by subsets such as
                fit/val, so results can be traced back to the source windows)
    """

    past: torch.Tensor
    future: torch.Tensor
    agent_mask: torch.Tensor
    info: DatasetInfo
    scene_ids: torch.Tensor = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        B, A, Tp, _ = self.past.shape
        if self.future.shape[:2] != (B, A) or self.agent_mask.shape != (B, A):
            raise ValueError(
                f"inconsistent shapes: past {tuple(self.past.shape)}, "
                f"future {tuple(self.future.shape)}, mask {tuple(self.agent_mask.shape)}"
            )
        if self.scene_ids is None:
            self.scene_ids = torch.arange(B)

    @property
    def num_scenes(self) -> int:
        return self.past.shape[0]

    @property
    def num_agents(self) -> int:
        """Number of real (unpadded) agents in the batch."""
        return int(self.agent_mask.sum())

    def to(self, device: torch.device | str) -> "SceneBatch":
        return replace(
            self,
            past=self.past.to(device),
            future=self.future.to(device),
            agent_mask=self.agent_mask.to(device),
            scene_ids=self.scene_ids.to(device),
        )

    def select(self, index: torch.Tensor | np.ndarray | slice) -> "SceneBatch":
        """Sub-batch of the given scenes, with agent padding trimmed to the largest scene."""
        if isinstance(index, np.ndarray):
            index = torch.from_numpy(index)
        mask = self.agent_mask[index]
        a = max(int(mask.sum(1).max()), 1) if mask.numel() else 1
        return replace(
            self,
            past=self.past[index][:, :a],
            future=self.future[index][:, :a],
            agent_mask=mask[:, :a],
            scene_ids=self.scene_ids[index],
        )


@dataclass
class SceneSet:
    """All scenes of one split, held as one padded SceneBatch, with batching helpers.

    Agents are packed to the front of each scene (padding last), so trimming ``A`` to the
    largest scene in a batch is a slice.
    """

    scenes: SceneBatch
    split: str

    @property
    def info(self) -> DatasetInfo:
        return self.scenes.info

    def __len__(self) -> int:
        return self.scenes.num_scenes

    @property
    def num_agents(self) -> int:
        return self.scenes.num_agents

    def subset(self, index, split: str | None = None) -> "SceneSet":
        """The scenes at ``index``: a slice, or a non-empty sequence of scene indices (a list,
        ``range(10)``, an integer NumPy array or CPU tensor), each in ``0 .. len(self) - 1``.
        Anything else (text, floats, bools, negative or too large indices, an empty selection, a
        tensor on another device) is a ValueError saying what was given."""
        return self._take(scene_indices(index, len(self)), split)

    def _take(self, index: np.ndarray, split: str | None = None) -> "SceneSet":
        """The scenes at checked ``index`` (may be empty: a carved split with no scenes)."""
        return SceneSet(self.scenes.select(torch.from_numpy(np.ascontiguousarray(index))), split or self.split)

    def batches(
        self,
        batch_size: int,
        shuffle: bool = False,
        generator: torch.Generator | None = None,
        indices: np.ndarray | torch.Tensor | None = None,
    ) -> Iterator[SceneBatch]:
        """Yield SceneBatches of ``batch_size`` scenes (the last one may be smaller).

        ``indices`` restricts to a subset (e.g. one rank's shard under DDP); ``shuffle`` permutes
        with ``generator`` so runs are reproducible.
        """
        idx = torch.arange(len(self)) if indices is None else torch.as_tensor(indices)
        if shuffle:
            idx = idx[torch.randperm(len(idx), generator=generator)]
        for start in range(0, len(idx), batch_size):
            yield self.scenes.select(idx[start : start + batch_size])


def scene_indices(index, n: int) -> np.ndarray:
    """``index`` (see :meth:`SceneSet.subset`) as int64 scene indices of a set of ``n`` scenes."""
    if isinstance(index, slice):
        return np.arange(n)[index]
    if isinstance(index, (str, bytes)) or np.isscalar(index):
        raise ValueError(f"subset takes a sequence of scene indices or a slice, not {type(index).__name__} {index!r}")
    if isinstance(index, torch.Tensor):
        if index.device.type != "cpu":
            raise ValueError(f"subset takes indices on the CPU, not a tensor on {index.device}")
        index = index.numpy()
    values = np.asarray(index)
    if values.size == 0:
        raise ValueError("subset of no scenes: give at least one scene index")
    if values.ndim != 1 or values.dtype.kind not in "iu":
        kind = "bools" if values.dtype.kind == "b" else f"{values.dtype} values" if values.ndim == 1 else f"shape {values.shape}"
        raise ValueError(f"subset takes a flat sequence of whole scene indices, not {kind}")
    bad = (values < 0) | (values >= n)
    if bad.any():
        raise ValueError(f"scene index {int(values[bad][0])} is out of range: this set has {n} scenes (0 .. {n - 1})")
    return values.astype(np.int64)


def limit_scenes(sceneset: SceneSet, limit: int | None) -> SceneSet:
    """The first ``limit`` scenes of a split (all without a limit)."""
    if limit is None or limit >= len(sceneset):
        return sceneset
    return sceneset._take(np.arange(limit))


def pack_scenes(
    past: list[np.ndarray] | np.ndarray,
    future: list[np.ndarray] | np.ndarray,
    info: DatasetInfo,
) -> SceneBatch:
    """Build a padded SceneBatch from per-scene arrays of shape (A_i, Tp, 2) and (A_i, T, 2)."""
    if isinstance(past, np.ndarray) and past.ndim == 4:
        B, A = past.shape[:2]
        return SceneBatch(
            past=torch.as_tensor(past, dtype=torch.float32),
            future=torch.as_tensor(future, dtype=torch.float32),
            agent_mask=torch.ones(B, A, dtype=torch.bool),
            info=info,
        )
    counts = np.array([p.shape[0] for p in past], dtype=np.int64)
    B, A = len(past), int(counts.max()) if len(counts) else 0
    P = np.zeros((B, A, info.past_len, 2), np.float32)
    F = np.zeros((B, A, info.future_len, 2), np.float32)
    scene_of = np.repeat(np.arange(B), counts)
    slot = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    P[scene_of, slot] = np.concatenate(past) if B else P[:0, 0]
    F[scene_of, slot] = np.concatenate(future) if B else F[:0, 0]
    mask = np.zeros((B, A), bool)
    mask[scene_of, slot] = True
    return SceneBatch(torch.from_numpy(P), torch.from_numpy(F), torch.from_numpy(mask), info)
