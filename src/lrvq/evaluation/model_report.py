"""Reports on a trained model beyond the forecasting table.

:func:`reconstruction_report` is the stage-1 report (reconstruction ADE/FDE and codebook use),
for a stage-1 checkpoint or the VQ-VAE inside a stage-2 one. :func:`diagnostics` adds, to a
forecaster's results, the prior's code accuracy and the VQ-VAE's reconstruction on the same
scenes (what ``lrvq evaluate --checkpoint`` prints under its table). :func:`load_split` reads
the split a checkpoint was trained for, with its own validation settings.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from lrvq.checkpoints import check_dataset, load_forecaster, load_vqvae
from lrvq import data as lrvq_data  # looked up at call time (tests stand in for load_dataset)
from lrvq.data.batch import SceneSet, limit_scenes
from lrvq.evaluation.prior import prior_metrics
from lrvq.evaluation.reconstruction import reconstruction_metrics
from lrvq.evaluation.report import machine
from lrvq.models.lrvq import LRVQ


def load_split(
    meta: dict[str, Any],
    dataset: str | None = None,
    split: str = "test",
    data_dir: str | None = None,
    val_fraction: float = 0.1,
    split_seed: int = 0,
    limit: int | None = None,
    allow_other_dataset: bool = False,
    source: str = "checkpoint",
    val_by: str = "scene",
) -> tuple[str, SceneSet]:
    """``(spec, scenes)``: a split of ``dataset`` (default: the checkpoint's own dataset). On its own
    dataset the split is cut with the checkpoint's validation fraction, seed, ``val_by`` and
    ``hold_out`` where it records them, so a cross-validation model's "test" is its held-out
    location; on another dataset with the caller's ``val_fraction``, ``split_seed`` and ``val_by``
    (a CSV has no videos to carve by, whatever the model was trained with). A dataset of another
    family or unit than the checkpoint's is refused unless ``allow_other_dataset`` (see
    :func:`lrvq.checkpoints.check_dataset`)."""
    data = meta["config"]["data"]
    dataset = dataset or data["dataset"]
    check_dataset(meta, dataset, source, allow=allow_other_dataset)
    own = dataset == data["dataset"]
    scenes = lrvq_data.load_dataset(dataset, split, data_dir=data_dir,
                          val_fraction=data.get("val_fraction", val_fraction) if own else val_fraction,
                          split_seed=data.get("split_seed", split_seed) if own else split_seed,
                          val_by=data.get("val_by", "scene") if own else val_by,
                          **({"hold_out": data["hold_out"]} if data.get("hold_out") and own else {}))
    return dataset, limit_scenes(scenes, limit)


def reconstruction_report(path: str | Path, meta: dict[str, Any], scenes: SceneSet, dataset: str,
                          checkpoint: str, device: str = "cpu", progress: bool = False) -> dict[str, Any]:
    """Stage-1 report of the VQ-VAE in ``path`` (either stage) on ``scenes``."""
    path = Path(path)
    if meta.get("stage") == "vqvae":
        model = load_vqvae(path, device)[0]
    else:
        model = load_forecaster(path, device)[0].vqvae
    metrics = reconstruction_metrics(model, scenes, meta.get("lambda_xi", 1.0), progress=progress)
    return {"dataset": dataset, "split": scenes.split, "method": f"reconstruction ({path.name})",
            "num_scenes": len(scenes), "num_agents": metrics.pop("num_agents"), "unit": scenes.info.unit,
            "metrics": metrics, "checkpoint": checkpoint, "extra": {"machine": machine()}}


def diagnostics(model: LRVQ, scenes: SceneSet, seconds: float, num_agents: int,
                progress: bool = False) -> dict[str, Any]:
    """Reconstruction and prior code accuracy on ``scenes``, and a one-line summary of them.
    ``progress``: a bar on stderr for each pass (the passes take a minute on a whole test split)."""
    with torch.no_grad():
        recon = {k: v for k, v in reconstruction_metrics(model.vqvae, scenes, float(model.lambda_xi),
                                                         progress=progress).items() if k != "num_agents"}
        prior = prior_metrics(model, scenes, chain=True, progress=progress)
    summary = (
        f"reconstruction ADE/FDE {recon['recon_ade']:.3f}/{recon['recon_fde']:.3f} {scenes.info.unit}; "
        f"prior code accuracy {prior['acc']:.3f} (from all-[MASK]: {prior['acc_masked']:.3f}; "
        f"a full sampled chain, the authors' way: {prior['acc_chain']:.3f}); "
        f"{seconds:.1f} s for {num_agents} agents"
    )
    return {"reconstruction": recon, "prior": prior, "summary": summary}
