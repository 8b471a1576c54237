"""Data layer: dataset readers, splits, cache and statistics, all returning SceneSets.

    from lrvq.data import load_dataset
    train = load_dataset("sdd", "fit")      # train minus the seeded validation scenes
"""

from .augment import bucketed_order, rotate_scenes, scale_scenes
from .batch import DatasetInfo, SceneBatch, SceneSet, limit_scenes, pack_scenes
from .paths import DataError, cache_dir, data_home
from .sources import data_source
from .readers import (
    KNOWN_SPECS,
    TrackMeta,
    TrackWindows,
    dataset_files,
    dataset_info,
    load_dataset,
    load_tracks_csv,
    load_tracks_csv_with_meta,
)
from .splits import SPLITS

__all__ = [
    "DataError",
    "DatasetInfo",
    "KNOWN_SPECS",
    "SPLITS",
    "SceneBatch",
    "SceneSet",
    "TrackMeta",
    "TrackWindows",
    "bucketed_order",
    "dataset_files",
    "dataset_info",
    "load_dataset",
    "load_tracks_csv",
    "load_tracks_csv_with_meta",
    "limit_scenes",
    "pack_scenes",
    "cache_dir",
    "data_home",
    "data_source",
    "rotate_scenes",
    "scale_scenes",
]
