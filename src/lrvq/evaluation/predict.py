"""Forecasts for one's own tracks: CSV in (``frame, agent_id, x, y[, scene]``), CSV out.

The input is cut into past-only windows of the model's ``past_len`` steps (same rules and
error messages as the ``csv:`` reader). By default each scene is forecast from its latest
window ("now": the agents seen in all of the scene's last ``past_len`` frames); with
``all_windows`` every window is forecast. The output has one row per (window, agent, sample,
step): ``scene, agent_id, obs_end_frame, sample, step, frame, x, y, coherent``, where ``frame``
is the frame number the forecast position is for (``obs_end_frame + step * frame_step``) and
``coherent`` says whether the rows of one window with the same ``sample`` form one joint scene
future (``kmeans-scene``, ``medoid-scene``, ``uniform``, ``none``) or were reduced agent by
agent (``kmeans``: sample k of two agents are unrelated).
Agents that cannot be forecast are never dropped silently: a warning (stderr) names each, with
the reason, and ``table.attrs["skipped"]`` lists them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from lrvq import checks
from lrvq.data import load_tracks_csv
from lrvq.files import atomic_write, check_output
from lrvq.rng import SceneRNG
from lrvq.sampling import is_scene_coherent


def skipped_agents(meta, chosen: np.ndarray, past_len: int, all_windows: bool) -> pd.DataFrame:
    """Agents of the input that get no forecast, with the reason: ``scene, agent_id, reason``.

    An agent is forecast when it is seen in every one of a forecast window's ``past_len``
    frames; otherwise it has too few rows, a gap (or another frame step) in its last frames,
    or a track that ends before its scene's latest window ("now").
    """
    t = meta.tracks
    seen = set(zip(np.repeat(meta.scene[chosen], meta.agent_ids.shape[1]), meta.agent_ids[chosen].reshape(-1)))
    end_of_scene: dict = {}
    if not all_windows:
        for sc, start in zip(meta.scene[chosen], meta.start_frame[chosen]):
            end_of_scene[sc] = int(start) + (past_len - 1) * meta.frame_step
    rows = []
    for sc, agent, n, last, run in zip(t["track_scene"], t["track_agent"], t["track_rows"],
                                       t["track_last_frame"], t["track_final_run"]):
        if (sc, agent) in seen:
            continue
        if n < past_len:
            why = f"only {n} frame(s), a forecast needs the last {past_len}"
        elif run < past_len:
            why = (f"its last {past_len} frames are not consecutive at frame_step={meta.frame_step} "
                   f"(a gap, or another frame step): only the last {run} are")
        elif sc in end_of_scene and last != end_of_scene[sc]:
            why = (f"its track ends at frame {last}, the scene's latest window at frame {end_of_scene[sc]} "
                   "(use all_windows / --all-windows to forecast every window)")
        else:
            why = "not in any forecast window"
        rows.append((str(sc), str(agent), why))
    return pd.DataFrame(rows, columns=["scene", "agent_id", "reason"])


def skipped_message(input_path, skipped: pd.DataFrame) -> str:
    """The warning naming every skipped agent, one per line, with its scene and reason."""
    lines = [f"  {a!r}{f' (scene {sc!r})' if sc else ''}: {r}" for sc, a, r in skipped.itertuples(index=False)]
    return f"{input_path}: {len(skipped)} agent(s) got no forecast:\n" + "\n".join(lines)


def latest_windows(scene: np.ndarray, start_frame: np.ndarray) -> np.ndarray:
    """Index of the window with the largest start frame of each scene value."""
    order = np.lexsort((start_frame, scene))
    last_of_scene = np.r_[scene[order][1:] != scene[order][:-1], True]
    return np.sort(order[last_of_scene])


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
    inputs: Sequence[str | Path] = (),
    unit: str | None = None,
    csv_unit: str = "m",
) -> pd.DataFrame:
    """Forecast the tracks of ``input_path`` into ``output_path`` (see the module's text).
    ``inputs``: other files the command reads (its checkpoint), which the output may not replace.
    ``unit``: the model's unit; ``csv_unit`` the CSV's (metres unless said otherwise), and a model
    of another unit than the CSV's (SDD's pixels on metres) is warned about."""
    inputs = [input_path, *inputs]
    check_output(output_path, inputs=inputs)  # before any work; never overwrite an input
    vq = model.vqvae
    coherent = is_scene_coherent(select)
    windows = load_tracks_csv(input_path, past_len=vq.past_len, future_len=0, frame_step=frame_step, unit=csv_unit)
    scenes, meta = windows.scenes, windows.meta
    if unit is not None and unit != scenes.info.unit:
        checks.warn(f"{input_path}: the tracks are read as {scenes.info.unit!r} (--unit), but this model forecasts "
                      f"{unit!r} (it was trained on data in {unit}): its forecasts of these tracks are unlikely "
                      "to mean anything unless the CSV's coordinates are in the model's unit")
    chosen = np.arange(len(scenes)) if all_windows else latest_windows(meta.scene, meta.start_frame)
    model.check_memory(scenes.scenes.agent_mask[torch.from_numpy(chosen)], k if select == "none" else num_samples)
    # one generator per window, keyed by its scene label and first frame: forecasts do not
    # depend on the row order of the file or on batch_size
    keys = [f"{sc}|{f}" for sc, f in zip(meta.scene[chosen], meta.start_frame[chosen])]
    rngs = SceneRNG.from_keys(seed, keys)
    T = vq.future_len
    parts = []
    with torch.no_grad():  # not a decorator: the warnings below then name the caller's line
        for start in tqdm(range(0, len(chosen), batch_size), desc="forecast", disable=not progress):
            idx = chosen[start : start + batch_size]
            gen = rngs.subset(range(start, start + len(idx)))
            batch = scenes.scenes.select(torch.from_numpy(idx))
            pred = model.forecast(batch.past, batch.agent_mask, k, num_samples, select, steps, gen)  # (B,A,K,T,2)
            b, a = batch.agent_mask.nonzero(as_tuple=True)
            win = idx[b.numpy()]
            xy = pred[b, a].double().numpy() + meta.origin[win][:, None, None, :]  # (n, K, T, 2), absolute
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
                "coherent": np.full(n * k * T, coherent),
            }))
    table = pd.concat(parts, ignore_index=True)
    skipped = skipped_agents(meta, chosen, vq.past_len, all_windows)
    table.attrs["skipped"] = skipped
    if len(skipped):
        checks.warn(skipped_message(input_path, skipped))
    atomic_write(output_path, lambda tmp: table.to_csv(tmp, index=False), inputs=inputs)
    return table
