"""Stage 3: train the learned N -> K reducer on a trained forecaster (both of its networks frozen).

The reducer's training data are guesses drawn from the forecaster itself: N per agent, for the
training scenes (at most ``reducer.max_fit_agents`` agents, whole scenes chosen with a seeded
permutation) and for the validation scenes, each scene from its own seeded generator exactly as
``lrvq evaluate`` draws them. They are drawn once and kept in the run folder
(``guesses/<split>/``, one file per chunk of scenes, so an interrupted draw resumes at its last
chunk), then every epoch reduces random subsets of N' in ``[reducer.min_samples, reducer.samples]``
of them with the current reducer, so one network serves any N.

Model selection uses the validation split: ``score`` = minADE + minFDE (per agent, best of K, at
the full horizon) of the learned reduction on the cached validation guesses, with the per-agent
k-means of the same guesses (the paper's reduction) and the best of all N (an oracle) beside it.
The best checkpoint is a whole forecaster with its reducer (stage ``reducer``): ``lrvq.load`` and
``--select learned`` / ``learned-scene`` use it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from tqdm.auto import tqdm

from lrvq import checks
from lrvq.checkpoints import file_sha256, info_from_dict
from lrvq.config import Config
from lrvq.data.batch import SceneBatch, SceneSet
from lrvq.files import atomic_write, portable_path
from lrvq.metrics import agent_errors
from lrvq.models.blocks import AgentLayout
from lrvq.models.lrvq import LRVQ
from lrvq.models.reducer import coverage_loss, scene_coverage_loss
from lrvq.rng import SceneRNG
from lrvq.training.loop import LoopSettings, seed_everything

GUESS_CHUNK_SCENES = 256  # scenes per guess file (an interrupted draw loses at most one chunk)


def draw_guesses(model: LRVQ, scenes: SceneSet, samples: int, steps: int | None, seed: int,
                 batch_scenes: int = 32, desc: str = "guesses") -> torch.Tensor:
    """``samples`` guesses of every real agent of ``scenes``, packed ``(agents, N, T, 2)`` in
    row-major order (scene by scene, agent by agent). Scene ``s`` draws from the generator
    seeded by ``(seed, scene_id)``, as ``lrvq evaluate --seed`` does, so these are the guesses
    that evaluation reduces."""
    out = []
    with tqdm(total=scenes.num_agents, desc=desc, unit="agent", leave=False) as bar:
        for batch in scenes.batches(batch_scenes):
            gen = SceneRNG.from_keys(seed, batch.scene_ids.tolist())
            g = model.forecast_modes(batch.past, batch.agent_mask, samples, samples, ("none",), steps, gen)["none"]
            out.append(g[batch.agent_mask])
            bar.update(batch.num_agents)
    T = model.vqvae.future_len
    return torch.cat(out) if out else torch.zeros(0, samples, T, 2)


class GuessBank:
    """Cached guesses of one split, looked up by scene id for any batch of its scenes."""

    def __init__(self, scenes: SceneSet, guesses: torch.Tensor):
        counts = scenes.scenes.agent_mask.sum(1)
        if int(counts.sum()) != guesses.shape[0]:
            raise ValueError(f"{guesses.shape[0]} cached agents for {int(counts.sum())} agents of the split")
        self.scenes, self.guesses = scenes, guesses
        self.start = torch.cumsum(counts, 0) - counts
        self.row_of = {int(s): i for i, s in enumerate(scenes.scenes.scene_ids.tolist())}

    def for_batch(self, batch: SceneBatch) -> torch.Tensor:
        """``(B, A, N, T, 2)`` guesses of ``batch``'s scenes (zeros at padding)."""
        rows = torch.tensor([self.row_of[int(s)] for s in batch.scene_ids.tolist()], dtype=torch.long)
        mask = batch.agent_mask.cpu()
        slot = torch.arange(mask.shape[1])
        index = (self.start[rows][:, None] + slot[None]).clamp_max(self.guesses.shape[0] - 1)  # (B, A)
        g = self.guesses[index]  # (B, A, N, T, 2)
        return torch.where(mask[..., None, None, None], g, torch.zeros((), dtype=g.dtype)).to(batch.past.device)


def cached_guesses(folder: Path, model: LRVQ, scenes: SceneSet, samples: int, steps: int | None, seed: int,
                   key: dict[str, Any], desc: str) -> torch.Tensor:
    """:func:`draw_guesses` chunk by chunk into ``folder``, reusing every chunk drawn before with
    the same ``key`` (the sampling networks' weights, sampler settings, seed, scenes); a changed
    key redraws."""
    folder.mkdir(parents=True, exist_ok=True)
    key = {**key, "samples": samples, "seed": seed, "scene_ids": scenes.scenes.scene_ids.tolist()}
    key_file = folder / "key.json"
    if key_file.exists() and _read_key(key_file) != key:
        for old in folder.glob("*.safetensors"):
            old.unlink()
    atomic_write(key_file, lambda tmp: Path(tmp).write_text(json.dumps(key)))
    parts = []
    starts = range(0, len(scenes), GUESS_CHUNK_SCENES)
    T = model.vqvae.future_len
    for i, start in enumerate(starts):
        path = folder / f"{start:07d}.safetensors"
        chunk = scenes._take(np.arange(start, min(start + GUESS_CHUNK_SCENES, len(scenes))))
        g = _cached_chunk(path, (chunk.num_agents, samples, T, 2)) if path.exists() else None
        if g is None:
            g = draw_guesses(model, chunk, samples, steps, seed, desc=f"{desc} {i + 1}/{len(starts)}")
            atomic_write(path, lambda tmp, g=g: save_file({"guesses": g.contiguous()}, tmp))
        parts.append(g)
    return torch.cat(parts)


def _read_key(key_file: Path) -> Any:
    """A cache folder's key.json, or None (with a one-line notice) when it cannot be read: the
    cache is then drawn again."""
    try:
        return json.loads(key_file.read_text())
    except (OSError, ValueError) as e:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        checks.warn(f"guess cache key {key_file} cannot be read ({e}); its guesses are drawn again")
        return None


def _cached_chunk(path: Path, shape: tuple) -> torch.Tensor | None:
    """The guesses of one cached chunk, checked against what it must hold (its shape, finite
    values); None, with a one-line notice naming the file, when it is damaged: it is drawn again."""
    try:
        g = load_file(str(path))["guesses"].clone()  # own memory, not a map of a file that may change
        problem = (None if tuple(g.shape) == shape and torch.isfinite(g).all()
                   else f"shape {tuple(g.shape)} for {shape}" if tuple(g.shape) != shape else "non-finite values")
    except Exception as e:  # noqa: BLE001 (safetensors raises its own error types: a truncated file, ...)
        problem = f"{type(e).__name__}: {e}"
    if problem is None:
        return g
    checks.warn(f"guess cache chunk {path} is damaged ({problem}); drawing it again")
    return None


def first_agents(scenes: SceneSet, max_agents: int, seed: int) -> SceneSet:
    """Whole scenes in a seeded random order until ``max_agents`` agents (all of them if fewer),
    kept in their split order."""
    counts = scenes.scenes.agent_mask.sum(1).numpy()
    if counts.sum() <= max_agents:
        return scenes
    order = np.random.default_rng(seed).permutation(len(scenes))
    keep = order[: max(1, int(np.searchsorted(np.cumsum(counts[order]), max_agents, side="right")))]
    return scenes.subset(np.sort(keep))


def best_of(pred: torch.Tensor, truth: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-agent minADE and minFDE sums over the real agents (full horizon): ``pred (B, A, K, T, 2)``."""
    e = agent_errors(pred, truth, mask, truth.shape[2], coherent=False)
    return e["ade"].sum(), e["fde"].sum()


def joint_of(pred: torch.Tensor, truth: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Scene-level minADE and minFDE sums over the real agents (see lrvq.metrics, joint_*)."""
    e = agent_errors(pred, truth, mask, truth.shape[2], coherent=True)
    return e["joint_ade"].sum(), e["joint_fde"].sum()


class ReducerStage:
    name = "reducer"
    select_key = "score"

    def __init__(self, cfg: Config, forecaster: str | Path):
        """``cfg``: its ``reducer`` section and ``train.seed`` / ``threads`` / ``device`` are used;
        data, model and prior settings come from the forecaster's own checkpoint."""
        import os

        from lrvq.api import load

        if int(os.environ.get("WORLD_SIZE", "1")) > 1:  # its loss calls the forecaster's methods, not DDP's forward
            raise ValueError("lrvq train reducer runs in one process (minutes on a CPU): start it without torchrun")
        seed_everything(cfg.train.seed)
        fc = load(forecaster)  # a shipped model samples with its validated settings
        self.forecaster_path = str(forecaster)
        from lrvq.checkpoints import resolve_checkpoint

        resolved = resolve_checkpoint(str(forecaster))
        self.forecaster_sha256 = file_sha256(resolved)
        base = fc.meta
        own = Config.from_dict(base["config"])
        own.reducer, own.train.seed, own.train.threads, own.train.device = (
            cfg.reducer, cfg.train.seed, cfg.train.threads, cfg.train.device)
        # where to read the data this time (--data-dir): not recorded, so a file names no folder of this machine
        self.data_dir = cfg.data.data_dir or own.data.data_dir
        self.cfg, self.base_meta = own, base
        self.info = info_from_dict(base["info"])
        self.model = fc.model
        for p in self.model.parameters():
            p.requires_grad_(False)
        self.model.attach_reducer(cfg.reducer)
        if cfg.reducer.sample_steps:  # the guesses' reverse steps, when not the forecaster's default
            if cfg.reducer.sample_steps > self.model.diffusion.steps:
                raise ValueError(f"reducer.sample_steps={cfg.reducer.sample_steps} is above the prior's "
                                 f"{self.model.diffusion.steps} diffusion steps")
            self.model.sample_steps = cfg.reducer.sample_steps
        self.sampling = {"steps": self.model.sample_steps, "temperature": self.model.sample_temperature,
                         "guidance": self.model.guidance, "speed_cap": self.model.speed_cap,
                         "kmeans_time_weight": self.model.kmeans_time_weight,
                         "kmeans_restarts": self.model.kmeans_restarts}
        from lrvq.data import dataset_files

        self.input_files = [Path(resolved), *dataset_files(own.data.dataset, self.data_dir)]
        self.fit_bank: GuessBank | None = None
        self.val_bank: GuessBank | None = None
        self.shift: dict[str, float] = {}

    def inputs(self) -> list[Path]:
        """The files this run reads (the forecaster, its dataset's CSV): the loop refuses a run
        folder whose files would replace one of them."""
        return list(self.input_files)

    def datasets(self) -> tuple[SceneSet, SceneSet]:
        """The forecaster's own fit and validation splits (its data settings)."""
        from lrvq.data import load_dataset

        d = self.cfg.data
        kw = dict(data_dir=self.data_dir, val_fraction=d.val_fraction, split_seed=d.split_seed, val_by=d.val_by,
                  **d.reader_options())
        return load_dataset(d.dataset, "fit", **kw), load_dataset(d.dataset, "val", **kw)

    def prepare(self, fit: SceneSet, val: SceneSet, out_dir: str | Path) -> tuple[SceneSet, SceneSet]:
        """Pick the scenes, draw (or reuse) their guesses in ``out_dir/guesses``; returns the
        fit and validation scenes the reducer trains and is selected on."""
        r, seed = self.cfg.reducer, self.cfg.train.seed
        fit = first_agents(fit, r.max_fit_agents, seed)
        val = first_agents(val, r.max_val_agents, seed + 1)
        # the guesses depend on the sampling networks and settings only, not on any reducer the file holds
        from lrvq.evaluation.resume import weights_digest

        key = {"sampler_weights": f"{weights_digest(self.model.vqvae)}/{weights_digest(self.model.denoiser)}",
               **self.sampling}
        folder = Path(out_dir) / "guesses"
        torch.set_num_threads(self.cfg.train.threads)
        model = self.model
        fit_temp = r.fit_temperature or model.sample_temperature
        own_temp = model.sample_temperature
        model.sample_temperature = fit_temp
        try:
            g_fit = cached_guesses(folder / "fit", model, fit, r.samples, None, seed,
                                   {**key, "temperature": fit_temp}, "training guesses")
        finally:
            model.sample_temperature = own_temp
        g_val = cached_guesses(folder / "val", model, val, r.samples, None, seed + 1, key, "validation guesses")
        self.fit_bank, self.val_bank = GuessBank(fit, g_fit), GuessBank(val, g_val)
        # the prior fits its training scenes better than unseen ones: how much (best of N)
        self.shift = {f"{split}_best_of_n_{m}": v for split, bank in (("fit", self.fit_bank), ("val", self.val_bank))
                      for m, v in zip(("ade", "fde"), self.oracle(bank))}
        print("reducer: best of {} guesses, fit {:.4g}/{:.4g}, val {:.4g}/{:.4g} {} (ADE/FDE)".format(
            r.samples, self.shift["fit_best_of_n_ade"], self.shift["fit_best_of_n_fde"],
            self.shift["val_best_of_n_ade"], self.shift["val_best_of_n_fde"], self.info.unit))
        return fit, val

    @staticmethod
    def oracle(bank: GuessBank) -> tuple[float, float]:
        ade = fde = 0.0
        for batch in bank.scenes.batches(128):
            a, f = best_of(bank.for_batch(batch), batch.future, batch.agent_mask)
            ade, fde = ade + float(a), fde + float(f)
        n = max(bank.scenes.num_agents, 1)
        return ade / n, fde / n

    def settings(self) -> LoopSettings:
        t, r = self.cfg.train, self.cfg.reducer
        return LoopSettings(epochs=r.epochs, batch_size=r.batch_size, lr=r.lr, weight_decay=r.weight_decay,
                            betas=(0.9, 0.999), rotation_deg=0.0, scale_range=(1.0, 1.0), val_every=r.val_every,
                            seed=t.seed, threads=t.threads, device=t.device, grad_clip=t.grad_clip,
                            schedule="cosine", warmup=0.05, min_lr=0.01)

    def _subset(self, guesses: torch.Tensor) -> torch.Tensor:
        """A random N' of the N guesses (the same N' for the whole batch), drawn from torch's
        global generator, whose state the loop saves and restores: a resumed run is exact."""
        r = self.cfg.reducer
        n = int(torch.randint(r.min_samples, r.samples + 1, (1,)))
        return guesses[:, :, torch.randperm(guesses.shape[2])[:n]]

    def train_loss(self, model: LRVQ, batch: SceneBatch, progress: float):
        if self.fit_bank is None:
            raise RuntimeError("ReducerStage.prepare(fit, val, out_dir) draws the guesses before training")
        r = self.cfg.reducer
        g = self._subset(self.fit_bank.for_batch(batch))
        mask, layout = batch.agent_mask, AgentLayout(batch.agent_mask)
        with torch.no_grad():
            ctx = model.reducer_context(batch.past, mask)
        kgen = torch.Generator().manual_seed(int(torch.randint(0, 2**62, (1,))))
        pred = model.reduce_learned(g, batch.past, mask, r.k, False, kgen, ctx)
        loss, _ = coverage_loss(layout.pack(pred), layout.pack(batch.future), relax=r.relax, fde_weight=r.fde_weight)
        logs = {"loss": loss.item()}
        if model.reducer_scene and r.scene_weight > 0:
            joint = model.reduce_learned(g, batch.past, mask, r.k, True, kgen, ctx)
            scene_loss = scene_coverage_loss(joint, batch.future, mask, relax=r.relax, fde_weight=r.fde_weight)
            logs["scene_loss"] = scene_loss.item()
            loss = loss + r.scene_weight * scene_loss
            logs["loss"] = loss.item()
        return loss, logs

    @torch.no_grad()
    def validate(self, model: LRVQ, val_set: SceneSet, progress: float) -> dict[str, float]:
        """Learned against k-means on the cached validation guesses (both reduced with the same
        seeded k-means, so the numbers compare across epochs)."""
        from lrvq.sampling import select as reduce_samples

        r, bank = self.cfg.reducer, self.val_bank
        sums = {k: 0.0 for k in ("ade", "fde", "kmeans_ade", "kmeans_fde", "joint_ade", "joint_fde",
                                 "kmeans_scene_joint_ade", "kmeans_scene_joint_fde")}
        for i, batch in enumerate(bank.scenes.batches(64)):
            g, mask, truth = bank.for_batch(batch), batch.agent_mask, batch.future
            gen = lambda: torch.Generator().manual_seed(1_000_003 * i + 7)  # noqa: E731
            pred = model.reduce_learned(g, batch.past, mask, r.k, False, gen())
            for name, p in (("", pred), ("kmeans_", reduce_samples(
                    g, r.k, "kmeans", gen(), time_weight=model.kmeans_time_weight, restarts=model.kmeans_restarts))):
                a, f = best_of(p, truth, mask)
                sums[name + "ade"] += float(a)
                sums[name + "fde"] += float(f)
            if model.reducer_scene:
                for name, p in (("", model.reduce_learned(g, batch.past, mask, r.k, True, gen())),
                                ("kmeans_scene_", reduce_samples(g, r.k, "kmeans-scene", gen(), agent_mask=mask))):
                    a, f = joint_of(p, truth, mask)
                    sums[name + "joint_ade"] += float(a)
                    sums[name + "joint_fde"] += float(f)
        n = max(bank.scenes.num_agents, 1)
        out = {k: v / n for k, v in sums.items() if model.reducer_scene or "joint" not in k}
        out["score"] = out["ade"] + out["fde"]
        return out

    def meta(self) -> dict[str, Any]:
        keep = ("lambda_xi", "vqvae", "vqvae_init", "vqvae_init_sha256", "init", "init_sha256")
        meta = {k: self.base_meta[k] for k in keep if k in self.base_meta}
        meta.update({"stage": self.name, "config": self.cfg.to_dict(), "info": self.base_meta["info"],
                     "forecaster": portable_path(self.forecaster_path), "forecaster_sha256": self.forecaster_sha256,
                     "sampling": {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                                  for k, v in self.sampling.items()},
                     "guess_shift": self.shift})
        return meta
