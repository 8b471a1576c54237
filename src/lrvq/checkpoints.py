"""Checkpoint files, read and written without unpickling, and the models they hold.

A checkpoint is ONE ``.safetensors`` file: model weights under ``model.*`` (and, for a
resumable training checkpoint, optimizer moments ``optim.*`` and RNG states ``rng.*``, written
by :mod:`lrvq.training.checkpoint`). Its metadata carries a JSON document (under
``META_KEY``) with the stage, the config and the dataset facts, so weights and settings can
never disagree. :func:`write_tensors` is the one writer of the format (training and
``lrvq export`` both use it); :func:`read_checkpoint` the one reader.

This module is what inference needs: :func:`load_forecaster` and :func:`load_vqvae` build the
trained networks from a file without importing anything from :mod:`lrvq.training`.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save as safetensors_bytes

from lrvq import checks, resources
from lrvq.config import Config, ConfigError, check_device
from lrvq.data.batch import DatasetInfo
from lrvq.files import write_bytes_atomic
from lrvq.models.lrvq import LRVQ
from lrvq.models.vqvae import VQVAE

META_KEY = "lrvq"


def write_tensors(path: str | Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any],
                  inputs: tuple = ()) -> None:
    """The checkpoint format itself: safetensors with the metadata as JSON under ``META_KEY``,
    written atomically (used by training and by ``lrvq export``); ``inputs`` may not be
    overwritten (see :func:`lrvq.files.check_output`)."""
    write_bytes_atomic(Path(path), safetensors_bytes(tensors, metadata={META_KEY: json.dumps(meta)}), inputs)


def read_checkpoint(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """All tensors and the metadata of a checkpoint; a missing, foreign or damaged file (NaN or
    infinite weights included) is a clear error."""
    path = Path(path)
    if path.is_dir():
        raise FileNotFoundError(f"checkpoint {path} is a folder without best.safetensors")
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        with safe_open(str(path), framework="pt") as f:
            text = (f.metadata() or {}).get(META_KEY)
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as e:  # safetensors raises its own error types
        raise ValueError(f"{path}: not a readable safetensors checkpoint ({e})") from None
    if text is None:
        raise ValueError(f"{path}: safetensors file without lrvq metadata")
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: its lrvq metadata is not valid JSON ({e})") from None
    except RecursionError:
        raise ValueError(f"{path}: its lrvq metadata is nested too deeply to be a checkpoint's") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: its lrvq metadata is not a JSON object")
    unknown = sorted(k for k in tensors if not (k.startswith(TENSOR_PREFIXES) or k in TENSOR_NAMES))
    if unknown:
        raise ValueError(f"{path}: unknown tensor {unknown[0]!r}{f' and {len(unknown) - 1} more' if len(unknown) > 1 else ''} "
                         f"(a checkpoint holds only {', '.join(p + '*' for p in TENSOR_PREFIXES)}, "
                         f"{', '.join(TENSOR_NAMES)}): not an lrvq checkpoint, or altered")
    check_finite(tensors, path)
    return tensors, _current(meta)


def read_model_checkpoint(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """:func:`read_checkpoint` of a trained model's file (stage 1 or 2), its metadata checked:
    a missing config or malformed dataset facts are one clear ValueError, before anything uses them."""
    tensors, meta = read_checkpoint(path)
    if not isinstance(meta.get("config"), dict):
        raise ValueError(f"{path}: its metadata has no config (a mapping of sections): damaged or not lrvq's")
    info_from_dict(meta.get("info"), path)
    return tensors, meta


# The tensors a checkpoint may hold: weights, optimizer moments, RNG states, EMA weights.
TENSOR_PREFIXES = ("model.", "optim.", "rng.", "ema.")
TENSOR_NAMES = ("ema_n_averaged",)


def _current(meta: dict[str, Any]) -> dict[str, Any]:
    """Metadata as this version reads it. Configs may no longer ask for more reverse steps than
    the diffusion has (``prior.sample_steps <= prior.steps``); a file with more is read with as
    many as it has, which is what sampling used for it."""
    prior = meta.get("config", {}).get("prior") if isinstance(meta.get("config"), dict) else None
    if isinstance(prior, dict):
        steps, sample = prior.get("steps", 100), prior.get("sample_steps")
        if isinstance(steps, int) and isinstance(sample, int) and sample > steps:
            prior["sample_steps"] = steps
    return meta


def check_finite(tensors: dict[str, torch.Tensor], source: str | Path) -> None:
    """Refuse model weights holding NaN or infinity: they would give blank (NaN) forecasts
    or crash k-means far from the cause."""
    bad = [k for k, v in tensors.items()
           if k.startswith("model.") and v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        more = f" and {len(bad) - 1} more" if len(bad) > 1 else ""
        raise ValueError(f"{source}: weight {bad[0][len('model.'):]}{more} holds NaN or infinite values; "
                         "the checkpoint is damaged or its training diverged")


def check_model_weights(model: torch.nn.Module, tensors: dict[str, torch.Tensor], source: str | Path = "checkpoint") -> None:
    """Refuse ``model.*`` tensors that do not fit ``model`` exactly: a missing or extra name, a
    shape, or a dtype (a float weight stored as float16, bfloat16 or float32 is fine; an integer
    one is not, nor a buffer of another dtype). ``model`` may live on the ``meta`` device, so
    this costs no memory whatever the config claims."""
    state = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    wrong = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or wrong:
        example = wrong[0] if wrong else (missing or unexpected)[0]
        raise ValueError(
            f"{source}: its weights do not fit the model built from the config ({len(wrong)} of another size, "
            f"{len(missing)} missing, {len(unexpected)} extra, e.g. {example}): the checkpoint was trained "
            "with a different model config (d_model, layers, codebook, ...) or for another dataset")
    for k in sorted(own):
        have, want = state[k].dtype, own[k].dtype
        ok = have in FLOAT_DTYPES if want.is_floating_point else have == want
        if not ok:
            raise ValueError(f"{source}: weight {k} is stored as {have}, the model needs {want}: the file was "
                             "altered or not written by lrvq")


FLOAT_DTYPES = (torch.float32, torch.float16, torch.bfloat16)


def load_model_weights(model: torch.nn.Module, tensors: dict[str, torch.Tensor], source: str | Path = "checkpoint") -> None:
    """Copy ``model.*`` tensors into ``model`` after :func:`check_model_weights`."""
    check_model_weights(model, tensors, source)
    model.load_state_dict({k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")})


def build_checked(build, tensors: dict[str, torch.Tensor], source: str | Path) -> torch.nn.Module:
    """``build()`` with the checkpoint's weights: first on the ``meta`` device (no memory), to
    refuse metadata whose sizes do not fit the tensors (a small file claiming ``d_model=4096``
    cannot make the real build allocate gigabytes), then for real."""
    with torch.device("meta"):
        skeleton = build()
    check_model_weights(skeleton, tensors, source)
    model = build()
    load_model_weights(model, tensors, source)
    return model


_INFO_FIELDS = {"name": str, "unit": str, "step_seconds": float, "past_len": int, "future_len": int,
                "horizons": list, "scale": float}


def info_from_dict(d: Any, source: str | Path = "checkpoint") -> DatasetInfo:
    """The dataset facts stored in a checkpoint's metadata, as a DatasetInfo; a missing field or
    a value of the wrong type or range is a ValueError naming it."""
    if not isinstance(d, dict):
        raise ValueError(f"{source}: its metadata's info must be a mapping of dataset facts, got {type(d).__name__}")
    unknown = sorted(set(d) - set(_INFO_FIELDS))
    missing = sorted(set(_INFO_FIELDS) - set(d) - {"scale"})
    if unknown or missing:
        raise ValueError(f"{source}: its metadata's info has {'unknown' if unknown else 'no'} field "
                         f"{(unknown or missing)[0]!r}")
    try:
        for key in ("name", "unit"):
            if not isinstance(d[key], str):
                raise ValueError(f"{key} must be a string, got {d[key]!r}")
        horizons = d["horizons"]
        if not isinstance(horizons, list) or not horizons:
            raise ValueError(f"horizons must be a list of seconds, got {horizons!r}")
        return DatasetInfo(
            d["name"], checks.number("step_seconds", d["step_seconds"], 0, strict=True), d["unit"],
            checks.integer("past_len", d["past_len"], 1), checks.integer("future_len", d["future_len"], 1),
            tuple(checks.number("horizons", h, 0, strict=True) for h in horizons),
            checks.number("scale", d.get("scale", 1.0), 0, strict=True))
    except ValueError as e:
        raise ValueError(f"{source}: its metadata's info: {e}") from None


def dataset_family(spec: str) -> str:
    """``"ethucy:eth"`` -> ``"ethucy"``: datasets of one family share unit, rate and lengths."""
    return str(spec).split(":", 1)[0].strip().lower()


def check_dataset(meta: dict[str, Any], dataset: str, source: str | Path, allow: bool = False,
                  hint: str = "pass --allow-other-dataset to score it anyway", unit: str | None = None) -> None:
    """Refuse to use a checkpoint on data it was not trained for (another unit, rate or task).

    A checkpoint records its dataset (``info.name``, ``config.data.dataset``) and unit
    (``info.unit``): an SDD model scores pixels, an ETH/UCY model metres. Scenes of the same
    family (e.g. another ETH/UCY scene) are fine, and so are one's own tracks (``csv:``) in the
    checkpoint's unit. ``allow`` turns the error into a warning.
    ``unit``: the other dataset's unit when it is not a known spec (e.g. synthetic data).
    """

    from lrvq.data import dataset_info

    trained = meta.get("info", {}).get("name") or meta.get("config", {}).get("data", {}).get("dataset", "?")
    trained_unit = meta.get("info", {}).get("unit", "?")
    if dataset_family(trained) == dataset_family(dataset):
        return
    other = unit
    if other is None:
        try:
            other = dataset_info(dataset).unit
        except Exception:  # an unreadable spec is reported by the data loader itself
            return
    if dataset_family(dataset) == "csv" and other == trained_unit:
        return  # one's own tracks, in the model's unit
    message = (f"{source} was trained on {trained} (unit {trained_unit}), not on {dataset} (unit {other}); its "
               "scores there would mix datasets" + ("" if trained_unit == other else " and units"))
    if not allow:
        raise ValueError(f"{message}; {hint}")
    checks.warn(message)


def read_stage(path: str | Path, stage: str) -> tuple[dict, dict[str, Any], Config, DatasetInfo]:
    """Tensors, metadata, config and dataset facts of a checkpoint of ``stage``, the metadata
    checked: a missing or malformed config or info is one clear ValueError. A stage-3 file (a
    forecaster with its trained reducer) is read as a forecaster (``stage="prior"``) too."""
    tensors, meta = read_model_checkpoint(path)
    if meta.get("stage") != stage and not (stage == "prior" and meta.get("stage") == "reducer"):
        label = {"vqvae": "stage-1 (vqvae)", "prior": "stage-2 (prior)"}[stage]
        raise ValueError(f"{path}: not a {label} checkpoint (stage={meta.get('stage')!r})")
    try:
        cfg = Config.from_dict(meta["config"], source=f"{path}: its config")
    except ConfigError as e:
        text = str(e)
        raise ValueError(text if text.startswith(str(path)) else f"{path}: its config: {text}") from None
    info = info_from_dict(meta.get("info"), path)
    if stage == "prior":
        meta["lambda_xi"] = checks.number(f"{path}: lambda_xi", meta.get("lambda_xi"), 0)
    return tensors, meta, cfg, info


def _vqvae(cfg: Config, info: DatasetInfo) -> VQVAE:
    return VQVAE(cfg.model, info.past_len, info.future_len, cfg.model.scale or info.scale)


def part_weights(tensors: dict[str, torch.Tensor], prefix: str) -> dict[str, torch.Tensor]:
    """The tensors under ``prefix`` (e.g. ``model.vqvae.``) keyed as a checkpoint of that part
    alone (``model.<name>``): a forecaster's stage 1 or prior network on its own."""
    return {"model." + k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes. A run records it beside the name it started from
    (``init_sha256``), since a name such as a shipped model's or a run folder's may later
    name other weights."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def init_weights(module: torch.nn.Module, path: str | Path, part: str) -> dict[str, Any]:
    """Copy one part of a trained checkpoint into ``module``, for a run that starts from trained
    weights (``lrvq train --init``): ``part="vqvae"`` takes a stage-1 file's VQ-VAE or a
    forecaster's, ``part="denoiser"`` a forecaster's prior network. Returns the file's metadata
    with the file's SHA-256 under ``init_sha256`` (replacing any such key the file carried).
    ``path`` may name a shipped model. Weights of another architecture are a clear error
    (:func:`load_model_weights`)."""
    path = resolve_checkpoint(str(path))
    tensors, meta = read_checkpoint(path)
    stage = meta.get("stage")
    prefix = {("vqvae", "vqvae"): "model.", ("vqvae", "prior"): "model.vqvae.",
              ("denoiser", "prior"): "model.denoiser.",
              ("vqvae", "reducer"): "model.vqvae.", ("denoiser", "reducer"): "model.denoiser."}.get((part, stage))
    if prefix is None:
        wanted = "a stage-1 (vqvae) or stage-2 (prior) checkpoint" if part == "vqvae" else "a stage-2 (prior) checkpoint"
        raise ValueError(f"{path}: not {wanted} (stage={stage!r}), so it has no {part} weights to start from")
    weights = part_weights(tensors, prefix)
    if part == "denoiser":  # the null memory of context dropout is optional either way:
        null = getattr(module, "null_context", None)
        if null is None:  # a guided prior fine-tuned without context dropout drops it
            weights.pop("model.null_context", None)
        elif "model.null_context" not in weights:  # a plain prior fine-tuned with it starts a fresh one
            weights["model.null_context"] = null.detach().clone()
    load_model_weights(module, weights, path)
    return {**meta, "init_sha256": file_sha256(path)}


def load_vqvae(path: str | Path, device: str = "cpu") -> tuple[VQVAE, dict[str, Any]]:
    """A trained VQ-VAE from a stage-1 checkpoint, in eval mode, and its metadata."""
    check_device(device, "device")
    tensors, meta, cfg, info = read_stage(path, "vqvae")
    model = build_checked(lambda: _vqvae(cfg, info), tensors, path)
    return model.to(device).eval(), meta


def load_forecaster(path: str | Path, device: str = "cpu") -> tuple[LRVQ, dict[str, Any]]:
    """A trained forecaster (VQ-VAE + prior, and the reducer of a stage-3 file) from a checkpoint,
    in eval mode."""
    check_device(device, "device")
    tensors, meta, cfg, info = read_stage(path, "prior")

    def build() -> LRVQ:
        model = LRVQ(_vqvae(cfg, info), cfg.prior, meta["lambda_xi"])
        if any(k.startswith("model.reducer.") for k in tensors):  # trained by `lrvq train reducer`
            model.attach_reducer(cfg.reducer)
        return model

    model = build_checked(build, tensors, path)
    return model.to(device).eval(), meta


# --------------------------------------------------------------------------- names, shipped defaults, export


def validated_sampling(checkpoint: str | Path) -> dict:
    """The sampler settings chosen for a shipped model on its VALIDATION split, recorded in
    ``sample_steps.json`` next to the weights: ``{"steps": int}`` and, where validation chose
    one, ``"temperature"`` (the prior's x0-logit temperature; absent means 1, the paper's) and
    ``"kmeans_time_weight"`` (per-agent k-means time weight; absent means 0, the paper's k-means)
    and ``"kmeans_restarts"`` (per-agent k-means runs, the lowest inertia kept; absent means 1)
    and ``"speed_cap"`` (scenes faster than this are forecast shrunk to it, LRVQ.speed_cap; absent: none)
    and ``"guidance"`` (classifier-free guidance scale, LRVQ.guidance; absent means 1, the plain prior)
    and ``"select"`` / ``"samples"`` (the default reduction and number of guesses; absent: kmeans, 200).
    Empty for any other checkpoint, which keeps its config's ``prior.sample_steps``, T = 1 and plain k-means."""
    path = Path(checkpoint).resolve()
    if not resources.is_shipped(path):
        return {}
    entry = resources.sample_steps_table().get("models", {}).get(path.stem)
    if not entry:
        return {}
    out = {"steps": int(entry["steps"])}
    for key in ("temperature", "kmeans_time_weight", "speed_cap", "guidance"):
        if key in entry:
            out[key] = float(entry[key])
    if "kmeans_restarts" in entry:
        out["kmeans_restarts"] = int(entry["kmeans_restarts"])
    if "select" in entry:  # the default N -> K reduction (e.g. learned) and its N, chosen on validation
        out["select"] = str(entry["select"])
    if "samples" in entry:
        out["samples"] = int(entry["samples"])
    return out


def validated_sample_steps(checkpoint: str | Path) -> int | None:
    """Reverse steps chosen for a shipped model on its validation split (bench/steps_sweep.py);
    None for any other checkpoint (see :func:`validated_sampling`)."""
    return validated_sampling(checkpoint).get("steps")


def resolve_checkpoint(name_or_path: str) -> Path:
    """A checkpoint file: an existing file, a run folder's ``best.safetensors``, or the name of a
    shipped model (one of :func:`shipped`, e.g. ``sdd``; never a path out of the weights folder).

    A local file or folder named like a shipped model is used, with a warning that it shadows
    the shipped one. A name that is none of these is a ``FileNotFoundError`` saying what was tried.
    """

    text = str(name_or_path)
    path = Path(text)
    is_shipped = text in resources.shipped_models()
    local = path if path.is_file() else path / "best.safetensors" if (path / "best.safetensors").is_file() else None
    if local is not None:
        if is_shipped:
            checks.warn(f"{text!r} names the local {'file' if local == path else 'run folder'} {local}, which "
                          f"shadows the shipped model {text!r}; using the local one (give "
                          f"{resources.shipped_model(text)} for the shipped model)")
        return local
    if is_shipped:
        return resources.shipped_model(text)
    if path.is_dir():
        tried = f"{text} is a folder without best.safetensors (not a finished run folder)"
    elif path.exists():
        tried = f"{text} is not a regular file"
    else:
        tried = f"no file or folder {text} exists"
    names = ", ".join(resources.shipped_models()) or "none yet"
    raise FileNotFoundError(f"checkpoint {text!r}: {tried}, and it is not the name of a shipped model "
                            f"(shipped: {names})")


def checkpoint_files(path: str | Path) -> list[Path]:
    """The files a command that reads the checkpoint ``path`` must never overwrite: the file,
    and when it lies in a run folder, that run's own files (its resume state, best checkpoint,
    their JSON, the log, and a reducer run's guess cache ``guesses/``, inside which nothing may be
    written)."""
    from lrvq.files import RUN_FILES

    path = Path(path)
    folder = path.parent
    files = [path]
    if path.name in RUN_FILES:
        files += [folder / name for name in RUN_FILES if name != path.name]
        if (folder / "guesses").is_dir():
            files.append(folder / "guesses")
    return files


def export_checkpoint(source: str | Path, target: str | Path, half: bool = True, stage: str | None = None) -> Path:
    """Copy a checkpoint's model weights and metadata (no optimizer or RNG state), in float16
    when ``half``: how the shipped files are made. Loading casts back to float32, since
    ``load_state_dict`` copies into the model's own float32 parameters.

    ``stage="vqvae"`` on a forecaster (stage-2) file writes its stage 1 alone: the VQ-VAE's
    weights as a stage-1 checkpoint, so a new prior can be trained on a shipped model's stage 1
    (``lrvq train prior --vqvae``) when that run's own stage-1 file is gone. The stage-1
    training state is not in a forecaster file, so the extract has none.
    """
    from lrvq.files import check_output

    if stage not in (None, "vqvae", "prior"):
        raise ValueError(f"stage must be vqvae or prior, not {stage!r}")
    source_path = resolve_checkpoint(str(source))
    inputs = checkpoint_files(source_path)
    check_output(target, inputs=inputs)  # never strip a checkpoint (or its run's resume state) in place
    if Path(target).suffix != ".safetensors":
        raise ValueError(f"export target {target}: give a .safetensors file name (the weights are written in "
                         "that format; nothing was written)")
    tensors, meta = read_checkpoint(source_path)
    model = {k: v for k, v in tensors.items() if k.startswith("model.")}
    if not model:
        raise ValueError(f"{source}: checkpoint has no model weights")
    have = meta.get("stage")
    stage1_init = {k[len("vqvae_"):]: meta[k] for k in ("vqvae_init", "vqvae_init_sha256") if k in meta}
    meta = {k: v for k, v in meta.items() if k not in ("optimizer", "rng")}
    if stage == "prior" and have == "reducer":  # a forecaster without its trained reducer
        model = {k: v for k, v in model.items() if not k.startswith("model.reducer.")}
        meta = {k: v for k, v in meta.items() if k not in ("train_state", "forecaster", "forecaster_sha256")}
        meta["stage"] = "prior"
    elif stage is not None and stage != have:
        if (stage, have) not in (("vqvae", "prior"), ("vqvae", "reducer")):
            raise ValueError(f"{source}: a stage-{have!r} checkpoint holds no {stage} stage to export")
        model = part_weights(model, "model.vqvae.")
        # the stage 1's own start (if any) becomes the extract's start; the prior's is not its own
        dropped = ("train_state", "vqvae", "init", "init_sha256", "vqvae_init", "vqvae_init_sha256")
        meta = {k: v for k, v in meta.items() if k not in dropped} | stage1_init
        meta["stage"] = "vqvae"
    # float32 means float32 even from a float16 file (the values are exact either way)
    model = {k: (v.half() if half else v.float()) if v.is_floating_point() else v for k, v in model.items()}
    meta["exported"] = {"from": str(source), "dtype": "float16" if half else "float32"}
    data = meta.get("config", {}).get("data")
    if isinstance(data, dict) and data.get("data_dir") is not None:
        # a shipped file names no machine's data folder: loading uses the caller's (or the default)
        meta["config"] = {**meta["config"], "data": {**data, "data_dir": None}}
    if stage == "vqvae" and have in ("prior", "reducer"):
        meta["exported"]["stage_of"] = have  # stage 1 taken out of a forecaster file
    target = Path(target)
    write_tensors(target, model, meta, inputs=inputs)
    return target
