"""One training loop for every stage: seeds, batching, checkpoints, resume, DDP, logs.

A *stage* (``VQVAEStage`` for stage 1, ``PriorStage`` for stage 2, ``ReducerStage`` for the
learned reducer) says what is trained and
how it is scored; this loop does the rest:

- batches of scenes with similar agent counts (``bucketed_order``), randomly rotated;
- AdamW with a multi-step learning-rate decay set from the epoch (so resume is exact);
- validation every ``val_every`` epochs on a split carved from training data; the best
  checkpoint (lowest ``stage.select_key``) is kept as ``best.safetensors``;
- ``last.safetensors`` after every epoch with optimizer and RNG state, for ``--resume``;
- metrics appended to ``log.jsonl`` (and TensorBoard when it is installed), a tqdm bar;
- data-parallel under ``torchrun`` (gloo on CPU, nccl on GPU), rank 0 alone logs and saves.
"""

from __future__ import annotations

import math
import os
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torch.utils.data import DistributedSampler
from tqdm.auto import tqdm

from lrvq import checks
from lrvq.config import check_device
from lrvq.data.augment import bucketed_order, rotate_scenes, scale_scenes
from lrvq.data.batch import SceneBatch, SceneSet
from lrvq.files import check_run_folder, finite_json, lock_run_folder
from lrvq.training.checkpoint import (
    load_model_weights,
    load_optimizer_state,
    read_checkpoint,
    save_checkpoint,
    set_rng_state,
)


@dataclass
class LoopSettings:
    """The knobs of the loop itself (both stages fill it from their config section)."""

    epochs: int
    batch_size: int
    lr: float
    betas: tuple[float, float] = (0.5, 0.9)
    weight_decay: float = 0.01
    lr_milestones: tuple[float, ...] = (0.5, 0.75, 0.9)
    lr_gamma: float = 0.6
    rotation_deg: float = 0.0
    scale_range: tuple[float, float] = (1.0, 1.0)
    val_every: int = 5
    seed: int = 0
    threads: int = 2
    device: str = "cpu"
    grad_clip: float = 1.0
    schedule: str = "multistep"  # multistep | cosine
    warmup: float = 0.0  # fraction of steps with linear warm-up (cosine)
    min_lr: float = 0.01  # cosine floor, as a fraction of lr
    ema: float = 0.0  # EMA decay of the weights for validation and best checkpoint (0: off)
    ema_warmup: bool = False  # decay min(ema, (1 + n) / (10 + n)) after n updates (short runs)


def ema_update_fn(decay: float, warmup: bool = False):
    """The ``multi_avg_fn`` of torch's ``AveragedModel``: an EMA with ``decay``, or with the
    warm-up decay ``min(decay, (1 + n) / (10 + n))`` after ``n`` updates. Without warm-up the
    average forgets its first weights with a time constant of 1 / (1 - decay) steps, so a run
    shorter than a few of those validates and saves weights still close to initialisation; the
    warm-up (TensorFlow's ``num_updates`` form) averages only over recent weights early on."""
    if not warmup:
        return get_ema_multi_avg_fn(decay)

    @torch.no_grad()
    def update(ema_params: list[torch.Tensor], params: list[torch.Tensor], num_averaged) -> None:
        n = int(num_averaged)
        d = min(decay, (1 + n) / (10 + n))
        if torch.is_floating_point(ema_params[0]) or torch.is_complex(ema_params[0]):
            torch._foreach_lerp_(ema_params, params, 1 - d)
        else:  # integer buffers, as torch's own EMA function does
            for e, q in zip(ema_params, params):
                e.copy_(e * d + q * (1 - d))

    return update


class Stage(Protocol):
    name: str
    select_key: str  # validation metric to minimise for model selection
    model: torch.nn.Module

    def train_loss(self, model: torch.nn.Module, batch: SceneBatch, progress: float) -> tuple[torch.Tensor, dict[str, float]]: ...

    def validate(self, model: torch.nn.Module, val_set: SceneSet, progress: float) -> dict[str, float]: ...

    def meta(self) -> dict[str, Any]: ...


def lr_at(settings: LoopSettings, epoch: int, step: int = 0, total_steps: int = 1) -> float:
    """Learning rate at a step: multistep decays per epoch at ``lr_milestones``; cosine decays
    per optimiser step after a linear warm-up. Both are functions of the position alone, so a
    resumed run follows the same schedule."""
    if settings.schedule == "cosine":
        warm = settings.warmup * total_steps
        if step < warm:
            return settings.lr * (step + 1) / warm
        p = min(1.0, (step - warm) / max(total_steps - warm, 1))
        floor = settings.min_lr
        return settings.lr * (floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * p)))
    passed = sum(epoch >= math.ceil(m * settings.epochs) for m in settings.lr_milestones)
    return settings.lr * settings.lr_gamma**passed


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class Distributed:
    """Rank/world facts; a no-op when not launched by torchrun."""

    def __init__(self, device: str):
        self.enabled = int(os.environ.get("WORLD_SIZE", "1")) > 1
        if self.enabled and not dist.is_initialized():
            backend = "nccl" if device.startswith("cuda") else "gloo"
            dist.init_process_group(backend)
        self.rank = dist.get_rank() if self.enabled else 0
        self.world = dist.get_world_size() if self.enabled else 1
        local = int(os.environ.get("LOCAL_RANK", "0"))
        self.device = torch.device(f"cuda:{local}" if device.startswith("cuda") and self.enabled else device)
        if self.device.type == "cuda":
            torch.cuda.set_device(self.device)

    @property
    def main(self) -> bool:
        return self.rank == 0

    def barrier(self) -> None:
        if self.enabled:
            dist.barrier()


# Settings a resumed run may change: how long and where it runs, and how it is evaluated.
# Everything else (model, data, optimiser, seeds) must match the run being continued.
SAFE_TO_CHANGE = frozenset({
    "train.epochs", "prior.epochs", "train.val_every", "prior.val_every", "train.threads", "train.device",
    "train.out_dir", "data.data_dir", "prior.samples", "prior.k", "prior.select", "prior.sample_steps",
    "reducer.epochs", "reducer.val_every",
})
# Of those, where and how fast it runs: free to change. The others (epochs, validation interval,
# evaluation settings) change what the run does, so a resume with another value needs force=True
# (``--force``): a changed override is never taken silently.
RUNTIME = frozenset({"train.threads", "train.device", "train.out_dir", "data.data_dir"})
# The config sections that decide what a stage trains (stage 1 ignores the prior section).
STAGE_SECTIONS = {"vqvae": ("data", "model", "train"), "prior": ("data", "model", "train", "prior"),
                  "reducer": ("data", "model", "prior", "reducer")}


def config_changes(saved_meta: dict[str, Any], stage: Stage, allowed: frozenset = SAFE_TO_CHANGE) -> list[str]:
    """``key: old -> new`` for every setting outside ``allowed`` that differs from the run being
    continued (with ``allowed=RUNTIME``, the :data:`SAFE_TO_CHANGE` ones count too)."""
    from lrvq.config import Config

    old = Config.from_dict(saved_meta.get("config", {})).to_dict()  # fields added since: defaults
    new_meta = stage.meta()
    new = new_meta["config"]
    changes = []
    for section in STAGE_SECTIONS.get(stage.name, tuple(new)):
        for key, value in new.get(section, {}).items():
            dotted = f"{section}.{key}"
            before = old.get(section, {}).get(key)
            if dotted not in allowed and _plain(before) != _plain(value):
                changes.append(f"{dotted}: {before!r} -> {value!r}")
    if "vqvae" in new_meta and saved_meta.get("vqvae") is not None and not _same_file(saved_meta["vqvae"], new_meta["vqvae"]):
        changes.append(f"--vqvae: {saved_meta['vqvae']} -> {new_meta['vqvae']}")
    old_init, new_init = saved_meta.get("init"), new_meta.get("init")  # a warm start skips stage 1's ramps
    if not _same_file(old_init, new_init):
        changes.append(f"--init: {old_init} -> {new_init}")
    elif None not in (old_sha := saved_meta.get("init_sha256"), new_sha := new_meta.get("init_sha256")) and old_sha != new_sha:
        # the same name, other weights (a shipped model replaced since): its lambda_xi may differ too
        changes.append(f"--init {new_init}: other weights (sha256 {old_sha[:12]} -> {new_sha[:12]})")
    return changes


def _same_file(a: str | None, b: str | None) -> bool:
    """Two recorded paths (or both None) that name the same file."""
    return a == b or (a is not None and b is not None and os.path.realpath(a) == os.path.realpath(b))


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


def data_fingerprint(fit_set: SceneSet, val_set: SceneSet) -> dict[str, Any]:
    """What a run trains and selects on, by content: each split's scene count and a digest of
    its scenes (which scenes, in which order, with which numbers; ``evaluation.resume``'s).
    Recorded in every checkpoint, so a resumed run notices data that changed under its name
    (a ``csv:`` file edited, another split of a shipped set)."""
    from lrvq.evaluation.resume import scenes_digest

    return {name: {"scenes": len(s), "digest": scenes_digest(s.scenes)}
            for name, s in (("fit", fit_set), ("val", val_set))}


def data_changes(saved_meta: dict[str, Any], fingerprint: dict[str, Any] | None) -> list[str]:
    """``split: N scenes (digest) -> M scenes (digest)`` for each split whose data changed; none
    when either side has no fingerprint (a checkpoint written before they were recorded)."""
    saved = saved_meta.get("data_fingerprint")
    if not isinstance(saved, dict) or fingerprint is None:
        return []
    out = []
    for split, now in fingerprint.items():
        old = saved.get(split)
        if isinstance(old, dict) and old.get("digest") != now["digest"]:
            out.append(f"the {split} data: {old.get('scenes')} scenes (digest {str(old.get('digest'))[:12]}) -> "
                       f"{now['scenes']} scenes (digest {now['digest'][:12]})")
    return out


def resume_state(stage: Stage, out_dir: str | Path, fingerprint: dict[str, Any] | None = None,
                 force: bool = False) -> dict[str, Any] | None:
    """The training state of the run in ``out_dir`` (None when there is none), after checking
    that it is the same run: a changed model, data or training setting is an error naming the
    keys (only :data:`SAFE_TO_CHANGE` may differ), and so is data whose content changed
    (``fingerprint``: :func:`data_fingerprint` of the splits now), so a resumed or "finished"
    run never mixes two configs or compares the scores of two datasets. A changed
    :data:`SAFE_TO_CHANGE` setting (more epochs, say) is an error too unless ``force``; only
    :data:`RUNTIME` ones (threads, device, folders) change freely."""
    last = Path(out_dir) / "last.safetensors"
    if not last.exists():
        return None
    meta = read_checkpoint(last)[1]
    if meta.get("stage") not in (None, stage.name):
        raise ValueError(f"{out_dir} holds a {meta.get('stage')} run, not a {stage.name} run")
    changes = config_changes(meta, stage) + data_changes(meta, fingerprint)
    if changes:
        raise ValueError(
            f"{out_dir} holds a {stage.name} run with another config or data, so it cannot be resumed or "
            f"reused: {'; '.join(changes)}. Only {', '.join(sorted(SAFE_TO_CHANGE))} may change; "
            "choose another output folder for a new run")
    changed = config_changes(meta, stage, RUNTIME)
    if changed and not force:
        raise ValueError(f"{out_dir}: the run is resumed with other settings than it was started with: "
                         f"{'; '.join(changed)}. Pass --force (force=True) to continue it with the new ones, "
                         "or choose another output folder")
    return meta["train_state"]


def train(
    stage: Stage,
    settings: LoopSettings,
    fit_set: SceneSet,
    val_set: SceneSet,
    out_dir: str | Path,
    resume: bool = False,
    progress_bar: bool = True,
    on_epoch_end: Callable[[int], None] | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Train ``stage.model`` and return a summary (best score, epochs, wall time, paths).

    ``on_epoch_end(epoch)`` is called after each epoch's checkpoint is on disk (tests use it
    to simulate a crash at that point). ``force``: a resumed run may continue with changed
    :data:`SAFE_TO_CHANGE` settings (see :func:`resume_state`).
    """
    out_dir = Path(out_dir)
    if len(val_set) == 0:
        raise ValueError("the validation split is empty, so no checkpoint could be selected: use "
                         "data.val_fraction > 0 (or a dataset with a val split)")
    if len(fit_set) == 0:
        raise ValueError("the training split is empty: nothing to train on")
    check_device(settings.device)
    check_run_folder(out_dir, stage.inputs() if hasattr(stage, "inputs") else ())  # never onto a file it reads
    torch.set_num_threads(settings.threads)
    ddp = Distributed(settings.device)
    if not ddp.main:
        return _train(stage, settings, fit_set, val_set, out_dir, resume, progress_bar, on_epoch_end, ddp, force)
    with lock_run_folder(out_dir):  # a second process training into out_dir fails at once
        return _train(stage, settings, fit_set, val_set, out_dir, resume, progress_bar, on_epoch_end, ddp, force)


def _train(stage, settings, fit_set, val_set, out_dir, resume, progress_bar, on_epoch_end, ddp, force=False) -> dict[str, Any]:
    seed_everything(settings.seed)
    model = stage.model.to(ddp.device)
    optimizer = torch.optim.AdamW(
        [p for p in model.parameters() if p.requires_grad],
        lr=settings.lr,
        betas=tuple(settings.betas),
        weight_decay=settings.weight_decay,
    )
    # EMA of the weights (torch's AveragedModel): validated and saved as the best checkpoint
    ema = (AveragedModel(model, multi_avg_fn=ema_update_fn(settings.ema, settings.ema_warmup), use_buffers=True)
           if settings.ema else None)
    last_path, best_path = out_dir / "last.safetensors", out_dir / "best.safetensors"
    start_epoch, best, best_epoch, step = 0, math.inf, -1, 0
    if last_path.exists() and not resume:
        raise FileExistsError(f"{out_dir} already holds a run; pass --resume to continue it or choose another output folder")
    fingerprint = data_fingerprint(fit_set, val_set)
    if resume and last_path.exists():
        resume_state(stage, out_dir, fingerprint, force)  # same config and data, or an error naming what changed
        tensors, meta = read_checkpoint(last_path)
        load_model_weights(model, tensors, last_path)
        load_optimizer_state(optimizer, tensors, meta)
        set_rng_state(tensors, meta["rng"])
        if ema is not None:
            ema.module.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("ema.")})
            # updates so far (re-seeding adds some; runs saved before it was stored: the step)
            n = tensors.get("ema_n_averaged")
            ema.n_averaged.fill_(int(n) if n is not None else int(meta["train_state"]["step"]))
        state = meta["train_state"]
        start_epoch, best, best_epoch, step = state["epoch"], state["best"], state["best_epoch"], state["step"]
        if hasattr(stage, "on_resume"):
            stage.on_resume(meta)  # e.g. stage 1's ramps never step back when train.epochs grew
        if ddp.main:
            print(f"resuming {stage.name} from {last_path} at epoch {start_epoch}")
    # find_unused_parameters: a batch of one-agent scenes skips the social attention
    net = DistributedDataParallel(model, find_unused_parameters=True) if ddp.enabled else model

    counts = fit_set.scenes.agent_mask.sum(1)
    per_rank_batch = max(1, settings.batch_size // ddp.world)
    sampler = DistributedSampler(range(len(fit_set)), ddp.world, ddp.rank, shuffle=True, seed=settings.seed) if ddp.enabled else None
    steps_per_epoch = math.ceil((len(fit_set) // ddp.world if ddp.enabled else len(fit_set)) / per_rank_batch)
    total_steps = max(1, settings.epochs * steps_per_epoch)
    if settings.ema and not settings.ema_warmup and 1 / (1 - settings.ema) > total_steps / 3 and ddp.main and start_epoch == 0:
        checks.warn(f"{stage.name}: the EMA time constant 1 / (1 - {settings.ema}) = {1 / (1 - settings.ema):.0f} "
                      f"steps is more than a third of the run's {total_steps} steps, so the averaged weights "
                      "keep much of their initial values; set ema_warmup: true or a smaller ema")
    writer = _tensorboard(out_dir) if ddp.main else None
    log_path = out_dir / "log.jsonl"
    if ddp.main:
        out_dir.mkdir(parents=True, exist_ok=True)

    bar = tqdm(range(start_epoch, settings.epochs), desc=f"train {stage.name}", disable=not (progress_bar and ddp.main), initial=start_epoch, total=settings.epochs)
    t_start = time.time()
    for epoch in bar:
        lr = lr_at(settings, epoch, step, total_steps)
        gen = torch.Generator().manual_seed(settings.seed * 1_000_003 + epoch)
        if sampler is not None:
            sampler.set_epoch(epoch)
            indices = torch.tensor(list(sampler))
        else:
            indices = torch.arange(len(fit_set))
        net.train()
        sums: dict[str, float] = {}
        n_batches, n_agents, t_epoch, cpu_epoch = 0, 0, time.time(), time.process_time()
        for chunk in bucketed_order(indices, counts, per_rank_batch, gen):
            lr = lr_at(settings, epoch, step, total_steps)
            for g in optimizer.param_groups:
                g["lr"] = lr
            batch = rotate_scenes(fit_set.scenes.select(chunk), settings.rotation_deg, gen)
            batch = scale_scenes(batch, settings.scale_range, gen).to(ddp.device)
            loss, logs = stage.train_loss(net, batch, progress=step / total_steps)
            if not math.isfinite(logs["loss"]):
                raise ValueError(f"{stage.name}: the training loss became {logs['loss']} at epoch {epoch + 1}, step "
                                 f"{step + 1} (lr {lr:.3g}): training diverged; lower the learning rate. "
                                 f"{out_dir} keeps the checkpoints of the epochs before")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if settings.grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), settings.grad_clip)
            optimizer.step()
            if ema is not None:
                ema.update_parameters(model)
            step += 1
            n_batches += 1
            n_agents += batch.num_agents
            for k, v in logs.items():
                sums[k] = sums.get(k, 0.0) + v
        if hasattr(stage, "end_epoch"):
            stage.end_epoch(model)  # e.g. re-seeding of dead codewords (state kept in the weights)
            if ema is not None and getattr(stage, "reseeded", False):
                ema.update_parameters(model)
        seconds = time.time() - t_epoch
        record: dict[str, Any] = {"epoch": epoch + 1, "step": step, "lr": lr, "seconds": round(seconds, 3),
                                  "cpu_seconds": round(time.process_time() - cpu_epoch, 3),
                                  "agents_per_s": round(n_agents * ddp.world / max(seconds, 1e-9), 1)}
        record.update({f"train_{k}": v / max(n_batches, 1) for k, v in sums.items()})
        last_epoch = epoch + 1 == settings.epochs
        if ddp.main and ((epoch + 1) % settings.val_every == 0 or last_epoch):
            scored = ema.module if ema is not None else model
            val = stage.validate(scored, val_set, progress=step / total_steps)
            record.update({f"val_{k}": v for k, v in val.items()})
            if val[stage.select_key] < best:
                best, best_epoch = val[stage.select_key], epoch + 1
                save_checkpoint(best_path, scored, _meta(stage, epoch + 1, step, best, best_epoch, record, fingerprint))
        if ddp.main:
            extra = None if ema is None else {**{f"ema.{k}": v for k, v in ema.module.state_dict().items()},
                                              "ema_n_averaged": ema.n_averaged.detach().clone()}
            save_checkpoint(last_path, model, _meta(stage, epoch + 1, step, best, best_epoch, record, fingerprint),
                            optimizer, extra)
            with open(log_path, "a") as f:
                f.write(finite_json(record, indent=None) + "\n")
            if writer is not None:
                for k, v in record.items():
                    if isinstance(v, (int, float)) and k != "epoch":
                        writer.add_scalar(k, v, epoch + 1)
            shown = {k: f"{v:.4g}" for k, v in record.items() if k in ("train_loss", "train_ade", f"val_{stage.select_key}")}
            bar.set_postfix(shown)
        ddp.barrier()
        if on_epoch_end is not None:
            on_epoch_end(epoch + 1)
    if writer is not None:
        writer.close()
    if ddp.main and not best_path.is_file():
        raise ValueError(f"{stage.name}: no validation score was finite (val {stage.select_key}: {best}), so no "
                         f"best checkpoint was written in {out_dir}; the training diverged or the val split is unusable")
    return {"best": best, "best_epoch": best_epoch, "epochs": settings.epochs, "seconds": time.time() - t_start,
            "best_path": str(best_path), "last_path": str(last_path)}


def _meta(stage: Stage, epoch: int, step: int, best: float, best_epoch: int, record: dict,
          fingerprint: dict[str, Any]) -> dict[str, Any]:
    meta = stage.meta()
    meta["data_fingerprint"] = fingerprint
    meta["train_state"] = {"epoch": epoch, "step": step, "best": best, "best_epoch": best_epoch, "record": record}
    return meta


def _tensorboard(out_dir: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except Exception:  # tensorboard is optional
        return None
    return SummaryWriter(str(out_dir / "tb"))
