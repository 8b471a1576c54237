"""``lrvq evaluate --checkpoint``: score a trained model on a split.

A stage-1 checkpoint (or ``--reconstruct``) gives the reconstruction report. A stage-2
checkpoint gives the forecasting table (N guesses -> K, per-agent and joint minADE/minFDE at
every horizon) plus, in ``extra``, the prior's code accuracy and the VQ-VAE's reconstruction
ADE on the same split.
"""

from __future__ import annotations

import argparse
from typing import Any

import torch

from lrvq.data import load_dataset
from lrvq.evaluation.reconstruction import reconstruction_metrics
from lrvq.evaluation.report import evaluate_predictor
from lrvq.models.lrvq import ForecastPredictor
from lrvq.training.checkpoint import read_checkpoint
from lrvq.training.prior_stage import load_forecaster, prior_metrics
from lrvq.training.stages import load_vqvae
from lrvq.weights import resolve_checkpoint


def load_split(args: argparse.Namespace, meta: dict[str, Any]):
    from lrvq.cli import limit_scenes

    data = meta["config"]["data"]
    dataset = args.dataset or data["dataset"]
    scenes = load_dataset(dataset, args.split, data_dir=args.data_dir,
                          val_fraction=data.get("val_fraction", args.val_fraction),
                          split_seed=data.get("split_seed", args.split_seed))
    return dataset, limit_scenes(scenes, args.limit)


def evaluate_checkpoint(args: argparse.Namespace) -> dict[str, Any]:
    path = resolve_checkpoint(args.checkpoint)
    _, meta = read_checkpoint(path)
    dataset, scenes = load_split(args, meta)
    stage = meta.get("stage")
    if stage == "vqvae" or args.reconstruct:
        model = load_vqvae(path, args.device)[0] if stage == "vqvae" else load_forecaster(path, args.device)[0].vqvae
        metrics = reconstruction_metrics(model, scenes, meta.get("lambda_xi", 1.0))
        return {"dataset": dataset, "split": scenes.split, "method": f"reconstruction ({path.name})",
                "num_scenes": len(scenes), "num_agents": metrics.pop("num_agents"), "unit": scenes.info.unit,
                "metrics": metrics, "checkpoint": args.checkpoint}
    model, meta = load_forecaster(path, args.device)
    predictor = ForecastPredictor(model, args.samples, args.select, args.steps)
    method = f"lrvq {args.samples}->{args.k} {args.select}" if args.select != "none" else f"lrvq N=K={args.k}"
    results = evaluate_predictor(
        predictor, scenes, args.k, dataset=dataset, method=method,
        batch_size=args.batch_size or 64, seed=args.seed, device=args.device,
        progress=not args.no_progress,
        extra={"checkpoint": args.checkpoint, "params": predictor.params(), "limit": args.limit},
    )
    with torch.no_grad():
        results["extra"]["reconstruction"] = {k: v for k, v in reconstruction_metrics(model.vqvae, scenes, float(model.lambda_xi)).items() if k != "num_agents"}
        results["extra"]["prior"] = prior_metrics(model, scenes)
    results["extra"]["summary"] = (
        f"reconstruction ADE/FDE {results['extra']['reconstruction']['recon_ade']:.3f}/"
        f"{results['extra']['reconstruction']['recon_fde']:.3f} {scenes.info.unit}; prior code accuracy "
        f"{results['extra']['prior']['acc']:.3f} (from all-[MASK]: {results['extra']['prior']['acc_masked']:.3f}); "
        f"{results['extra']['seconds']:.1f} s for {results['num_agents']} agents"
    )
    return results
