"""Resumable evaluation: the running sums of a long scoring run, saved after every batch.

Scoring a whole test split through the sampler takes hours on a CPU (nba-cle at 20 reverse
steps: about 2.7 CPU-hours), longer than one sitting or one machine lease. With a progress
file the run saves, after each batch, what it has summed so far (per-horizon error sums and
counts of every method, and the state of a batch-order generator); a killed run started again
with the same file skips the batches already scored and ends with the numbers of an
uninterrupted run. Forecasters draw from per-scene generators (:mod:`lrvq.rng`), so a scene's
forecasts do not depend on where the run was cut.

The file records what it belongs to (methods, k, seed, batch size, the scenes, the caller's
parameters and a digest of the model's weights); resuming a different evaluation from it is
refused with the differing field named. It is written atomically (a crash leaves the previous
batch's state) and left in place when the run ends; the caller removes it once the results
are saved (``lrvq evaluate --resume`` and ``bench/rescore_all.py`` do).
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any

import torch

from lrvq.files import write_bytes_atomic
from lrvq.metrics import MetricAccumulator

FORMAT = "lrvq-evaluation-progress/1"


def _digest(tensors) -> str:
    """BLAKE2 of ``(label, tensor)`` pairs: labels, dtypes, shapes and bytes, in order."""
    h = hashlib.blake2b(digest_size=16)
    for label, t in tensors:
        t = t.detach().cpu().contiguous()
        h.update(f"{label}|{t.dtype}|{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def weights_digest(module: torch.nn.Module) -> str:
    """Digest of every tensor of ``module``'s state dict."""
    return _digest(sorted(module.state_dict().items()))


def scenes_digest(batch) -> str:
    """Digest of a SceneBatch's split indices, agent mask and tracks: which scenes, in which
    order, with which numbers (a few MB of bytes for the largest test split)."""
    return _digest((name, getattr(batch, name)) for name in ("scene_ids", "agent_mask", "past", "future"))


def _canonical(identity: dict[str, Any]) -> dict[str, Any]:
    """``identity`` as JSON would give it back (tuples -> lists, keys -> str)."""
    return json.loads(json.dumps(identity, sort_keys=True, default=str))


class EvaluationProgress:
    """What a run has scored so far: ``batches_done`` batches, the methods' accumulators, the
    seconds spent before this process, and the CPUs that did the work."""

    def __init__(self, path: str | Path, identity: dict[str, Any], accumulators: dict[str, MetricAccumulator]):
        self.path = Path(path)
        self.identity = _canonical(identity)
        self.accumulators = accumulators
        self.batches_done = 0
        self.seconds_before = 0.0
        self.cpus: list[str] = []
        self.resumed_from = 0

    def restore(self, generator: torch.Generator | None) -> bool:
        """Load the saved state if the file exists; True if there was one. Raises ValueError
        (naming the file and the field) if it belongs to another evaluation."""
        if not self.path.exists():
            return False
        try:
            state = torch.load(self.path, weights_only=True)
        except Exception:  # noqa: BLE001: a torn or foreign file, whatever torch raises (its
            # message may advise weights_only=False, i.e. unpickling: never repeated here)
            raise ValueError(f"{self.path}: not an lrvq evaluation progress file (it cannot be read as one), so "
                             "lrvq did not write it; give --progress-file a path of its own") from None
        if not isinstance(state, dict) or state.get("format") != FORMAT:
            raise ValueError(f"{self.path}: not an lrvq evaluation progress file ({FORMAT}), so lrvq did not write it; "
                             "give --progress-file a path of its own")
        saved = json.loads(state["identity"])
        for key in sorted(set(saved) | set(self.identity)):
            if saved.get(key) != self.identity.get(key):
                raise ValueError(
                    f"{self.path}: progress of another evaluation ({key}: saved {saved.get(key)!r}, "
                    f"now {self.identity.get(key)!r}); delete it to start afresh, or pass another path")
        for name, acc in self.accumulators.items():
            acc.load_state_dict(state["methods"][name])
        if generator is not None and "generator" in state:
            generator.set_state(state["generator"])
        self.batches_done = self.resumed_from = int(state["batches_done"])
        self.seconds_before = float(state["seconds"])
        self.cpus = list(state["cpus"])
        return True

    def save(self, batches_done: int, seconds: float, generator: torch.Generator | None, cpu: str) -> None:
        """Write the state after ``batches_done`` batches (``seconds``: this process's share)."""
        self.batches_done = batches_done
        cpus = self.cpus if cpu in self.cpus else [*self.cpus, cpu]
        state = {
            "format": FORMAT,
            "identity": json.dumps(self.identity, sort_keys=True),
            "batches_done": batches_done,
            "seconds": self.seconds_before + seconds,
            "cpus": cpus,
            "methods": {name: acc.state_dict() for name, acc in self.accumulators.items()},
        }
        if generator is not None:
            state["generator"] = generator.get_state()
        data = io.BytesIO()
        torch.save(state, data)
        write_bytes_atomic(self.path, data.getvalue())
        self.cpus = cpus
