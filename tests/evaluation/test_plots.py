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
