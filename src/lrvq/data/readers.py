"""Dataset specs -> SceneSets: the one entry point (``load_dataset``) every command uses.

A spec names a dataset (``sdd``, ``ethucy:<scene>``, ``nfl``, ``nba``, ``nba-cle``,
``csv:<path>``). Each published split is read once, windowed, cached (see ``cache.py``) and
packed into a SceneSet; "fit" and "val" are then carved from "train" by whole scenes
(``splits.py``), except for ETH/UCY whose maintainers already provide a val/ folder.

Scene ids of a carved split ("fit", "val") keep their index in the full "train" split, so a
result can always be traced back to the source windows (and, for CSV input, to agent ids).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from . import ethucy, sdd, sports, tracks_csv
from .batch import DatasetInfo, SceneSet, pack_scenes
from .cache import cached_arrays
from .paths import DataError
from .paths import cache_dir
from .sources import Source, catalog_entry, data_source
from .splits import carve_val, carve_val_by_group, check_split, check_val_by

KNOWN_SPECS = (
    "sdd", "ethucy:<" + "|".join(ethucy.SCENES) + ">", "nfl", "nba", "nba-cle", "csv:<path>"
)

_PED = dict(step_seconds=0.4, past_len=8, future_len=12, horizons=(4.8,))
_INFO = {
    "sdd": DatasetInfo("sdd", unit="px", scale=50.0, **_PED),
    "ethucy": DatasetInfo("ethucy", unit="m", scale=2.0, **_PED),
    "nfl": DatasetInfo("nfl", 0.2, "m", 8, 16, (1.0, 2.0, 3.2), 25.0),
    "nba": DatasetInfo("nba", 0.2, "m", 10, 20, (1.0, 2.0, 3.0, 4.0), 5.0),
    "nba-cle": DatasetInfo("nba-cle", 0.2, "m", 10, 20, (1.0, 2.0, 3.0, 4.0), 5.0),
}
# Options each reader accepts, with defaults. For csv only the first four change the windows.
_OPTIONS: dict[str, dict[str, Any]] = {
    "sdd": {},
    "ethucy": {"min_agents": 2, "frame_stride": 1, "hold_out": ""},
    "nfl": {"nfl_2017_only": False},
    "nba": {},
    "nba-cle": {},
    "csv": {"frame_step": None, "past_len": 8, "future_len": 12, "min_agents": 1,
            "step_seconds": 0.4, "unit": "m", "scale": 2.0},
}
_CSV_WINDOW_OPTIONS = ("frame_step", "past_len", "future_len", "min_agents")


def _parse(spec: str) -> tuple[str, str]:
    """``"ethucy:eth"`` -> ``("ethucy", "eth")``; unknown specs fail listing the known ones."""
    kind, _, arg = str(spec).partition(":")
    kind = kind.strip().lower()
    if kind == "csv" and arg:
        return kind, arg
    if kind == "ethucy" and arg.strip().lower() in ethucy.SCENES:
        return kind, arg.strip().lower()
    if kind in ("sdd", "nfl", "nba", "nba-cle") and not arg:
        return kind, ""
    raise DataError(f"unknown dataset spec {spec!r}; known: {', '.join(KNOWN_SPECS)}")


def _options(kind: str, given: dict[str, Any]) -> dict[str, Any]:
    allowed = _OPTIONS[kind]
    unknown = sorted(set(given) - set(allowed))
    if unknown:
        known = ", ".join(allowed) or "none"
        raise DataError(
            f"unknown option(s) {', '.join(unknown)} for dataset {kind!r} (accepted: {known})"
        )
    return {**allowed, **given}


def dataset_info(spec: str, **reader_options: Any) -> DatasetInfo:
    """Facts about a dataset (step, unit, lengths, horizons, scale) without reading any data.

    For ``csv:`` specs the values come from the reader options (defaults: 0.4 s, metres,
    8 past / 12 future steps, horizon = the whole future, scale 2.0).
    """
    kind, arg = _parse(spec)
    opts = _options(kind, reader_options)
    if kind == "ethucy":  # frame_stride S: a step spans S annotation steps (0.4 S s)
        info, stride = _INFO["ethucy"], opts["frame_stride"]
        return replace(info, name=f"ethucy:{arg}", step_seconds=round(info.step_seconds * stride, 6),
                       horizons=tuple(round(h * stride, 6) for h in info.horizons))
    if kind == "csv":
        step, future = float(opts["step_seconds"]), int(opts["future_len"])
        return DatasetInfo(f"csv:{arg}", step, str(opts["unit"]), int(opts["past_len"]), future,
                           (round(step * future, 6),), float(opts["scale"]))
    return _INFO[kind]


def dataset_files(spec: str, data_dir: str | None = None) -> list[Path]:
    """What a dataset spec reads, which no output of a command reading it may replace or land in:
    ``csv:<path>``: that CSV; a named dataset: its folder where it is read from now (``DIR/sdd``,
    ``DIR/ethucy``, ... of the data folder, or the package's embedded data); and the cache folder."""
    kind, _, arg = str(spec).partition(":")
    kind = kind.strip().lower()
    if kind == "csv" and arg:
        return [Path(arg).expanduser(), cache_dir()]
    try:
        where = data_source(kind, data_dir)
    except (DataError, KeyError):  # not found (its reader says so) or not a dataset name
        return [cache_dir()]
    folder = where.root if where.kind == "embedded" else where.root / catalog_entry(kind).folder
    return [folder, cache_dir()]


def _sports_file(kind: str, source: str) -> str:
    """The data-folder path of the npz file of one published split of nfl, nba or nba-cle."""
    if kind == "nfl":
        return f"nfl/nfl_{source}.npz"
    return f"nba/{'nba' if kind == 'nba' else 'nba5hz_cle'}_{source}.npz"


def _arrays(kind: str, arg: str, source: str, data_dir: str | None, opts: dict) -> dict[str, np.ndarray]:
    """The cached flat arrays of one published split (``source``) of a dataset."""
    if kind == "csv":
        path = Path(arg).expanduser().resolve()
        tracks_csv.check_tracks_file(path)
        window = {k: opts[k] for k in _CSV_WINDOW_OPTIONS}
        return cached_arrays(
            f"csv-{path.stem}", "all", {**window, "path": str(path)}, tracks_csv.VERSION, [path],
            lambda: tracks_csv.window_tracks_csv(path, **window), content_hash=True,
        )
    where = data_source(kind, data_dir)  # nba's catalog entry says the LED set is not built yet
    if kind == "sdd":
        path = where.file(sdd.sdd_file(source), "SDD TrajNet CSV")
        return cached_arrays("sdd", source, {}, sdd.VERSION, [path], lambda: sdd.read_sdd(_checked(where, [path])[0]))
    if kind == "ethucy":
        recordings = ethucy.ethucy_recordings(where, arg, source, str(opts["hold_out"]))
        files = [f for parts in recordings for f in parts]
        build = lambda: ethucy.window_ethucy(_checked(where, recordings), min_agents=int(opts["min_agents"]),  # noqa: E731
                                             frame_stride=opts["frame_stride"])
        return cached_arrays(f"ethucy-{arg}", source, opts, ethucy.VERSION, files, build)
    path = where.file(_sports_file(kind, source), sports.NBA_LED_HINT if kind == "nba" else f"{kind} data")
    if kind == "nfl":
        build = lambda: sports.read_nfl(path, nfl_2017_only=bool(opts["nfl_2017_only"]))  # noqa: E731
        return cached_arrays("nfl", source, opts, sports.VERSION, [path], build)
    return cached_arrays(kind, source, {}, sports.VERSION, [path], lambda: sports.read_nba(path))


def _checked(where: Source, files: list) -> list:
    """``files`` (paths, or tuples of paths) after the source's check: embedded files are compared
    with the manifest just before they are parsed, so a damaged install never gives numbers."""
    where.check([f for entry in files for f in (entry if isinstance(entry, tuple) else (entry,))])
    return files


def _pack(arrays: dict[str, np.ndarray], info: DatasetInfo):
    """Flat agent-windows + agents per scene (or fixed (N, A, T, 2) arrays) -> SceneBatch."""
    if "counts" not in arrays:
        return pack_scenes(arrays["past"], arrays["future"], info)
    if len(arrays["counts"]) == 0:  # pack_scenes needs at least one scene
        return pack_scenes(arrays["past"][:0, None], arrays["future"][:0, None], info)
    cuts = np.cumsum(arrays["counts"])[:-1]
    return pack_scenes(np.split(arrays["past"], cuts), np.split(arrays["future"], cuts), info)


def load_dataset(
    spec: str,
    split: str,
    data_dir: str | None = None,
    val_fraction: float = 0.1,
    split_seed: int = 0,
    val_by: str = "scene",
    **reader_options: Any,
) -> SceneSet:
    """Load one split ("train", "val", "fit" = train minus val, or "test") as a SceneSet.

    ``val_by``: carve "val" from "train" by whole scenes (default) or by whole videos
    (``"video"``: validation then holds videos training never saw, as test does: SDD videos,
    ETH/UCY recordings, NBA/NFL games).

    ETH/UCY: "val" is the provided val/ folder; "train" and "fit" are both the train/ folder.
    With ``val_by="video"`` both are carved from the train/ folder instead: "val" is the train/
    windows of whole recordings (files) that "fit" leaves out.
    CSV: there is no published split, so "train" and "test" are all windows, and "val"/"fit"
    are carved from them as for the other datasets (overlapping windows of one track may then
    fall on both sides: use it for smoke tests, not for model selection).
    """
    check_split(split)
    check_val_by(val_by)
    kind, arg = _parse(spec)
    opts = _options(kind, reader_options)
    info = dataset_info(spec, **reader_options)
    if kind == "ethucy" and val_by != "video":  # the provided val/ folder
        source, carve = {"fit": "train"}.get(split, split), False
    elif kind == "csv":
        source, carve = "all", split in ("fit", "val")
    else:
        source, carve = ("test" if split == "test" else "train"), split in ("fit", "val")
    if val_by == "video" and kind == "csv":
        raise DataError(f"val_by='video' needs a dataset whose scenes record their video or game "
                        f"(sdd, ethucy, nba-cle, nfl), not {spec!r}; use val_by='scene'")
    arrays = _arrays(kind, arg, source, data_dir, opts)
    if carve and val_by == "video" and "video" not in arrays:
        raise DataError(f"{data_source(kind, data_dir).file(_sports_file(kind, source))}: no 'game_id' array, so "
                        f"validation cannot be carved by game; use val_by='scene'")
    scenes = SceneSet(_pack(arrays, info), split)
    if carve:
        if val_by == "video":
            fit, val = carve_val_by_group(arrays["video"], val_fraction, split_seed)
        else:
            fit, val = carve_val(len(scenes), val_fraction, split_seed)
        scenes = scenes._take(np.asarray(fit if split == "fit" else val, np.int64), split)  # may be empty
    return scenes


@dataclass(frozen=True)
class TrackMeta:
    """Where each (scene, slot) of a CSV SceneSet came from, to write forecasts back per agent.

    scene:       (B,) the CSV ``scene`` value of each window ("" without a scene column)
    start_frame: (B,) frame number of each window's first past step
    agent_ids:   (B, A) agent_id of each slot, "" for padding (same padding as the SceneSet)
    frame_step:  frames between two steps; step ``k`` of scene ``b`` is frame
                 ``start_frame[b] + k * frame_step`` (past steps first, then future)
    tracks:      every agent track of the file (``track_scene``, ``track_agent``, ``track_rows``,
                 ``track_last_frame``, ``track_final_run``), windowed or not
    origin:      (B, 2) float64 offset of each window: the SceneSet's coordinates are relative
                 to it (re-centred before the float32 cast), absolute = relative + origin

    For a carved split index with the batch's ``scene_ids``: ``meta.agent_ids[batch.scene_ids]``.
    """

    scene: np.ndarray
    start_frame: np.ndarray
    agent_ids: np.ndarray
    frame_step: int
    origin: np.ndarray | None = None
    tracks: dict | None = None  # per-agent summary (``track_*`` arrays of tracks_csv)

    def frames(self, scene_index: int, num_steps: int) -> np.ndarray:
        """Frame numbers of the first ``num_steps`` steps of one window."""
        return self.start_frame[scene_index] + self.frame_step * np.arange(num_steps)


class TrackWindows(NamedTuple):
    scenes: SceneSet
    meta: TrackMeta


def load_tracks_csv(path: str | Path, **options: Any) -> TrackWindows:
    """All windows of a user CSV (split "test") plus the per-window ``TrackMeta``.

    Options as for ``load_dataset("csv:<path>", ...)``: frame_step (default: the smallest frame
    gap within a track), past_len 8, future_len 12, min_agents 1, step_seconds 0.4, unit "m",
    scale 2.0.
    """
    spec = f"csv:{path}"
    opts = _options("csv", options)
    arrays = _arrays("csv", str(path), "all", None, opts)
    batch = _pack(arrays, dataset_info(spec, **options))
    mask = batch.agent_mask.numpy()
    ids = np.full(mask.shape, "", dtype=arrays["agent_id"].dtype)
    ids[mask] = arrays["agent_id"]  # row-major mask order is the packing order
    meta = TrackMeta(arrays["scene"], arrays["start_frame"], ids, int(arrays["frame_step"]), arrays["origin"],
                     {k: v for k, v in arrays.items() if k.startswith("track_")})
    return TrackWindows(SceneSet(batch, "test"), meta)


load_tracks_csv_with_meta = load_tracks_csv  # the name the design notes used
