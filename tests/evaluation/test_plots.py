"""Plots: scene pictures (with court / field outlines) and learning curves, as PNG files."""

import json

import numpy as np
import pytest

from lrvq.evaluation.plots import plot_curves, plot_scene

PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(path):
    data = path.read_bytes()
    return data[:8] == PNG and len(data) > 1024


def _scene(seed=0, A=3, K=2, offset=(0.0, 0.0)):
    rng = np.random.default_rng(seed)
    past = np.cumsum(rng.normal(size=(A, 8, 2)), 1) + np.asarray(offset)
    future = past[:, -1:] + np.cumsum(rng.normal(size=(A, 12, 2)), 1)
    pred = future[:, None] + rng.normal(size=(A, K, 12, 2))
    mask = np.array([True] * (A - 1) + [False])
    return past, future, pred, mask


@pytest.mark.parametrize("dataset, offset", [("sdd", (500.0, 300.0)), ("nba-cle", (14.0, 7.0)), ("nfl", (50.0, 25.0))])
def test_plot_scene_writes_a_png(tmp_path, dataset, offset):
    past, future, pred, mask = _scene(offset=offset)
    path = plot_scene(past, future, pred, mask, dataset, tmp_path / "sub" / f"{dataset}.png", title=dataset)
    assert path == tmp_path / "sub" / f"{dataset}.png"
    assert _is_png(path)


def test_plot_scene_accepts_tensors(tmp_path):
    torch = pytest.importorskip("torch")
    past, future, pred, mask = (torch.as_tensor(x) for x in _scene())
    assert _is_png(plot_scene(past.float(), future.float(), pred.float(), mask, "csv:x", tmp_path / "t.png"))


def test_plot_curves_writes_a_png(tmp_path):
    logs = {}
    for name, key in (("vq", "val_recon_ade"), ("prior", "val_loss")):
        log = tmp_path / name / "log.jsonl"
        log.parent.mkdir()
        rows = [{"epoch": e, "train_loss": 1.0 / e, **({key: 2.0 / e} if e % 2 == 0 else {})} for e in range(1, 6)]
        log.write_text("".join(json.dumps(r) + "\n" for r in rows) + "\n")  # a trailing blank line
        logs[name] = log
    path = plot_curves(logs, tmp_path / "curves" / "c.png")
    assert _is_png(path)
    assert _is_png(plot_curves({"vq": logs["vq"]}, tmp_path / "k.png", keys=("val_recon_ade",)))


def test_plot_curves_chain_draws_each_restart_after_the_run_before(tmp_path, monkeypatch):
    """``chain``: a restart's epochs are counted on from the end of the log before it (a run of
    5 epochs, then a restart of 3: epochs 6-8), with a dotted line where it starts; without it
    both start at epoch 1."""
    import lrvq.evaluation.plots as plots

    logs = {}
    for name, n in (("run", 5), ("restart", 3)):
        log = tmp_path / name / "log.jsonl"
        log.parent.mkdir()
        log.write_text("".join(json.dumps({"epoch": e, "train_loss": 1.0 / e, "val_loss": 2.0 / e}) + "\n"
                               for e in range(1, n + 1)))
        logs[name] = log
    figures = []
    save = plots._save
    monkeypatch.setattr(plots, "_save", lambda fig, path: figures.append(fig) or save(fig, path))

    def xs(fig):
        return {line.get_label(): list(line.get_xdata()) for line in fig.axes[0].get_lines() if line.get_label() in logs}

    assert _is_png(plot_curves(logs, tmp_path / "chain.png", chain=True))
    assert xs(figures[-1]) == {"run": [1, 2, 3, 4, 5], "restart": [6, 7, 8]}
    assert [line.get_xdata()[0] for line in figures[-1].axes[1].get_lines() if line.get_linestyle() == ":"] == [5]
    plot_curves(logs, tmp_path / "flat.png")
    assert xs(figures[-1]) == {"run": [1, 2, 3, 4, 5], "restart": [1, 2, 3]}


# ----------------------------------------------------------------- the scene figure's contents

from matplotlib.colors import to_rgba  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from lrvq.evaluation import plots  # noqa: E402


def _far_padding(past, future, pred, mask):
    """The padded agent put 1e5 away: it must not be drawn nor framed."""
    past, future, pred = past.copy(), future.copy(), pred.copy()
    for x in (past, future, pred):
        x[~mask] = 1e5
    return past, future, pred, mask


def _contains(ax, points):
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    pts = np.asarray(points).reshape(-1, 2)
    return bool(((pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)).all())


def _colours(lines):
    return {to_rgba(line.get_color(), 1.0) for line in lines}


@pytest.mark.parametrize("dataset, unit", [("sdd", "px"), ("nfl", "m"), ("ethucy:eth", "m")])
def test_scene_figure_labels_units_and_says_when_y_points_down(dataset, unit):
    past, future, pred, mask = _far_padding(*_scene(A=4, K=5, offset=(40.0, 20.0)))
    fig = plots.scene_figure(past, future, pred, mask, dataset, unit)
    ax = fig.axes[0]
    assert ax.get_xlabel() == f"x ({unit})"
    (y0, y1) = ax.get_ylim()
    if dataset == "sdd":
        assert ax.get_ylabel() == "y (px, pointing down: image rows)" and y0 > y1  # inverted, and said
    else:
        assert ax.get_ylabel() == f"y ({unit})" and y0 < y1
    assert ax.get_aspect() == 1.0
    plots.plt.close(fig)


def test_scene_figure_frames_every_real_agent_and_nothing_else():
    past, future, pred, mask = _far_padding(*_scene(A=4, K=5, offset=(300.0, 200.0)))
    fig = plots.scene_figure(past, future, pred, mask, "sdd", "px")
    ax = fig.axes[0]
    for x in (past[mask], future[mask], pred[mask]):
        assert _contains(ax, x)
    span = np.ptp(np.concatenate([past[mask].reshape(-1, 2), future[mask].reshape(-1, 2),
                                  pred[mask].reshape(-1, 2)]), axis=0).max()
    assert np.ptp(ax.get_xlim()) < 3 * span and np.ptp(ax.get_ylim()) < 3 * span  # not framed on the padding at 1e5
    assert not _contains(ax, past[~mask])
    plots.plt.close(fig)


def test_legend_entries_are_the_colours_drawn_and_truth_is_above_the_fan():
    past, future, pred, mask = _scene(A=4, K=5)
    fig, ax = plots.plt.subplots()
    drawn = plots.draw_scene(ax, past, future, pred, mask, "sdd", "px")
    assert len(drawn["past"]) == mask.sum() and len(drawn["forecast"]) == mask.sum() * 5
    legend = ax.get_legend()
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels == ["past (each agent its colour)", "5 forecasts", "true future"]
    agent_colours = _colours(drawn["past"])
    assert len(agent_colours) == mask.sum()  # each agent its own colour, its forecasts the same
    assert _colours(drawn["forecast"]) == agent_colours
    in_legend = _colours(line for line in legend.findobj(Line2D) if line.get_xdata() is not None
                         and len(line.get_xdata()))
    assert in_legend <= agent_colours | _colours(drawn["truth"])  # no grey stand-ins
    assert agent_colours <= in_legend  # every agent's colour is in the past and forecast entries
    assert min(t.get_zorder() for t in drawn["truth"]) > max(f.get_zorder() for f in drawn["forecast"])
    assert min(p.get_zorder() for p in drawn["past"]) > max(f.get_zorder() for f in drawn["forecast"])
    assert any(getattr(a, "get_gid", lambda: None)() == "scale bar" for a in ax.artists)
    plots.plt.close(fig)


def test_nice_scale_bar_lengths():
    assert [plots.nice_length(s) for s in (1000, 47, 5.2, 0.9)] == [200, 10, 1, 0.2]


def test_agent_zoom_frames_that_agent_only():
    past, future, pred, mask = _scene(A=4, K=5)
    past[0] += 500.0  # agent 0 far from the others
    future[0] += 500.0
    pred[0] += 500.0
    whole = plots.scene_figure(past, future, pred, mask, "nfl", "m").axes[0]
    one = plots.scene_figure(past, future, pred, mask, "nfl", "m", agent=1).axes[0]
    assert _contains(one, past[1]) and _contains(one, pred[1]) and not _contains(one, past[0])
    assert np.ptp(one.get_xlim()) < np.ptp(whole.get_xlim()) / 10
    with pytest.raises(ValueError, match="agent 3 is not in this scene"):
        plots.scene_figure(past, future, pred, mask, "nfl", "m", agent=3)
    plots.plt.close("all")


def test_modes_view_draws_one_panel_per_joint_sample_and_marks_the_best():
    past, future, pred, mask = _scene(A=3, K=6)
    pred[:, 4] = future  # sample 4 is the truth for every agent: the best joint mode
    fig = plots.modes_figure(past, future, pred, mask, "sdd", "px")
    panels = [ax for ax in fig.axes if ax.get_title().startswith("mode")]
    assert len(panels) == 6
    assert panels[4].get_title() == "mode 4: 0.00 px" and panels[4].title.get_color() == "C3"
    for ax in panels:  # one forecast line per real agent, one shared frame holding every agent
        assert len([line for line in ax.get_lines() if line.get_zorder() == 2]) == mask.sum()
        assert ax.get_xlim() == panels[0].get_xlim() and _contains(ax, pred[mask])
    plots.plt.close(fig)


def test_gif_has_one_frame_per_time_step(tmp_path):
    from PIL import Image

    past, future, pred, mask = _scene(A=2, K=3)
    path = plots.animate_scene(past, future, pred, mask, "sdd", tmp_path / "scene.gif", unit="px")
    assert path.read_bytes()[:6] == b"GIF89a"
    with Image.open(path) as gif:
        assert gif.n_frames == past.shape[1] + future.shape[1]


def test_spread_out_scenes_are_told_apart():
    past, future, pred, mask = _scene(A=4, K=2)
    assert not plots.spread_out(past, future, mask)
    past[0] += 1000.0
    future[0] += 1000.0
    assert plots.spread_out(past, future, mask)
    past[1:] += 1000.0  # agent 3 is padding: it does not count
    future[1:] += 1000.0
    assert not plots.spread_out(past, future, mask)
