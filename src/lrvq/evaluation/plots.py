"""Pictures: one scene's past, true future and K forecasts; learning curves from log.jsonl.

Sports scenes get their playing surface drawn under the tracks (an NBA court of 94 x 50 ft, an
NFL field of 120 x 53.3 yd, both in metres). SDD is in image pixels with y pointing down, so
its y axis is inverted to look like the video.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Arc, Circle, Rectangle  # noqa: E402

from lrvq.files import atomic_write  # noqa: E402

FT = 28 / 94  # LED's "metres" per foot on the NBA court
YD = 0.9144


def _nba_court(ax) -> None:
    kw = dict(fill=False, color="0.6", lw=1)
    L, W = 94 * FT, 50 * FT
    ax.add_patch(Rectangle((0, 0), L, W, **kw))
    ax.plot([L / 2, L / 2], [0, W], color="0.6", lw=1)
    ax.add_patch(Circle((L / 2, W / 2), 6 * FT, **kw))
    for x0, sign in ((0, 1), (L, -1)):
        hoop = (x0 + sign * 5.25 * FT, W / 2)
        ax.add_patch(Circle(hoop, 0.75 * FT, **kw))
        ax.add_patch(Rectangle((x0 if sign > 0 else x0 - 19 * FT, W / 2 - 8 * FT), 19 * FT, 16 * FT, **kw))
        theta = (-68, 68) if sign > 0 else (112, 248)
        ax.add_patch(Arc(hoop, 47.5 * FT, 47.5 * FT, theta1=theta[0], theta2=theta[1], **kw))


def _nfl_field(ax) -> None:
    ax.add_patch(Rectangle((0, 0), 120 * YD, 53.3 * YD, fill=True, color="#e8f3e8", zorder=0))
    for yard in range(10, 111, 10):
        ax.plot([yard * YD] * 2, [0, 53.3 * YD], color="0.7", lw=0.8, zorder=0)
    for end in (0, 110):
        ax.add_patch(Rectangle((end * YD, 0), 10 * YD, 53.3 * YD, fill=True, color="#d5e8d5", zorder=0))


def plot_scene(past, future, predictions, agent_mask, dataset: str, path: str | Path, title: str = "") -> Path:
    """past (A, Tp, 2), future (A, T, 2), predictions (A, K, T, 2), agent_mask (A,) -> PNG."""
    past, future, predictions = (np.asarray(x) for x in (past, future, predictions))
    mask = np.asarray(agent_mask, bool)
    fig, ax = plt.subplots(figsize=(7, 6) if not dataset.startswith(("nba", "nfl")) else (10, 5.5))
    if dataset.startswith("nba"):
        _nba_court(ax)
    elif dataset.startswith("nfl"):
        _nfl_field(ax)
    colors = plt.cm.tab20(np.linspace(0, 1, max(int(mask.sum()), 1)))
    for i, a in enumerate(np.flatnonzero(mask)):
        c = colors[i % len(colors)]
        for k in range(predictions.shape[1]):
            track = np.concatenate([past[a, -1:], predictions[a, k]])
            ax.plot(track[:, 0], track[:, 1], color=c, lw=0.8, alpha=0.45)
        ax.plot(past[a, :, 0], past[a, :, 1], color=c, lw=2.2, marker="o", ms=2.5)
        truth = np.concatenate([past[a, -1:], future[a]])
        ax.plot(truth[:, 0], truth[:, 1], color="k", lw=1.4, ls="--")
    ax.plot([], [], color="0.3", lw=2.2, marker="o", ms=2.5, label="past")
    ax.plot([], [], color="k", lw=1.4, ls="--", label="true future")
    ax.plot([], [], color="0.3", lw=0.8, alpha=0.6, label=f"{predictions.shape[1]} forecasts")
    ax.legend(loc="best", fontsize=8)
    ax.set_aspect("equal")
    if dataset == "sdd":
        ax.invert_yaxis()
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def plot_curves(logs: dict[str, str | Path], path: str | Path, keys: tuple[str, ...] = (),
                chain: bool = False) -> Path:
    """Learning curves of one or more runs (label -> log.jsonl): train loss and validation score.

    ``keys``: the validation fields to draw (default: ``val_recon_ade`` and ``val_loss``, those a
    log has); a log holding none of the keys asked for is an error naming the keys it has.
    ``chain``: the logs are one training continued (a run, then its restarts with ``--init``, in
    order): each log's epochs are counted on from the last epoch of the one before, so a restart
    is drawn after the run it started from instead of over it from epoch 1."""
    runs = {label: (log, _read_log(log)) for label, log in logs.items()}  # every log checked before drawing
    for log, rows in runs.values():
        if keys and not any(k in r for r in rows for k in keys):
            have = sorted({k for r in rows for k in r if k.startswith("val")})
            raise ValueError(f"{log}: no {' or '.join(keys)} in this log (its validation keys: {', '.join(have) or 'none'})")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    starts = _chain_starts(runs) if chain else [0] * len(runs)
    for start, (label, (_, rows)) in zip(starts, runs.items()):
        axes[0].plot([r["epoch"] + start for r in rows], [r["train_loss"] for r in rows], label=label)
        val_keys = keys or tuple(k for k in ("val_recon_ade", "val_loss") if any(k in r for r in rows))
        for key in val_keys:
            pts = [(r["epoch"] + start, r[key]) for r in rows if key in r]
            if pts:
                axes[1].plot(*zip(*pts), marker=".", label=f"{label} {key}")
    for boundary in starts[1:] if chain else ():
        for ax in axes:
            ax.axvline(boundary, color="grey", lw=0.6, ls=":")
    axes[0].set(xlabel="epoch" + (" (each log continues the one before)" if chain else ""),
                ylabel="training loss", yscale="log")
    axes[1].set(xlabel="epoch", ylabel="validation")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, path)


def _chain_starts(runs: dict) -> list[int]:
    """The epoch after which each log of a chain starts (0 for the first)."""
    starts, offset = [], 0
    for _, rows in runs.values():
        starts.append(offset)
        offset += max(r["epoch"] for r in rows)
    return starts


def _read_log(log: str | Path) -> list[dict]:
    """The records of a ``log.jsonl``; a bad line is an error naming file and line."""
    log = Path(log)
    if not log.is_file():
        raise FileNotFoundError(f"log {log} not found" + (" (it is a directory)" if log.is_dir() else ""))
    rows = []
    for n, line in enumerate(log.read_text().splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise ValueError(f"{log}: line {n}: not valid JSON ({e.msg})") from None
    if not rows or not all("epoch" in r and "train_loss" in r for r in rows):
        raise ValueError(f"{log}: not an lrvq training log (expected lines with epoch and train_loss)")
    return rows


def png_path(path: str | Path) -> Path:
    """The file a figure is written to: ``path`` with ``.png`` added when it has no suffix
    (matplotlib would add it silently, and the printed path would not exist)."""
    path = Path(path)
    return path if path.suffix else path.with_name(path.name + ".png")


def _save(fig, path: str | Path) -> Path:
    """Write the figure through the safe atomic writer; the format follows the suffix."""
    fig.tight_layout()
    path = png_path(path)
    fmt = path.suffix[1:].lower()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format=fmt))
    finally:
        plt.close(fig)
    return path
