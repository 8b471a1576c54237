"""The ``lrvq`` console command.

Subcommands are registered with :func:`command`: a decorated *builder* receives its own
``argparse`` parser, adds its arguments and sets ``func`` (the handler, called with the parsed
namespace, returning an exit code). Adding ``train``/``predict``/``plot``/``fit`` later is one
decorated builder each; heavy work (reading data, models) stays inside handlers.

User errors (bad data, bad arguments) print one ``lrvq: error: ...`` line on stderr and exit
with code 2; set ``LRVQ_DEBUG=1`` to get the traceback instead. Warnings print as
``lrvq: warning: ...`` lines. SIGTERM is handled like Ctrl-C (``lrvq: terminated``, exit code
143), so temporary files are removed on the way out.
"""

from __future__ import annotations

import argparse
import errno
import os
import signal
import sys
import threading
import warnings
from typing import Callable, Sequence

from lrvq.config import HOLD_OUT_LOCATIONS

Builder = Callable[[argparse.ArgumentParser], None]
DATA_DIR_HELP = ("data folder, for every dataset (default: $LRVQ_DATA; else SDD and ETH/UCY from the package, "
                 "NFL and nba-cle from the folder search: see 'lrvq data list')")

# name -> (one-line help, builder), in registration order (the order ``--help`` lists them).
COMMANDS: dict[str, tuple[str, Builder]] = {}


def command(name: str, help: str) -> Callable[[Builder], Builder]:
    """Register a subcommand builder under ``name``."""

    def register(builder: Builder) -> Builder:
        COMMANDS[name] = (help, builder)
        return builder

    return register


class UsageError(Exception):
    """A user mistake detected by a handler (reported like an argparse error)."""


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that ``finally`` blocks (temporary files) run."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated()


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Warnings as one ``lrvq: warning:`` line, without the frame (often torch's) they came from."""
    print(f"lrvq: warning: {message}", file=sys.stderr)


# OS errors that are the user's situation, not a bug: reported on one line like a user error
_OS_USER_ERRNOS = {errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.ENOENT,
                   errno.ENOTDIR, errno.EISDIR, errno.ENAMETOOLONG}


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (exit code 2, no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _user_errors() -> tuple[type[BaseException], ...]:
    # FileExistsError: ``train`` into a folder that already holds a run, without --resume.
    # Not KeyError: a missing key is a bug to see, not a user error to hide (config keys raise
    # ConfigError, a ValueError).
    from lrvq.files import RunFolderLocked

    errors: list[type[BaseException]] = [UsageError, ValueError, FileNotFoundError, FileExistsError, RunFolderLocked]
    try:
        from lrvq.data import DataError

        errors.insert(0, DataError)
    except ImportError:
        pass
    return tuple(errors)


def add_data_arguments(parser: argparse.ArgumentParser, split: str | None = "test", required: bool = True) -> None:
    """Options every data-reading command shares."""
    parser.add_argument("--dataset", "-d", required=required,
                        help="sdd, nba, nba-cle, nfl, ethucy:<scene> or csv:<path>")
    if split is not None:
        parser.add_argument("--split", default=split, choices=("train", "val", "fit", "test"),
                            help=f"split to use (default: {split})")
    parser.add_argument("--data-dir", default=None,
                        help=DATA_DIR_HELP)
    parser.add_argument("--val-fraction", type=_fraction, default=0.1,
                        help="fraction of train scenes held out as val (default: 0.1)")
    parser.add_argument("--split-seed", type=_seed, default=0,
                        help="seed of the train/val split (default: 0)")
    parser.add_argument("--val-by", default="scene", choices=("scene", "video"),
                        help="carve val by whole scenes or whole videos (sdd, ethucy) or games (nba-cle, nfl) (default: scene; "
                             "a checkpoint's own setting wins on its own dataset)")
    parser.add_argument("--hold-out", default="", choices=("", *HOLD_OUT_LOCATIONS),
                        help="ETH/UCY: leave this training location out of train and val and use its whole "
                             "recordings as the test split (cross-validation; a checkpoint's own setting wins)")
    parser.add_argument("--allow-other-dataset", action="store_true",
                        help="score a checkpoint on a dataset of another family or unit (a warning, not an error)")


def _load(args: argparse.Namespace, split: str):
    from lrvq.data import load_dataset

    return load_dataset(args.dataset, split, data_dir=args.data_dir, val_fraction=args.val_fraction,
                        split_seed=args.split_seed, val_by=args.val_by,
                        **({"hold_out": args.hold_out} if args.hold_out else {}))


def _option(label: str, parse: Callable, check: Callable, **limits) -> Callable[[str], object]:
    """An argparse type: the text parsed by ``parse`` (int or float), then checked by the same
    :mod:`lrvq.checks` function the API applies to that argument (so the words are the same)."""

    def convert(text: str):
        from lrvq import checks

        value = parse(text)  # not a number: argparse's "invalid <label> value"
        try:
            return getattr(checks, check)("", value, **limits)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e).strip()) from None

    convert.__name__ = label  # argparse names the type in its messages
    return convert


_positive_int = _option("positive int", int, "integer", low=1, high=10**9)
_seed = _option("seed", int, "integer", low=0, high=2**63 - 1)
_fraction = _option("fraction", float, "number", low=0, below=1)
_restarts = _option("restarts", int, "integer", low=1, high=1000)
_temperature = _option("temperature", float, "number", low=0, strict=True)
TEMPERATURE_HELP = ("the prior's sampling temperature (x0 logits divided by it; default: the one chosen on "
                    "validation for a shipped model, else 1, the paper's)")
_time_weight = _option("time weight", float, "number", low=0)
TIME_WEIGHT_HELP = ("per-agent k-means clusters with step t of T weighted by (t/T)**W (default: the W chosen on "
                    "validation for a shipped model, else 0, the paper's plain k-means)")


KMEANS_RESTARTS_HELP = ("per-agent k-means runs, of which the lowest-inertia one is kept (default: the number chosen "
                        "on validation for a shipped model, else 1)")

_speed_cap = _option("speed cap", float, "number", low=0, strict=True, inf=True, note="inf: no cap")
SPEED_CAP_HELP = ("a scene whose agents' mean observed step (data units per step) is longer is forecast shrunk to "
                  "it, the forecasts stretched back (default: the cap chosen on validation for a shipped model, "
                  "else none; inf: none)")

_guidance = _time_weight  # a finite number >= 0
GUIDANCE_HELP = ("classifier-free guidance scale g of a prior trained with prior.context_dropout > 0: each reverse "
                 "step samples log p_u + g (log p_c - log p_u) (default: the g chosen on validation for a shipped "
                 "model, else 1, the plain conditional prior)")

# The forecaster's sampling / reduction knobs: flag, lrvq.load keyword, type, help, whose knob it is.
SAMPLER_FLAGS = (
    ("--temperature", "temperature", _temperature, TEMPERATURE_HELP, "the prior's"),
    ("--time-weight", "time_weight", _time_weight, TIME_WEIGHT_HELP, "the forecaster's k-means'"),
    ("--kmeans-restarts", "kmeans_restarts", _restarts, KMEANS_RESTARTS_HELP, "the forecaster's k-means'"),
    ("--speed-cap", "speed_cap", _speed_cap, SPEED_CAP_HELP, "the forecaster's"),
    ("--guidance", "guidance", _guidance, GUIDANCE_HELP, "the prior's"),
)


def _add_sampler_flags(p: argparse.ArgumentParser) -> None:
    """--temperature, --time-weight, --kmeans-restarts, --speed-cap, --guidance: overrides of lrvq.load."""
    for flag, _, kind, help_text, _ in SAMPLER_FLAGS:
        p.add_argument(flag, type=kind, default=None, help=help_text)


def _sampler_overrides(args: argparse.Namespace) -> dict:
    """The sampler flags given, as keyword arguments of :func:`lrvq.load` (None: the model's own)."""
    return {key: getattr(args, key) for _, key, _, _, _ in SAMPLER_FLAGS}


def _selects(text: str) -> str:
    """A comma-separated list of selection methods, checked (kept as text)."""
    from lrvq.sampling import parse_selects

    try:
        return ",".join(parse_selects(text))
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _select(text: str) -> str:
    """One selection method."""
    from lrvq.sampling import SCENE_COHERENT

    if text not in SCENE_COHERENT:
        raise argparse.ArgumentTypeError(f"choose from {', '.join(SCENE_COHERENT)}, got {text!r}")
    return text


_selects.__name__ = "selection list"
_select.__name__ = "selection"


# --------------------------------------------------------------------------- evaluate


@command("evaluate", "evaluate a baseline or a trained checkpoint on a split: print the table, save JSON")
def _build_evaluate(p: argparse.ArgumentParser) -> None:
    from lrvq.evaluation.baselines import BASELINES

    add_data_arguments(p, split="test", required=False)
    p.add_argument("--method", "-m", choices=sorted(BASELINES),
                   help="cv: constant velocity (one sample); cv-sampled: K perturbed samples, "
                        "noise fitted on the 'fit' split")
    p.add_argument("--checkpoint", help="a trained model: a .safetensors file, a run folder or a "
                                        "shipped name (e.g. sdd); its dataset is the default")
    p.add_argument("--reconstruct", action="store_true",
                   help="stage-1 report: reconstruction ADE/FDE and codebook use")
    p.add_argument("--k", type=_positive_int, default=20,
                   help="predictions per agent (default: 20; cv always uses 1)")
    p.add_argument("--samples", type=_positive_int, default=None,
                   help="guesses N per agent before selection (default: the model's, 200 unless validation chose fewer)")
    p.add_argument("--select", default=None, type=_selects,
                   help="N -> K, one or several comma-separated (scored from one draw): kmeans (per agent, the "
                        "paper's; joint metrics null), kmeans-scene, medoid-scene, uniform, learned (the trained "
                        "reducer, per agent), learned-scene (scene-coherent); or none (N = K). Default: the "
                        "model's (learned where validation chose it, else kmeans)")
    p.add_argument("--steps", type=_positive_int, default=None,
                   help="reverse diffusion steps (default: the checkpoint's prior.sample_steps; "
                        "at most Psi, fewer skip steps)")
    _add_sampler_flags(p)
    p.add_argument("--limit", type=_positive_int, default=None,
                   help="evaluate only the first N scenes of the split (quick checks)")
    p.add_argument("--output", "-o", default=None, help="write the results JSON here")
    p.add_argument("--seed", type=_seed, default=0, help="sampling seed (default: 0)")
    p.add_argument("--progress-file", default=None, metavar="FILE",
                   help="save the running sums here after every batch and continue from them if the "
                        "file exists (a killed run resumes with the same numbers); removed once the "
                        "results are written (forecasts and baselines, not the stage-1 report)")
    p.add_argument("--batch-size", type=_positive_int, default=None,
                   help="scenes per batch (default: 256, 64 for a checkpoint)")
    p.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    p.add_argument("--threads", type=_positive_int, default=None, help="CPU threads (the sampler runs that many scene groups side by side, one thread each)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_run_evaluate)


def _run_evaluate(args: argparse.Namespace) -> int:
    from lrvq.files import check_output

    # before the work: a bad -o fails now, not after the run; and never onto a file it reads
    inputs = _evaluate_inputs(args)
    if args.progress_file:
        check_output(args.progress_file, inputs + ([args.output] if args.output else []), what="progress file")
    if args.output:
        check_output(args.output, inputs)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    if args.checkpoint:
        results = checkpoint_results(
            args.checkpoint, dataset=args.dataset, split=args.split, data_dir=args.data_dir,
            val_fraction=args.val_fraction, split_seed=args.split_seed, reconstruct=args.reconstruct,
            k=args.k, samples=args.samples, select=args.select, steps=args.steps, sampler=_sampler_overrides(args),
            limit=args.limit, seed=args.seed, batch_size=args.batch_size, device=args.device,
            progress=not args.no_progress,
            allow_other_dataset=args.allow_other_dataset, resume=args.progress_file, val_by=args.val_by,
        )
    else:
        if not args.method or not args.dataset:
            raise UsageError("give --dataset and --method for a baseline, or --checkpoint")
        for flag, key, _, _, whose in SAMPLER_FLAGS:
            if getattr(args, key) is not None:
                raise UsageError(f"{flag} is {whose}: give it with --checkpoint")
        results = _evaluate_baseline(args)
    from lrvq.evaluation.report import format_table, output_paths

    runs = results if isinstance(results, list) else [results]
    print(format_table([r.to_dict() for r in runs]) if runs[0].horizons else runs[0].table())
    if runs[0].summary:
        print(runs[0].summary)
    if args.output:
        modes = [r.extra.get("params", {}).get("select", "") for r in runs]
        _say(f"writing {args.output}", not args.no_progress)
        for r, path in zip(runs, output_paths(args.output, modes)):
            print(f"results written to {r.to_json(path)}")
    if args.progress_file:
        from pathlib import Path

        Path(args.progress_file).unlink(missing_ok=True)  # the results are out: the sums are spent
    return 0


def _say(message: str, progress: bool = True) -> None:
    """One status line on stderr (``lrvq: ...``) for a step that has no bar of its own, so that no
    step of a long command is silent; ``progress=False`` (``--no-progress``) keeps stderr quiet."""
    if progress:
        print(f"lrvq: {message} ...", file=sys.stderr, flush=True)


def _evaluate_inputs(args: argparse.Namespace) -> list:
    """The files ``lrvq evaluate`` reads: the checkpoint (and its run's files), the dataset's CSV
    (the checkpoint's own when --dataset is not given)."""
    from lrvq.data import dataset_files

    files, dataset = [], args.dataset
    if args.checkpoint:
        from lrvq.checkpoints import checkpoint_files, read_model_checkpoint, resolve_checkpoint

        path = resolve_checkpoint(args.checkpoint)
        files += checkpoint_files(path)
        if dataset is None:
            data = read_model_checkpoint(path)[1]["config"].get("data")
            dataset = data.get("dataset") if isinstance(data, dict) else None
    return files + (dataset_files(dataset, args.data_dir) if dataset else [])


def _evaluate_baseline(args: argparse.Namespace):
    import lrvq
    from lrvq.data import limit_scenes
    from lrvq.evaluation.baselines import BASELINES

    # Hyper-parameters only ever see train minus validation.
    fit = _load(args, "fit") if BASELINES[args.method].stochastic else None
    sceneset = limit_scenes(_load(args, args.split), args.limit)
    return lrvq.evaluate(
        args.method, sceneset, args.k, seed=args.seed, fit=fit, dataset=args.dataset,
        batch_size=args.batch_size or 256, device=args.device, progress=not args.no_progress,
        extra={"val_fraction": args.val_fraction, "split_seed": args.split_seed, "val_by": args.val_by,
               **({"hold_out": args.hold_out} if args.hold_out else {})},
        resume=args.progress_file,
    )


def checkpoint_results(checkpoint: str, *, dataset: str | None = None, split: str = "test",
                       data_dir: str | None = None, val_fraction: float = 0.1, split_seed: int = 0,
                       reconstruct: bool = False, k: int = 20, samples: int | None = None, select: str | None = None,
                       steps: int | None = None, sampler: dict | None = None, limit: int | None = None, seed: int = 0, batch_size: int | None = None,
                       device: str = "cpu", progress: bool = True,
                       allow_other_dataset: bool = False, resume: str | None = None, val_by: str = "scene"):
    """``lrvq evaluate --checkpoint`` (and the end of ``lrvq fit``): a stage-1 checkpoint (or
    ``reconstruct``) gives the reconstruction report; a stage-2 one the forecasting table with
    the prior's code accuracy and the VQ-VAE's reconstruction on the same scenes (a list of
    them when ``select`` names several methods, comma-separated). ``sampler``: keyword arguments of
    :func:`lrvq.load` (temperature, time_weight, kmeans_restarts, speed_cap, guidance). ``resume``: a progress
    file (:mod:`lrvq.evaluation.resume`; the forecasting table only)."""
    import lrvq
    from lrvq.checkpoints import read_model_checkpoint, resolve_checkpoint
    from lrvq.evaluation.model_report import load_split, reconstruction_report

    path = resolve_checkpoint(checkpoint)
    _, meta = read_model_checkpoint(path)
    _say(f"reading the {split} split of {dataset or meta['config']['data']['dataset']}", progress)
    dataset, scenes = load_split(meta, dataset, split, data_dir, val_fraction, split_seed, limit,
                                 allow_other_dataset, checkpoint, val_by)
    if meta.get("stage") == "vqvae" or reconstruct:
        return lrvq.Results.from_dict(reconstruction_report(path, meta, scenes, dataset, checkpoint, device,
                                                            progress=progress))
    forecaster = lrvq.load(checkpoint, device, **(sampler or {}))
    if select is None or "," not in select:
        samples, select = forecaster.sampler_defaults(samples, select, k)
    samples = samples or forecaster.default_samples
    _say(f"{len(scenes)} scenes, {scenes.num_agents} agents; sampling {samples if select != 'none' else k} "
         f"futures per scene ({forecaster.model.sample_steps if steps is None else steps} reverse steps), then "
         f"{select} -> {k}, then the reconstruction report and the prior's code accuracy", progress)
    if "," in select:  # several selections: one draw of N guesses, one Results each
        return lrvq.evaluate_selections(forecaster, scenes, k, samples, select.split(","), steps, seed,
                                        batch_size=batch_size, progress=progress, diagnostics=True,
                                        dataset=dataset, extra={"limit": limit}, resume=resume,
                                        allow_other_dataset=allow_other_dataset)
    return lrvq.evaluate(forecaster, scenes, k, samples, select, steps, seed, batch_size=batch_size,
                         progress=progress, diagnostics=True, dataset=dataset, extra={"limit": limit},
                         resume=resume, allow_other_dataset=allow_other_dataset)


# --------------------------------------------------------------------------- data


@command("data", "list, verify, export and inspect datasets")
def _build_data(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="data_command", metavar="{list,verify,export,info}", parser_class=_Parser)
    sub.required = True
    listing = sub.add_parser("list", help="each dataset: where it is read from now, its size and its terms")
    listing.add_argument("--data-dir", default=None, help=DATA_DIR_HELP)
    listing.set_defaults(func=_run_data_list)
    verify = sub.add_parser("verify", help="check the embedded datasets (and a --data-dir's SHA256SUMS) against "
                                           "their SHA-256 sums")
    verify.add_argument("--data-dir", default=None, help="also check this data folder's <dataset>/SHA256SUMS")
    verify.set_defaults(func=_run_data_verify)
    export = sub.add_parser("export", help="write an embedded dataset out as plain files (the layout --data-dir reads)")
    export.add_argument("name", help="sdd, ethucy, ethucy:<scene> or examples")
    export.add_argument("folder", help="target folder (e.g. ./data: then --data-dir ./data reads it back)")
    export.set_defaults(func=_run_data_export)
    info = sub.add_parser("info", help="counts and statistics of a dataset's splits")
    info.add_argument("dataset", help="sdd, nba, nba-cle, nfl, ethucy:<scene> or csv:<path>")
    info.add_argument("--split", default="all", choices=("all", "train", "val", "fit", "test"),
                      help="split to describe (default: all = train, val, test)")
    info.add_argument("--data-dir", default=None,
                      help=DATA_DIR_HELP)
    info.add_argument("--val-fraction", type=_fraction, default=0.1)
    info.add_argument("--split-seed", type=_seed, default=0)
    info.add_argument("--val-by", default="scene", choices=("scene", "video"))
    info.add_argument("--hold-out", default="", choices=("", *HOLD_OUT_LOCATIONS),
                      help="ETH/UCY: leave this training location out of train and val; test is then its recordings")
    info.set_defaults(func=_run_data_info)


def _run_data_list(args: argparse.Namespace) -> int:
    from lrvq.data.sources import describe_sources

    rows = describe_sources(args.data_dir)
    keys = ("dataset", "source", "size", "terms")
    widths = {k: max(len(k), *(len(r[k]) for r in rows)) for k in keys[:-1]}
    print("  ".join(k.ljust(widths.get(k, 0)) for k in keys).rstrip())
    for r in rows:
        print("  ".join(r[k].ljust(widths.get(k, 0)) for k in keys).rstrip())
    return 0


def _run_data_verify(args: argparse.Namespace) -> int:
    from pathlib import Path

    from lrvq import resources
    from lrvq.data.paths import explicit_data_dir
    from lrvq.data.sources import verify_embedded, verify_folder

    problems = verify_embedded()
    manifest = resources.embedded_manifest()
    print(f"embedded: {len(manifest)} files of {', '.join(resources.embedded_datasets())} "
          + ("match their SHA-256 sums" if not problems else f"checked, {len(problems)} problem(s)"))
    explicit = explicit_data_dir(args.data_dir)
    if explicit is not None:
        checked, folder_problems = verify_folder(Path(explicit[0]))
        print(f"{explicit[0]}: {checked} files listed in its SHA256SUMS "
              + ("match" if not folder_problems else f"checked, {len(folder_problems)} problem(s)")
              + ("" if checked else " (no <dataset>/SHA256SUMS found)"))
        problems += folder_problems
    for problem in problems:
        print(f"lrvq: error: {problem}", file=sys.stderr)
    return 1 if problems else 0


def _run_data_export(args: argparse.Namespace) -> int:
    from lrvq.data.sources import export_dataset

    written = export_dataset(args.name, args.folder)
    print(f"{args.name}: {len(written)} file(s) written under {args.folder}"
          + ("" if written else " (all were there already, with the same bytes)"))
    return 0


def _print_mapping(d: dict, indent: int = 0) -> None:
    pad = "  " * indent
    for key, value in d.items():
        if isinstance(value, dict):
            print(f"{pad}{key}:")
            _print_mapping(value, indent + 1)
        elif isinstance(value, float):
            print(f"{pad}{key}: {value:.4g}")
        else:
            print(f"{pad}{key}: {value}")


def _run_data_info(args: argparse.Namespace) -> int:
    from lrvq.data.stats import describe

    splits = ("train", "val", "test") if args.split == "all" else (args.split,)
    for i, split in enumerate(splits):
        stats = describe(_load(args, split))  # load first: a bad spec prints nothing
        if i:
            print()
        print(f"{args.dataset} / {split}")
        _print_mapping(stats, indent=1)
    return 0


# --------------------------------------------------------------------------- train / fit


def _add_config_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", "-c", default=None,
                   help="YAML config file, or a bundled config by name (sdd-fast, ethucy-cpu, ...); defaults otherwise")
    p.add_argument("--data-dir", default=None, help=DATA_DIR_HELP)
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("overrides", nargs="*", default=[], metavar="section.key=value",
                   help="config overrides, e.g. train.epochs=5 model.codebook=static")


def _config(args: argparse.Namespace):
    from lrvq.config import Config

    cfg = Config.load(args.config, args.overrides)
    if args.data_dir:
        cfg.data.data_dir = args.data_dir
    return cfg


def _fit_val(cfg):
    from lrvq.data import load_dataset

    d = cfg.data
    kw = dict(data_dir=d.data_dir, val_fraction=d.val_fraction, split_seed=d.split_seed, val_by=d.val_by,
              **d.reader_options())
    return load_dataset(d.dataset, "fit", **kw), load_dataset(d.dataset, "val", **kw)


def _run_stage(stage, fit, val, out, resume: bool, progress: bool, force: bool = False) -> dict:
    """Train a stage into ``out``; a finished run is kept, an unfinished one resumed if asked
    (``force``: with changed epochs or evaluation settings)."""
    from pathlib import Path

    from lrvq.training.loop import data_fingerprint, resume_state, train

    settings = stage.settings()
    last = Path(out) / "last.safetensors"
    if last.exists() and not resume:
        raise FileExistsError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    state = resume_state(stage, out, data_fingerprint(fit, val), force) if resume else None  # refuses another config or data
    if state is not None:
        if state["epoch"] >= settings.epochs:
            print(f"{stage.name}: {out} already finished {state['epoch']} epochs; kept")
            return {"best_path": str(Path(out) / "best.safetensors"), "best": state["best"], "seconds": 0.0}
    print(f"{stage.name}: {len(fit)} fit scenes ({fit.num_agents} agents), {len(val)} val scenes -> {out}")
    summary = train(stage, settings, fit, val, out, resume=resume, progress_bar=progress, force=force)
    print(f"{stage.name}: best val {stage.select_key} {summary['best']:.4f} at epoch {summary['best_epoch']} "
          f"({summary['seconds']:.0f} s) -> {summary['best_path']}")
    return summary


@command("train", "train stage 1 (vqvae), stage 2 (prior) or the learned reducer; resumable")
def _build_train(p: argparse.ArgumentParser) -> None:
    p.add_argument("stage", choices=("vqvae", "prior", "reducer"))
    p.add_argument("--vqvae", help="stage-1 checkpoint to build the prior on (stage prior)")
    p.add_argument("--model", help="forecaster (stage-2 checkpoint, run folder or shipped name) to train the "
                                   "reducer on (stage reducer); its data settings are used")
    p.add_argument("--out", help="run folder (default: <train.out_dir>/<stage>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--force", action="store_true",
                   help="with --resume: continue with changed epochs, validation interval or evaluation settings "
                        "(train a finished run longer); without it such a change is an error naming the keys")
    p.add_argument("--init", metavar="CKPT",
                   help="start from the weights of a trained checkpoint or shipped model (stage vqvae: its VQ-VAE; "
                        "stage prior: its prior network) with a fresh optimiser and schedule: fine-tune on your "
                        "own tracks, or train a finished model longer")
    _add_config_arguments(p)
    p.set_defaults(func=_run_train)


def _run_train(args: argparse.Namespace) -> int:
    from pathlib import Path

    from lrvq.data import dataset_info

    cfg = _config(args)
    out = Path(args.out or Path(cfg.train.out_dir) / args.stage)
    if args.resume and not (out / "last.safetensors").is_file():
        raise UsageError(f"--resume: {out} holds no run to continue (no last.safetensors there); "
                         "leave out --resume to start a new run")
    if args.stage == "reducer":
        if not args.model:
            raise UsageError("train reducer needs --model CKPT (a trained forecaster or shipped name)")
        ignored = [o for o in args.overrides if o.split("=", 1)[0].strip() not in REDUCER_KEYS
                   and not o.strip().startswith("reducer.")]
        if ignored:
            raise UsageError(f"train reducer takes its data, model and prior settings from the forecaster (--model), "
                             f"so {', '.join(ignored)} would be ignored; leave them out (it uses reducer.* and "
                             f"{', '.join(sorted(REDUCER_KEYS))})")
        _run_reducer(cfg, args.model, out, args.resume, not args.no_progress, args.force)
        return 0
    info = dataset_info(cfg.data.dataset)
    # the stage is built (and a prior's VQ-VAE checked against the dataset) before the data
    # is read, so a mismatch is reported at once and without needing the data
    if args.stage == "vqvae":
        from lrvq.training.vqvae_stage import VQVAEStage

        stage = VQVAEStage(cfg, info, init=args.init)
    else:
        from lrvq.training.prior_stage import PriorStage
        from lrvq.checkpoints import resolve_checkpoint

        if not args.vqvae:
            raise UsageError("train prior needs --vqvae CKPT (a stage-1 checkpoint)")
        stage = PriorStage(cfg, info, resolve_checkpoint(args.vqvae), init=args.init)
    fit, val = _fit_val(cfg)
    _run_stage(stage, fit, val, out, args.resume, not args.no_progress, args.force)
    return 0


# the settings `train reducer` takes from its own config (besides reducer.*); the rest are the forecaster's
REDUCER_KEYS = frozenset({"train.seed", "train.threads", "train.device", "train.out_dir", "data.data_dir"})


def _has_reducer_section(args: argparse.Namespace) -> bool:
    """Whether ``lrvq fit`` trains stage 3: its config file has a ``reducer`` section or an
    override sets a ``reducer.`` key."""
    import yaml

    if any(o.strip().startswith("reducer.") for o in args.overrides):
        return True
    if not args.config:
        return False
    from lrvq.config import config_path

    data = yaml.safe_load(config_path(args.config).read_text())
    return isinstance(data, dict) and "reducer" in data


def _run_reducer(cfg, model: str, out, resume: bool, progress: bool, force: bool = False) -> dict:
    """Stage 3 on ``model``: draw (or reuse) its guesses in ``out/guesses``, then train. A resumed
    run's config is checked before any guess is drawn, so a refused resume leaves its cache as it was."""
    from pathlib import Path

    from lrvq.training.loop import resume_state
    from lrvq.training.reducer_stage import ReducerStage

    if (Path(out) / "last.safetensors").exists() and not resume:
        raise FileExistsError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    stage = ReducerStage(cfg, model)
    if resume:
        resume_state(stage, out, None, force)  # the config now; the data's fingerprint once the guesses are drawn
    fit, val = stage.datasets()
    fit, val = stage.prepare(fit, val, out)
    return _run_stage(stage, fit, val, out, resume, progress, force)


@command("fit", "stage 1, stage 2 (and the reducer) and the test evaluation in one go; rerun to resume")
def _build_fit(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", help="run folder (default: train.out_dir of the config)")
    p.add_argument("--eval-limit", type=_positive_int, default=None, help="evaluate only the first N test scenes")
    p.add_argument("--steps", type=_positive_int, default=None, help="reverse steps at evaluation (default: prior.sample_steps)")
    p.add_argument("--no-test", action="store_true",
                   help="train both stages and stop: no test evaluation (study runs chosen on validation; "
                        "a whole test split can take hours)")
    p.add_argument("--force", action="store_true",
                   help="a rerun may continue its stages with changed epochs, validation interval or evaluation "
                        "settings; without it such a change is an error naming the keys")
    _add_config_arguments(p)
    p.set_defaults(func=_run_fit)


def _run_fit(args: argparse.Namespace) -> int:
    from pathlib import Path

    from lrvq.config import config_path
    from lrvq.data import dataset_files, dataset_info
    from lrvq.files import check_output, lock_run_folder

    cfg = _config(args)
    out = Path(args.out or cfg.train.out_dir)
    if not args.no_test:
        config = [config_path(args.config)] if args.config else []
        check_output(out / "results.json", dataset_files(cfg.data.dataset, cfg.data.data_dir) + config)
    fit, val = _fit_val(cfg)
    info = dataset_info(cfg.data.dataset)
    progress = not args.no_progress
    with lock_run_folder(out):  # one fit per run folder at a time
        return _fit_locked(args, cfg, out, fit, val, info, progress)


def _fit_locked(args, cfg, out, fit, val, info, progress) -> int:
    from lrvq.training.prior_stage import PriorStage
    from lrvq.training.vqvae_stage import VQVAEStage

    s1 = _run_stage(VQVAEStage(cfg, info), fit, val, out / "vqvae", True, progress, args.force)
    s2 = _run_stage(PriorStage(cfg, info, s1["best_path"]), fit, val, out / "prior", True, progress, args.force)
    p = cfg.prior
    final, select = s2["best_path"], p.select
    if _has_reducer_section(args):  # stage 3: the learned reducer, scored beside the config's selections
        final = _run_reducer(cfg, s2["best_path"], out / "reducer", True, progress, args.force)["best_path"]
        learned = ["learned"] + (["learned-scene"] if cfg.reducer.scene else [])
        if select != "none":
            select = ",".join(dict.fromkeys(select.split(",") + learned))
    if args.no_test:
        print(f"trained; no test evaluation (--no-test): the forecaster is {final}")
        return 0
    results = checkpoint_results(
        final, dataset=cfg.data.dataset, split="test", data_dir=cfg.data.data_dir,
        val_fraction=cfg.data.val_fraction, split_seed=cfg.data.split_seed, k=p.k, samples=p.samples,
        select=select, steps=args.steps or p.sample_steps or p.steps, limit=args.eval_limit, seed=cfg.train.seed,
        device=cfg.train.device, progress=progress,
    )
    # prior.select may name several selections of one draw: the first goes to results.json,
    # each other one to results_<select>.json
    runs = results if isinstance(results, list) else [results]
    for i, r in enumerate(runs):
        print(r.table())
        name = "results.json" if i == 0 else f"results_{r.extra['params']['select']}.json"
        print(f"results written to {r.to_json(out / name)}")
    print(runs[0].summary)
    return 0


# --------------------------------------------------------------------------- predict / plot


@command("predict", "forecast one's own tracks: CSV (frame, agent_id, x, y[, scene]) in, CSV out")
def _build_predict(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", required=True, help="stage-2 checkpoint, run folder or shipped name")
    p.add_argument("--input", "-i", required=True, type=_tracks_input,
                   help="tracks CSV, or example:NAME for a CSV bundled with lrvq (example:sdd_nexus_3)")
    p.add_argument("--output", "-o", required=True, help="forecasts CSV (one row per agent, sample, step)")
    p.add_argument("--k", type=_positive_int, default=20)
    p.add_argument("--samples", type=_positive_int, default=None, help="guesses N per agent (default: the model's)")
    p.add_argument("--select", default=None, type=_select,
                   help="N -> K: kmeans (per agent), kmeans-scene, medoid-scene, uniform, learned, learned-scene, "
                        "none (N = K); default: the model's (learned where validation chose it, else kmeans); "
                        "the output's coherent column says whether rows with one sample index form one scene future")
    p.add_argument("--steps", type=_positive_int, default=None, help="reverse diffusion steps")
    _add_sampler_flags(p)
    p.add_argument("--frame-step", type=_positive_int, default=None,
                   help="frames between two steps (default: the smallest gap within a track)")
    p.add_argument("--unit", default="m", help="the CSV's unit, which should be the model's (default: m; px for SDD's "
                                               "pixel tracks, as the bundled example:sdd_nexus_3)")
    p.add_argument("--all-windows", action="store_true", help="forecast from every window, not only each scene's latest")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run_predict)


def _tracks_input(text: str) -> str:
    """``example:NAME`` -> the bundled example's path (it is explicit: no file name falls back to it)."""
    if text.startswith("example:"):
        from lrvq.resources import example_file

        try:
            return str(example_file(text.removeprefix("example:")))
        except FileNotFoundError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    return text


def _run_predict(args: argparse.Namespace) -> int:
    import lrvq
    from lrvq.evaluation.predict import forecast_csv
    from lrvq.files import check_output
    from lrvq.checkpoints import checkpoint_files, resolve_checkpoint

    inputs = checkpoint_files(resolve_checkpoint(args.checkpoint))
    check_output(args.output, inputs=[args.input, *inputs])

    forecaster = lrvq.load(args.checkpoint, **_sampler_overrides(args))
    model = forecaster.model
    samples, select = forecaster.sampler_defaults(args.samples, args.select, args.k)
    table = forecast_csv(model, args.input, args.output, args.k, samples, select, args.steps,
                         args.seed, args.all_windows, args.frame_step, progress=not args.no_progress,
                         inputs=inputs, unit=forecaster.unit, csv_unit=args.unit)
    agents = table.groupby(["scene", "agent_id", "obs_end_frame"]).ngroups
    skipped = len(table.attrs.get("skipped", ()))
    print(f"{len(table)} rows ({agents} agent-windows x {args.k} samples x {model.vqvae.future_len} steps) -> {args.output}"
          + (f"; {skipped} agent(s) skipped (see the warning above)" if skipped else ""))
    return 0


@command("plot", "PNG of a scene's past, true future and K forecasts, or learning curves of runs")
def _build_plot(p: argparse.ArgumentParser) -> None:
    add_data_arguments(p, split="test", required=False)
    p.add_argument("--checkpoint", help="stage-2 checkpoint, run folder or shipped name (scene plot)")
    p.add_argument("--scene", type=int, nargs="+", default=[0], help="scene index(es) in the split")
    p.add_argument("--log", nargs="+", metavar="LABEL=LOG.jsonl", help="learning curves instead of a scene")
    p.add_argument("--metric", nargs="+", metavar="KEY", default=(),
                   help="with --log: the validation keys to draw (default: val_recon_ade, val_loss; e.g. "
                        "val_acc_masked, which unlike val_loss does not change scale with prior.aux_weight)")
    p.add_argument("--chain", action="store_true",
                   help="with --log: the logs are one training continued (a run, then its restarts with --init, "
                        "in order); each log's epochs are counted on from the end of the one before")
    p.add_argument("--k", type=_positive_int, default=20)
    p.add_argument("--samples", type=_positive_int, default=None, help="guesses N per agent (default: the model's)")
    p.add_argument("--select", default=None, type=_select, help="N -> K (default: the model's)")
    p.add_argument("--steps", type=_positive_int, default=None)
    _add_sampler_flags(p)
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--agent", type=int, default=None, metavar="ID",
                   help="zoom on one agent of the scene (its number on the plot, 0..A-1)")
    p.add_argument("--modes", action="store_true",
                   help="the K joint scene forecasts as small multiples (a scene-coherent --select: "
                        "kmeans-scene, medoid-scene, uniform, none)")
    p.add_argument("--gif", action="store_true", help="an animated GIF of past then future over time, not a PNG")
    p.add_argument("--output", "-o", required=True,
                   help="PNG (GIF with --gif) path (several scenes: _<index> is added)")
    p.set_defaults(func=_run_plot)


def _log_spec(item: str) -> tuple[str, str]:
    """``LABEL=LOG.jsonl`` as (label, path), or a bare path labelled by its run folder. A label
    may hold "=" itself ("lr=1e-3=run/log.jsonl"): the path is what follows the first "=" after
    which an existing file is named (else the first "=", and reading it names the missing file)."""
    from pathlib import Path

    if "=" not in item or Path(item).is_file():
        return Path(item).parent.name, item
    for i, ch in enumerate(item):
        if ch == "=" and Path(item[i + 1:]).is_file():
            return item[:i], item[i + 1:]
    label, log = item.split("=", 1)
    return label, log


def _run_plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    import torch

    from lrvq.evaluation import plots
    from lrvq.files import check_output

    from lrvq.data import dataset_files

    if args.gif:
        out = Path(args.output)
        if out.suffix.lower() not in ("", ".gif"):
            raise UsageError(f"--gif writes a GIF: give an output ending in .gif, not {out.name}")
        args.output = str(out if out.suffix else out.with_name(out.name + ".gif"))
    else:
        args.output = str(plots.png_path(args.output))
    twice = sorted({i for i in args.scene if args.scene.count(i) > 1})
    if twice:
        raise UsageError(f"--scene names scene {twice[0]} more than once; give each scene once")
    specs = [_log_spec(item) for item in args.log or []]
    inputs = [log for _, log in specs] + (dataset_files(args.dataset, args.data_dir) if args.dataset else [])
    if args.checkpoint:
        from lrvq.checkpoints import checkpoint_files, resolve_checkpoint

        inputs += checkpoint_files(resolve_checkpoint(args.checkpoint))
    check_output(args.output, inputs=inputs)
    formats = plots.image_formats()
    if Path(args.output).suffix.lower().lstrip(".") not in formats:
        raise UsageError(f"plot writes an image: give an output ending in .png (or "
                         f"{', '.join('.' + f for f in sorted(formats) if f != 'png')}), not {Path(args.output).name}")
    if specs:
        labels = [label for label, _ in specs]
        twice = sorted({label for label in labels if labels.count(label) > 1})
        if twice:
            raise UsageError(f"--log: more than one log labelled {', '.join(map(repr, twice))}; give each its own LABEL=")
        print(f"learning curves -> {plots.plot_curves(dict(specs), args.output, tuple(args.metric), args.chain)}")
        return 0
    if args.metric or args.chain:
        raise UsageError(f"{'--metric' if args.metric else '--chain'} is for learning curves: give --log as well")
    if not args.checkpoint:
        raise UsageError("plot needs --checkpoint (a scene plot) or --log (learning curves)")
    import lrvq
    from lrvq.evaluation.model_report import load_split
    from lrvq.sampling import is_scene_coherent

    if args.modes and (args.gif or args.agent is not None):
        raise UsageError("--modes draws the whole scene as small multiples: without --gif or --agent")
    forecaster = lrvq.load(args.checkpoint, **_sampler_overrides(args))
    args.samples, args.select = forecaster.sampler_defaults(args.samples, args.select, args.k)
    if args.modes and not is_scene_coherent(args.select):
        raise UsageError(f"--modes draws joint scene forecasts: --select {args.select} is not scene-coherent "
                         "(use kmeans-scene, learned-scene, medoid-scene, uniform or none)")
    _say(f"reading the {args.split} split", True)
    dataset, scenes = load_split(forecaster.meta, args.dataset, args.split, args.data_dir, args.val_fraction,
                                 args.split_seed, None, args.allow_other_dataset, args.checkpoint, args.val_by)
    bad = [i for i in args.scene if not 0 <= i < len(scenes)]
    if bad:
        raise UsageError(f"scene index {bad[0]} is outside 0..{len(scenes) - 1} of {dataset}/{scenes.split}")
    batch = scenes.scenes.select(torch.tensor(args.scene))
    if args.agent is not None:
        few = int(batch.agent_mask.sum(1).min())
        if not 0 <= args.agent < few:
            raise UsageError(f"--agent {args.agent}: the scene's agents are numbered 0..{few - 1}")
    _say(f"sampling {args.samples if args.select != 'none' else args.k} futures for {len(args.scene)} scene(s), "
         f"{args.select} -> {args.k}", True)
    pred = forecaster.predict(batch, args.k, args.samples, args.select, args.steps, args.seed,
                              batch_size=len(args.scene)).positions
    out = Path(args.output)
    for j, i in enumerate(args.scene):
        path = out if len(args.scene) == 1 else out.with_name(f"{out.stem}_{i}{out.suffix}")
        title = f"{dataset} {scenes.split} scene {i}: {args.k} forecasts ({args.select} of {args.samples})"
        if args.agent is not None:
            title += f", agent {args.agent}"
        _say(f"drawing scene {i}", True)
        draw = plots.animate_scene if args.gif else plots.plot_scene
        kwargs = {} if args.gif else {"modes": args.modes}
        draw(batch.past[j], batch.future[j], pred[j], batch.agent_mask[j], dataset, path, title,
             unit=scenes.info.unit, agent=args.agent, **kwargs)
        print(f"scene {i} -> {path}")
        if args.agent is None and not args.modes and plots.spread_out(batch.past[j], batch.future[j], batch.agent_mask[j]):
            print(f"lrvq: scene {i}'s agents are far apart for their motion: --agent ID zooms on one "
                  "(IDs as on the plot)", file=sys.stderr)
    return 0


@command("export", "copy a checkpoint's weights for shipping (float16 by default, no optimizer state)")
def _build_export(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", help="a .safetensors file, a run folder or a shipped name")
    p.add_argument("output", help="target .safetensors file (e.g. src/lrvq/weights/<name>.safetensors in a checkout)")
    p.add_argument("--float32", action="store_true", help="keep float32 weights (twice the size)")
    p.add_argument("--stage", choices=("vqvae", "prior"),
                   help="vqvae: write only the stage 1 (VQ-VAE) of a forecaster file, for `lrvq train prior --vqvae`")
    p.set_defaults(func=_run_export)


def _run_export(args: argparse.Namespace) -> int:
    from lrvq.checkpoints import export_checkpoint

    out = export_checkpoint(args.checkpoint, args.output, half=not args.float32, stage=args.stage)
    print(f"{out}: {out.stat().st_size / 1e6:.2f} MB")
    return 0


# --------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    from lrvq import __version__

    parser = _Parser(prog="lrvq", description="Trajectory forecasting with LRVQ.")
    parser.add_argument("--version", action="version", version=f"lrvq {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (help_text, builder) in COMMANDS.items():
        builder(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        # "lrvq train vqvae --config c.yaml train.epochs=5": overrides may follow options
        overrides = [e for e in extra if "=" in e and not e.startswith("-")]
        if len(overrides) < len(extra) or not hasattr(args, "overrides"):
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        args.overrides = list(args.overrides) + overrides
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return int(args.func(args) or 0)
    except _user_errors() as e:
        if os.environ.get("LRVQ_DEBUG"):
            raise
        message = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
        print(f"lrvq: error: {message}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. ``lrvq data info sdd | head``: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as e:
        if e.errno not in _OS_USER_ERRNOS or os.environ.get("LRVQ_DEBUG"):
            raise
        where = f"{e.filename}: " if e.filename else ""
        print(f"lrvq: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lrvq: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("lrvq: terminated", file=sys.stderr)
        return 143
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
