"""Forecasts for one's own tracks: CSV in (``frame, agent_id, x, y[, scene]``), CSV out.

The input is cut into past-only windows of the model's ``past_len`` steps (same rules and
error messages as the ``csv:`` reader). By default each scene is forecast from its latest
window ("now": the agents seen in all of the scene's last ``past_len`` frames); with
``all_windows`` every window is forecast. The output has one row per (window, agent, sample,
step): ``scene, agent_id, obs_end_frame, sample, step, frame, x, y``, where ``frame`` is the
frame number the forecast position is for (``obs_end_frame + step * frame_step``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from lrvq.data import load_tracks_csv
from lrvq.files import atomic_write


def latest_windows(scene: np.ndarray, start_frame: np.ndarray) -> np.ndarray:
    """Index of the window with the largest start frame of each scene value."""
    order = np.lexsort((start_frame, scene))
    last_of_scene = np.r_[scene[order][1:] != scene[order][:-1], True]
    return np.sort(order[last_of_scene])


@torch.no_grad()
def forecast_csv(
    model,
    input_path: str | Path,
    output_path: str | Path,
    k: int = 20,
    num_samples: int = 200,
    select: str = "kmeans",
    steps: int | None = None,
    seed: int = 0,
    all_windows: bool = False,
    frame_step: int | None = None,
    batch_size: int = 64,
    progress: bool = True,
) -> pd.DataFrame:
    vq = model.vqvae
    windows = load_tracks_csv(input_path, past_len=vq.past_len, future_len=0, frame_step=frame_step)
    scenes, meta = windows.scenes, windows.meta
    chosen = np.arange(len(scenes)) if all_windows else latest_windows(meta.scene, meta.start_frame)
    gen = torch.Generator().manual_seed(seed)
    T = vq.future_len
    parts = []
    for start in tqdm(range(0, len(chosen), batch_size), desc="forecast", disable=not progress):
        idx = chosen[start : start + batch_size]
        batch = scenes.scenes.select(torch.from_numpy(idx))
        pred = model.forecast(batch.past, batch.agent_mask, k, num_samples, select, steps, gen)  # (B,A,K,T,2)
        b, a = batch.agent_mask.nonzero(as_tuple=True)
        xy = pred[b, a].numpy()  # (n, K, T, 2)
        win = idx[b.numpy()]
        end = meta.start_frame[win] + (vq.past_len - 1) * meta.frame_step
        n = len(win)
        parts.append(pd.DataFrame({
            "scene": np.repeat(meta.scene[win], k * T),
            "agent_id": np.repeat(meta.agent_ids[win, a.numpy()], k * T),
            "obs_end_frame": np.repeat(end, k * T),
            "sample": np.tile(np.repeat(np.arange(k), T), n),
            "step": np.tile(np.arange(1, T + 1), n * k),
            "frame": (np.repeat(end, k * T) + np.tile(np.arange(1, T + 1), n * k) * meta.frame_step),
            "x": xy[..., 0].reshape(-1),
            "y": xy[..., 1].reshape(-1),
        }))
    table = pd.concat(parts, ignore_index=True)
    atomic_write(output_path, lambda tmp: table.to_csv(tmp, index=False))
    return table
