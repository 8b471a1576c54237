"""Pictures: one scene's past, true future and K forecasts; learning curves from log.jsonl.

A scene figure is framed on its agents (equal aspect, a margin), labelled with the data's unit,
carries a scale bar and a legend whose entries are the colours drawn; the true future is drawn
above the forecast fan. Sports scenes get their playing surface under the tracks (an NBA court of
94 x 50 ft, an NFL field of 120 x 53.3 yd, both in metres). SDD is in image pixels with y pointing
down, so its y axis is inverted to look like the video, and its label says so. For scene-coherent
selections :func:`modes_figure` draws the K joint scene futures as small multiples;
:func:`animate_scene` writes a GIF of past then future over time.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import matplotlib.patheffects as pe  # noqa: E402
from matplotlib.legend_handler import HandlerTuple  # noqa: E402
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


def y_down(dataset: str) -> bool:
    """Whether a dataset's coordinates are image pixels with y pointing down (SDD)."""
    return dataset.split(":")[0] == "sdd"


def axis_labels(unit: str, image_coords: bool) -> tuple[str, str]:
    """``("x (px)", "y (px, pointing down: image rows)")``: the unit, and an inverted y said so."""
    return f"x ({unit})", f"y ({unit}, pointing down: image rows)" if image_coords else f"y ({unit})"


def frame_limits(points: np.ndarray, margin: float = 0.12, min_span: float = 0.0) -> tuple[tuple, tuple]:
    """``((x0, x1), (y0, y1))`` holding every finite point of ``points`` (..., 2), widened by
    ``margin`` of the larger span on each side and to a square-ish frame of at least ``min_span``."""
    pts = np.asarray(points, float).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(1)]
    if not len(pts):
        return (0.0, 1.0), (0.0, 1.0)
    lo, hi = pts.min(0), pts.max(0)
    span = max(float((hi - lo).max()), min_span, 1e-9)
    centre, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, span * 0.25) + margin * span
    return (centre[0] - half[0], centre[0] + half[0]), (centre[1] - half[1], centre[1] + half[1])


def spread_out(past, future, agent_mask, ratio: float = 8.0) -> bool:
    """Whether a scene's agents are so far apart that each is small on its frame: the scene's span is
    more than ``ratio`` times the largest span of one agent's past and future."""
    m = np.asarray(agent_mask, bool)
    tracks = np.concatenate([np.asarray(past, float)[m], np.asarray(future, float)[m]], axis=1)  # (A, T, 2)
    if len(tracks) < 2:
        return False
    one = np.ptp(tracks, axis=1).max()
    whole = np.ptp(tracks.reshape(-1, 2), axis=0).max()
    return bool(whole > ratio * max(one, 1e-9))


def nice_length(span: float) -> float:
    """A round length (1, 2 or 5 times a power of ten) near a fifth of ``span``."""
    target = max(span, 1e-9) / 5
    power = 10 ** np.floor(np.log10(target))
    return float(min((m * power for m in (1, 2, 5, 10)), key=lambda v: abs(v - target)))


def _scale_bar(ax, unit: str) -> None:
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    x0, x1 = ax.get_xlim()
    length = nice_length(abs(x1 - x0))
    label = f"{length:g} {unit}"
    bar = AnchoredSizeBar(ax.transData, length, label, "lower right", pad=0.4, color="k", frameon=True,
                          size_vertical=0, fontproperties={"size": 8})
    bar.patch.set_alpha(0.8)
    bar.set_gid("scale bar")
    ax.add_artist(bar)


def _surface(ax, dataset: str) -> None:
    if dataset.startswith("nba"):
        _nba_court(ax)
    elif dataset.startswith("nfl"):
        _nfl_field(ax)


COLOURS = plt.cm.tab10.colors


def _agents(agent_mask, agent: int | None) -> np.ndarray:
    """The real agents' slots, or the one ``agent`` (its slot among the scene's agents)."""
    real = np.flatnonzero(np.asarray(agent_mask, bool))
    if agent is None:
        return real
    if not 0 <= agent < len(real):
        raise ValueError(f"agent {agent} is not in this scene (its agents are 0..{len(real) - 1})")
    return real[[agent]]


def draw_scene(ax, past, future, predictions, agent_mask, dataset: str, unit: str, *, agent: int | None = None,
               sample: int | None = None, legend: bool = True, ids: bool = True, scale_bar: bool = True) -> dict:
    """Draw one scene on ``ax``: each real agent's past (thick, dots), its K forecasts (thin, its
    colour) and its true future (black dashed, drawn above the forecasts); ``future`` may be None.
    ``sample``: only that forecast (one joint scene future). Frames the axes on the agents drawn.
    Returns the artists by kind (``{"past": [...], "forecast": [...], "truth": [...]}``)."""
    past, predictions = np.asarray(past, float), np.asarray(predictions, float)
    future = None if future is None else np.asarray(future, float)
    _surface(ax, dataset)
    drawn = {"past": [], "forecast": [], "truth": []}
    slots = _agents(agent_mask, agent)
    real = list(np.flatnonzero(np.asarray(agent_mask, bool)))
    ks = range(predictions.shape[1]) if sample is None else [sample]
    alpha = 0.35 if len(ks) > 5 else 0.8
    points = []
    for a in slots:
        c = COLOURS[real.index(a) % len(COLOURS)]
        for k in ks:
            track = np.concatenate([past[a, -1:], predictions[a, k]])
            drawn["forecast"] += ax.plot(track[:, 0], track[:, 1], color=c, lw=1.0, alpha=alpha, zorder=2)
            points.append(track)
        drawn["past"] += ax.plot(past[a, :, 0], past[a, :, 1], color=c, lw=2.4, marker="o", ms=3, zorder=3)
        points.append(past[a])
        if future is not None:
            truth = np.concatenate([past[a, -1:], future[a]])
            drawn["truth"] += ax.plot(truth[:, 0], truth[:, 1], color="k", lw=1.6, ls="--", zorder=4,
                                      path_effects=[pe.Stroke(linewidth=3.2, foreground="w"), pe.Normal()])
            points.append(truth)
        if ids:
            ax.annotate(str(real.index(a)), past[a, -1], xytext=(4, 4), textcoords="offset points", color=c,
                        fontsize=8, fontweight="bold", zorder=5)
    (x0, x1), (y0, y1) = frame_limits(np.concatenate(points))
    ax.set_xlim(x0, x1)
    ax.set_ylim((y1, y0) if y_down(dataset) else (y0, y1))
    ax.set_aspect("equal", adjustable="box")
    xl, yl = axis_labels(unit, y_down(dataset))
    ax.set_xlabel(xl, fontsize=8)
    ax.set_ylabel(yl, fontsize=8)
    ax.tick_params(labelsize=7)
    if scale_bar:
        _scale_bar(ax, unit)
    if legend:
        first = slice(0, 6)  # one short line per agent colour in each entry
        handles = [tuple(drawn["past"][first]), tuple(drawn["forecast"][:: len(ks)][first])]
        labels = ["past (each agent its colour)", f"{len(ks)} forecast{'s' if len(ks) > 1 else ''}"]
        if drawn["truth"]:
            handles.append(drawn["truth"][0])
            labels.append("true future")
        ax.legend(handles, labels, handler_map={tuple: HandlerTuple(ndivide=None, pad=0)}, loc="upper left",
                  fontsize=7, framealpha=0.85)
    return drawn


def scene_figure(past, future, predictions, agent_mask, dataset: str, unit: str | None = None, title: str = "",
                 agent: int | None = None):
    """A figure of one scene (see :func:`draw_scene`): framed on its agents (or on ``agent``)."""
    unit = unit or ("px" if y_down(dataset) else "m")
    fig, ax = plt.subplots(figsize=(7, 6))
    draw_scene(ax, past, future, predictions, agent_mask, dataset, unit, agent=agent)
    ax.set_title(title, fontsize=9)
    _fit_figure(fig, ax)
    return fig


def _fit_figure(fig, ax, width: float = 7.0) -> None:
    """Give the figure the frame's shape (equal aspect), so the axes fill it instead of floating in
    blank margins."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    ratio = min(max(abs(y1 - y0) / max(abs(x1 - x0), 1e-9), 0.45), 1.6)
    fig.set_size_inches(width, width * ratio + 0.9)


def joint_errors(past, future, predictions, agent_mask) -> np.ndarray:
    """(K,) each joint sample's mean ADE over the scene's real agents."""
    m = np.asarray(agent_mask, bool)
    err = np.linalg.norm(np.asarray(predictions, float)[m] - np.asarray(future, float)[m][:, None], axis=-1)
    return err.mean(-1).mean(0)


def modes_figure(past, future, predictions, agent_mask, dataset: str, unit: str | None = None, title: str = "",
                 max_modes: int = 20):
    """Small multiples: each of the K joint scene forecasts (sample k of every agent, one scene
    future; for scene-coherent selections) in its own panel on one shared frame, titled with its
    scene-mean ADE when the truth is known; the best one framed in red."""
    unit = unit or ("px" if y_down(dataset) else "m")
    predictions = np.asarray(predictions, float)
    K = min(predictions.shape[1], max_modes)
    cols = min(5, K)
    rows = -(-K // cols)
    m = np.asarray(agent_mask, bool)
    pts = [np.asarray(past, float)[m], predictions[m][:, :K].reshape(-1, predictions.shape[-2], 2)]
    if future is not None:
        pts.append(np.asarray(future, float)[m])
    (x0, x1), (y0, y1) = frame_limits(np.concatenate([p.reshape(-1, 2) for p in pts]))
    ratio = min(max((y1 - y0) / (x1 - x0), 0.45), 1.6)
    fig, axes = plt.subplots(rows, cols, figsize=(2.7 * cols, (2.7 * ratio + 0.5) * rows + 0.6), squeeze=False)
    errors = joint_errors(past, future, predictions, agent_mask) if future is not None else None
    best = int(np.argmin(errors[:K])) if errors is not None else None
    for k, ax in enumerate(axes.flat):
        if k >= K:
            ax.set_axis_off()
            continue
        draw_scene(ax, past, future, predictions, agent_mask, dataset, unit, sample=k, legend=False,
                   ids=False, scale_bar=k == 0)
        ax.set_xlim(x0, x1)
        ax.set_ylim((y1, y0) if y_down(dataset) else (y0, y1))
        ax.set_title(f"mode {k}" + (f": {errors[k]:.2f} {unit}" if errors is not None else ""), fontsize=8,
                     color="C3" if k == best else "k")
        if k == best:
            for side in ax.spines.values():
                side.set(color="C3", lw=2)
        if k % cols:
            ax.set_ylabel("")
        if k < K - cols:
            ax.set_xlabel("")
    fig.suptitle((title + "\n" if title else "") + "each panel: one joint scene future (sample k of every agent)"
                 + ("; title: its mean ADE over the agents, best in red" if errors is not None else ""), fontsize=9)
    return fig


def plot_scene(past, future, predictions, agent_mask, dataset: str, path: str | Path, title: str = "",
               unit: str | None = None, agent: int | None = None, modes: bool = False) -> Path:
    """past (A, Tp, 2), future (A, T, 2) or None, predictions (A, K, T, 2), agent_mask (A,) -> PNG.
    ``modes``: the K joint scene forecasts as small multiples (:func:`modes_figure`)."""
    if modes:
        fig = modes_figure(past, future, predictions, agent_mask, dataset, unit, title)
    else:
        fig = scene_figure(past, future, predictions, agent_mask, dataset, unit, title, agent)
    return _save(fig, path)


def animate_scene(past, future, predictions, agent_mask, dataset: str, path: str | Path, title: str = "",
                  unit: str | None = None, agent: int | None = None, fps: int = 4) -> Path:
    """A GIF of the scene over time: the past drawn step by step, then the forecasts and the true
    future growing together, one frame per time step (matplotlib.animation, PillowWriter)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    past, predictions = np.asarray(past, float), np.asarray(predictions, float)
    future = None if future is None else np.asarray(future, float)
    unit = unit or ("px" if y_down(dataset) else "m")
    fig, ax = plt.subplots(figsize=(6, 5.2))
    drawn = draw_scene(ax, past, future, predictions, agent_mask, dataset, unit, agent=agent)
    _fit_figure(fig, ax, 6.0)
    slots = _agents(agent_mask, agent)
    K, Tp, T = predictions.shape[1], past.shape[1], predictions.shape[2]
    step_title = ax.set_title(title, fontsize=9)

    def update(frame: int):
        t_past = min(frame + 1, Tp)
        t_future = max(frame + 1 - Tp, 0)
        for i, a in enumerate(slots):
            drawn["past"][i].set_data(past[a, :t_past, 0], past[a, :t_past, 1])
            for k in range(K):
                track = np.concatenate([past[a, -1:], predictions[a, k, :t_future]])
                drawn["forecast"][i * K + k].set_data(track[:, 0], track[:, 1])
            if drawn["truth"]:
                truth = np.concatenate([past[a, -1:], future[a, :t_future]])
                drawn["truth"][i].set_data(truth[:, 0], truth[:, 1])
        phase = f"past, step {t_past}/{Tp}" if t_future == 0 else f"future, step {t_future}/{T}"
        step_title.set_text((title + "\n" if title else "") + phase)
        return []

    anim = FuncAnimation(fig, update, frames=Tp + T, blit=False)
    fig.tight_layout()
    path = Path(path)
    path = path if path.suffix else path.with_name(path.name + ".gif")
    def write(tmp: str) -> None:  # Pillow picks the format from the name: save as .gif, then move the bytes
        import shutil
        import tempfile

        with tempfile.TemporaryDirectory() as folder:
            gif = Path(folder) / "scene.gif"
            anim.save(gif, writer=PillowWriter(fps=fps), dpi=80)
            shutil.copyfile(gif, tmp)

    try:
        atomic_write(path, write)
    finally:
        plt.close(fig)
    return path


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


def image_formats() -> set[str]:
    """The file suffixes matplotlib can write a figure as (png, pdf, svg, ...)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return set(FigureCanvasAgg(Figure()).get_supported_filetypes())


def save_figure(fig, path: str | Path) -> Path:
    """Write ``fig`` (PNG unless the suffix says otherwise) safely and close it: the written path."""
    return _save(fig, path)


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
