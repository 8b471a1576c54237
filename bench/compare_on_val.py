"""Compare forecasters on the validation split (model selection never looks at test).

Per-agent and joint (when scene-coherent) minADE/minFDE of N -> K k-means on the first
``--scenes`` validation scenes of a dataset, for each model and each number of reverse steps:

    python bench/compare_on_val.py sdd runs/sdd-aux1/prior/best.safetensors --steps 10 20 \\
        --scenes 100000 --out val.json
    python bench/compare_on_val.py runs/A/prior/best.safetensors runs/B/prior/best.safetensors
    python bench/compare_on_val.py sdd --scenes 100000 --steps 20 \\
        --temperatures 0.8 1.0 1.25         # the prior's sampling temperature
    python bench/compare_on_val.py runs/sdd-cfg/prior --guidances 1 1.5 2   # classifier-free guidance
    python bench/compare_on_val.py sdd --time-weights 0 1.5   # per-agent k-means time weight
    python bench/compare_on_val.py nba-cle --kmeans-restarts 1 10   # k-means runs, lowest inertia kept
    python bench/compare_on_val.py ethucy-eth --speed-caps inf 0.62 --stretch 2   # scenes faster than training's
    python bench/compare_on_val.py ethucy-eth --speed-caps inf 0.62 --frame-stride 2
    python bench/compare_on_val.py runs/cv-eth-zara-r0 runs/cv-eth-zara-r1 --held-out \
        --scenes 300 --scene-seed 380 --steps 10   # runs trained with data.hold_out=zara

``--stretch A`` scales every validation scene about its centre by A (past and future; metrics in
stretched units) and ``--frame-stride S`` (ETH/UCY) cuts validation windows from every S-th frame
(a step spans S annotation steps): two validations of scenes faster than the training split's,
where a speed cap (``LRVQ.speed_cap``) can be chosen without the test split. ``--held-out``
scores runs trained with ``data.hold_out=<location>`` (ETH/UCY) on that location's whole
recordings: leave-one-location-out cross-validation inside the training data. ``--scene-seed``
draws the ``--scenes`` scenes at random instead of taking the first ones.

The dataset and the validation split's carving (``data.val_by``) are the models' own: models
trained on different fit splits cannot share a validation split and are refused together.
Without ``--temperatures`` (``--guidances``, ``--time-weights``, ``--kmeans-restarts``, ``--speed-caps``) each model
samples at its own temperature (guidance, k-means time weight, k-means restarts, speed cap): a shipped model at the one
chosen on validation, ``src/lrvq/weights/sample_steps.json``; a run file at 1 (1, 0, 1); every row records them.
Guidance applies to priors trained with ``prior.context_dropout > 0`` (``LRVQ.guidance``). Rows of one model, temperature and number of steps share one draw
of guesses when they share ``--seed`` (the reduction has its own stream), so they differ only in the reduction.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import torch  # noqa: E402

import lrvq  # noqa: E402
from lrvq.data import SceneSet  # noqa: E402
from lrvq.data.augment import stretch_scenes  # noqa: E402
from lrvq.data.paths import DataError  # noqa: E402


def validation_of(models: dict, dataset: str | None, val_by: str | None) -> dict:
    """How to carve the validation split every model can be scored on: each model's own (dataset,
    val_by, val_fraction, split_seed), which must agree between models and with what was asked (a
    model trained on "ethucy:hotel", on a fit split carved by scenes or with another split seed would
    otherwise be scored on scenes it trained on). -> keyword arguments of ``lrvq.load_dataset``."""
    def own(m) -> tuple:
        data = m.meta["config"]["data"]
        return (m.dataset, data.get("val_by", "scene"), data.get("val_fraction", 0.1), data.get("split_seed", 0),
                data.get("hold_out", ""))

    splits = {name: own(m) for name, m in models.items()}
    if len(set(splits.values())) > 1:
        raise ValueError("the models were trained on different fit splits, so no validation split is held out "
                         "from all of them: " + ", ".join(f"{n}: {d} (val_by={v}, val_fraction={f}, split_seed={s}"
                                                         + (f", hold_out={h})" if h else ")")
                                                         for n, (d, v, f, s, h) in splits.items()))
    (own_dataset, own_val_by, val_fraction, split_seed, hold_out), = set(splits.values())
    if dataset is not None and dataset != own_dataset:
        raise ValueError(f"--dataset {dataset}: the models were trained on {own_dataset}")
    if val_by is not None and val_by != own_val_by:
        raise ValueError(f"--val-by {val_by}: the models' validation split is carved with val_by={own_val_by}; "
                         f"another carving would score them on scenes they trained on")
    return {"dataset": own_dataset, "val_by": own_val_by, "val_fraction": val_fraction, "split_seed": split_seed,
            **({"hold_out": hold_out} if hold_out else {})}


def pick_scenes(scenes: SceneSet, n: int, seed: int | None) -> SceneSet:
    """The first ``n`` scenes, or with ``seed`` ``n`` drawn at random (all when there are fewer)."""
    if n >= len(scenes):
        return scenes
    if seed is None:
        return scenes.subset(range(n))
    return scenes.subset(sorted(torch.randperm(len(scenes), generator=torch.Generator().manual_seed(seed))[:n].tolist()))


def temperatures(model: lrvq.Forecaster, requested: list[float] | None) -> list[float]:
    """The temperatures to score a model at: those asked for, else the one it loads with."""
    return list(requested) if requested else [model.model.sample_temperature]


def guidances(model: lrvq.Forecaster, requested: list[float] | None) -> list[float]:
    """The classifier-free guidance scales to score a model at: those asked for, else its own."""
    return list(requested) if requested else [model.model.guidance]


def time_weights(model: lrvq.Forecaster, requested: list[float] | None) -> list[float]:
    """The k-means time weights to score a model at: those asked for, else the one it loads with."""
    return list(requested) if requested else [model.model.kmeans_time_weight]


def kmeans_restarts(model: lrvq.Forecaster, requested: list[int] | None) -> list[int]:
    """The numbers of per-agent k-means runs to score a model at: those asked for, else its own."""
    return list(requested) if requested else [model.model.kmeans_restarts]


def speed_caps(model: lrvq.Forecaster, requested: list[float] | None) -> list[float | None]:
    """The speed caps to score a model at (None: no cap): those asked for (inf: none), else its own."""
    if not requested:
        return [model.model.speed_cap]
    return [c if math.isfinite(c) else None for c in requested]


def stretched(scenes: SceneSet, factor: float) -> SceneSet:
    """Every scene scaled about its centre by ``factor``, past and future (positions, so speeds)."""
    if factor == 1.0:
        return scenes
    return SceneSet(stretch_scenes(scenes.scenes, factor), scenes.split)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="+", help="shipped names, .safetensors files or run folders")
    ap.add_argument("--dataset", default=None,
                    help="default: the models' own (they must share one); another is refused")
    ap.add_argument("--scenes", type=int, default=200, help="first N validation scenes (see --scene-seed)")
    ap.add_argument("--scene-seed", type=int, default=None,
                    help="draw the --scenes N scenes at random with this seed instead of taking the first N")
    ap.add_argument("--held-out", action="store_true",
                    help="score models trained with data.hold_out=<location> (ETH/UCY) on that location's "
                         "whole recordings instead of their validation split: leave-one-location-out "
                         "cross-validation inside the training data (the dataset's test/ is never read)")
    ap.add_argument("--steps", type=int, nargs="+", default=[10, 20])
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--select", default="kmeans")
    ap.add_argument("--val-by", default=None, choices=("scene", "video"),
                    help="validation carved by whole scenes or whole videos / games (default: the "
                         "models' own; a model trained on another fit split is refused, as its "
                         "validation scenes would include its training scenes)")
    ap.add_argument("--temperatures", type=float, nargs="+", default=None,
                    help="sampling temperatures of the prior's x0 logits (LRVQ.sample_temperature; 1: the paper's; "
                         "default: each model's own, i.e. a shipped model's validated one, else 1)")
    ap.add_argument("--guidances", type=float, nargs="+", default=None,
                    help="classifier-free guidance scales g (LRVQ.guidance; 1: the plain prior; needs a prior trained "
                         "with prior.context_dropout > 0; default: each model's own, a shipped model's validated one, else 1)")
    ap.add_argument("--time-weights", type=float, nargs="+", default=None,
                    help="per-agent k-means time weights W (step t of T weighted by (t/T)**W; 0: the paper's "
                         "k-means; default: each model's own, i.e. a shipped model's validated one, else 0)")
    ap.add_argument("--kmeans-restarts", type=int, nargs="+", default=None,
                    help="per-agent k-means runs, of which the lowest-inertia one is kept (1: one run; default: "
                         "each model's own, i.e. a shipped model's validated one, else 1)")
    ap.add_argument("--speed-caps", type=float, nargs="+", default=None,
                    help="speed caps (data units per step; inf: none): a scene whose agents' mean observed step is "
                         "longer is forecast shrunk to it (LRVQ.speed_cap; default: each model's own, else none)")
    ap.add_argument("--stretch", type=float, default=1.0,
                    help="scale every validation scene about its centre by this (past and future; default 1)")
    ap.add_argument("--frame-stride", type=int, default=1,
                    help="ETH/UCY: validation windows from every S-th annotated frame (default 1)")
    ap.add_argument("--seed", type=int, default=0, help="sampling seed")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None, help="JSON with every row")
    args = ap.parse_args()
    if any(t <= 0 for t in args.temperatures or ()):
        ap.error("--temperatures must be positive")
    if any(not (math.isfinite(g) and g >= 0) for g in args.guidances or ()):
        ap.error("--guidances must be numbers >= 0")
    if any(not w >= 0 for w in args.time_weights or ()):
        ap.error("--time-weights must be >= 0")
    if any(r < 1 for r in args.kmeans_restarts or ()):
        ap.error("--kmeans-restarts must be >= 1")
    if any(not c > 0 for c in args.speed_caps or ()):
        ap.error("--speed-caps must be positive (inf: none)")
    if not (math.isfinite(args.stretch) and args.stretch > 0):
        ap.error("--stretch must be a positive number")
    if args.frame_stride < 1:
        ap.error("--frame-stride must be >= 1")
    torch.set_num_threads(args.threads)
    models = {name: lrvq.load(name) for name in args.models}
    if any(g != 1 for g in args.guidances or ()) and not all(m.model.denoiser.has_null_context for m in models.values()):
        ap.error("--guidances other than 1 need priors trained with prior.context_dropout > 0")
    try:
        split = validation_of(models, args.dataset, args.val_by)
    except ValueError as e:
        ap.error(str(e))
    args.dataset, args.val_by = split["dataset"], split["val_by"]
    if args.held_out and "hold_out" not in split:
        ap.error("--held-out: the models were not trained with data.hold_out, so they hold out no location")
    options = {"frame_stride": args.frame_stride} if args.frame_stride != 1 else {}
    scored = "held-out" if args.held_out else "val"
    try:  # a hold_out dataset's "test" split is the held-out location of its training data
        val = lrvq.load_dataset(split.pop("dataset"), "test" if args.held_out else "val", **split, **options)
    except DataError as e:
        ap.error(str(e))
    val = stretched(pick_scenes(val, args.scenes, args.scene_seed), args.stretch)
    rows = []
    for name, model in models.items():
        for temperature, guidance, weight, restarts, cap, steps in itertools.product(
                temperatures(model, args.temperatures), guidances(model, args.guidances),
                time_weights(model, args.time_weights),
                kmeans_restarts(model, args.kmeans_restarts), speed_caps(model, args.speed_caps), args.steps):
            model.model.sample_temperature, model.model.kmeans_time_weight = temperature, weight
            model.model.kmeans_restarts, model.model.speed_cap = restarts, cap
            model.model.guidance = guidance
            t = time.time()
            r = lrvq.evaluate(model, val, samples=args.samples, select=args.select, steps=steps, seed=args.seed)
            label = (f"{steps} steps" + (f", T = {temperature}" if temperature != 1.0 else "")
                     + (f", guidance {guidance}" if guidance != 1.0 else "")
                     + (f", time weight {weight}" if weight else "")
                     + (f", {restarts} k-means runs" if restarts != 1 else "")
                     + (f", speed cap {cap}" if cap is not None else ""))
            print(f"{name} ({label}, {time.time() - t:.0f} s)\n{r.table()}", flush=True)
            rows.append({"model": name, "steps": steps, "temperature": temperature, "guidance": guidance, "time_weight": weight,
                         "kmeans_restarts": restarts, "speed_cap": cap,
                         "seconds": round(time.time() - t, 1), "results": r.to_dict()})
    if args.out:
        args.out.write_text(json.dumps({"dataset": args.dataset, "split": scored, "val_by": args.val_by,
                                        "hold_out": split.get("hold_out", ""), "scenes": len(val), "scene_seed": args.scene_seed,
                                        "stretch": args.stretch, "frame_stride": args.frame_stride,
                                        "samples": args.samples, "select": args.select, "seed": args.seed, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
