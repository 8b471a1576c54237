"""The ``lrvq`` console command.

Subcommands are registered with :func:`command`: a decorated *builder* receives its own
``argparse`` parser, adds its arguments and sets ``func`` (the handler, called with the parsed
namespace, returning an exit code). Adding ``train``/``predict``/``plot``/``fit`` later is one
decorated builder each; heavy work (reading data, models) stays inside handlers.

User errors (bad data, bad arguments) print one ``lrvq: error: ...`` line on stderr and exit
with code 2; set ``LRVQ_DEBUG=1`` to get the traceback instead.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, Callable, Sequence

Builder = Callable[[argparse.ArgumentParser], None]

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


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (exit code 2, no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _user_errors() -> tuple[type[BaseException], ...]:
    errors: list[type[BaseException]] = [UsageError, ValueError, FileNotFoundError, KeyError]
    try:
        from lrvq.data import DataError

        errors.insert(0, DataError)
    except ImportError:
        pass
    return tuple(errors)


def add_data_arguments(parser: argparse.ArgumentParser, split: str | None = "test") -> None:
    """Options every data-reading command shares."""
    parser.add_argument("--dataset", "-d", required=True,
                        help="sdd, nba, nba-cle, nfl, ethucy:<scene> or csv:<path>")
    if split is not None:
        parser.add_argument("--split", default=split, choices=("train", "val", "fit", "test"),
                            help=f"split to use (default: {split})")
    parser.add_argument("--data-dir", default=None,
                        help="data folder (default: $LRVQ_DATA or ../shared/data)")
    parser.add_argument("--val-fraction", type=float, default=0.1,
                        help="fraction of train scenes held out as val (default: 0.1)")
    parser.add_argument("--split-seed", type=int, default=0,
                        help="seed of the train/val split (default: 0)")


def _load(args: argparse.Namespace, split: str):
    from lrvq.data import load_dataset

    return load_dataset(args.dataset, split, data_dir=args.data_dir,
                        val_fraction=args.val_fraction, split_seed=args.split_seed)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


_positive_int.__name__ = "positive int"  # argparse names the type in its messages


# --------------------------------------------------------------------------- evaluate


@command("evaluate", "evaluate a method on a split: print the table, optionally save JSON")
def _build_evaluate(p: argparse.ArgumentParser) -> None:
    from lrvq.evaluation.baselines import BASELINES

    add_data_arguments(p, split="test")
    p.add_argument("--method", "-m", required=True, choices=sorted(BASELINES),
                   help="cv: constant velocity (one sample); cv-sampled: K perturbed samples, "
                        "noise fitted on the 'fit' split")
    p.add_argument("--k", type=_positive_int, default=20,
                   help="samples per agent (default: 20; cv always uses 1)")
    p.add_argument("--output", "-o", default=None, help="write the results JSON here")
    p.add_argument("--seed", type=int, default=0, help="sampling seed (default: 0)")
    p.add_argument("--batch-size", type=_positive_int, default=256,
                   help="scenes per batch (default: 256)")
    p.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_run_evaluate)


def _run_evaluate(args: argparse.Namespace) -> int:
    from lrvq.evaluation.baselines import get_baseline
    from lrvq.evaluation.report import evaluate_predictor, format_table, write_json

    predictor = get_baseline(args.method)
    k = args.k if predictor.stochastic else 1
    extra: dict[str, Any] = {"val_fraction": args.val_fraction, "split_seed": args.split_seed}
    if predictor.stochastic:
        # Hyper-parameters only ever see train minus validation.
        predictor.fit(_load(args, "fit"), k=k, seed=args.seed)
    extra["params"] = predictor.params()
    sceneset = _load(args, args.split)
    results = evaluate_predictor(
        predictor, sceneset, k, dataset=args.dataset, method=args.method,
        batch_size=args.batch_size, seed=args.seed, device=args.device,
        progress=not args.no_progress, extra=extra,
    )
    print(format_table(results))
    if args.output:
        path = write_json(results, args.output)
        print(f"results written to {path}")
    return 0


# --------------------------------------------------------------------------- data


@command("data", "inspect datasets")
def _build_data(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="data_command", metavar="{info}", parser_class=_Parser)
    sub.required = True
    info = sub.add_parser("info", help="counts and statistics of a dataset's splits")
    info.add_argument("dataset", help="sdd, nba, nba-cle, nfl, ethucy:<scene> or csv:<path>")
    info.add_argument("--split", default="all", choices=("all", "train", "val", "fit", "test"),
                      help="split to describe (default: all = train, val, test)")
    info.add_argument("--data-dir", default=None,
                      help="data folder (default: $LRVQ_DATA or ../shared/data)")
    info.add_argument("--val-fraction", type=float, default=0.1)
    info.add_argument("--split-seed", type=int, default=0)
    info.set_defaults(func=_run_data_info)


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
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    try:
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
    except KeyboardInterrupt:
        print("lrvq: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
