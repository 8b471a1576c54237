"""Trained checkpoints shipped with the package, loadable by name (``--checkpoint sdd``)."""

from __future__ import annotations

import json
from pathlib import Path

WEIGHTS_DIR = Path(__file__).resolve().parent


def shipped() -> list[str]:
    return sorted(p.stem for p in WEIGHTS_DIR.glob("*.safetensors"))


def is_shipped(checkpoint: str | Path) -> bool:
    """Whether a checkpoint file is one of the shipped models (a file of this package's weights folder)."""
    return Path(checkpoint).resolve().parent == WEIGHTS_DIR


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
    table = WEIGHTS_DIR / "sample_steps.json"
    if not is_shipped(path) or not table.is_file():
        return {}
    entry = json.loads(table.read_text()).get("models", {}).get(path.stem)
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
    import warnings

    text = str(name_or_path)
    path = Path(text)
    is_shipped = text in shipped()
    local = path if path.is_file() else path / "best.safetensors" if (path / "best.safetensors").is_file() else None
    if local is not None:
        if is_shipped:
            warnings.warn(f"{text!r} names the local {'file' if local == path else 'run folder'} {local}, which "
                          f"shadows the shipped model {text!r}; using the local one (give "
                          f"{WEIGHTS_DIR / (text + '.safetensors')} for the shipped model)", stacklevel=2)
        return local
    if is_shipped:
        return WEIGHTS_DIR / f"{text}.safetensors"
    if path.is_dir():
        tried = f"{text} is a folder without best.safetensors (not a finished run folder)"
    elif path.exists():
        tried = f"{text} is not a regular file"
    else:
        tried = f"no file or folder {text} exists"
    names = ", ".join(shipped()) or "none yet"
    raise FileNotFoundError(f"checkpoint {text!r}: {tried}, and it is not the name of a shipped model "
                            f"(shipped: {names})")


def checkpoint_files(path: str | Path) -> list[Path]:
    """The files a command that reads the checkpoint ``path`` must never overwrite: the file,
    and when it lies in a run folder, that run's own files (its resume state, best checkpoint,
    their JSON and the log)."""
    from lrvq.files import RUN_FILES

    path = Path(path)
    folder = path.parent
    files = [path]
    if path.name in RUN_FILES:
        files += [folder / name for name in RUN_FILES if name != path.name]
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
    from lrvq.checkpoints import part_weights, read_checkpoint, write_tensors
    from lrvq.files import check_output

    if stage not in (None, "vqvae", "prior"):
        raise ValueError(f"stage must be vqvae or prior, not {stage!r}")
    source_path = resolve_checkpoint(str(source))
    inputs = checkpoint_files(source_path)
    check_output(target, inputs=inputs)  # never strip a checkpoint (or its run's resume state) in place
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
