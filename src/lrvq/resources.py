"""Every file shipped inside the package, found through :mod:`importlib.resources`.

The package carries four kinds of files, each in its own folder of ``lrvq``:

* ``weights/``: the trained models (``<name>.safetensors``) and ``sample_steps.json``, the sampler
  settings chosen for them on validation;
* ``embedded/``: the datasets that may be redistributed (SDD TrajNet and ETH/UCY), xz-compressed,
  with ``MANIFEST.json`` (each file's path in the data-folder layout, its stored file, and the
  SHA-256 and size of its decompressed bytes) and each dataset's ``TERMS.md``;
* ``configs/``: the training configs (``lrvq fit --config sdd-fast``);
* ``examples/``: small input files (``lrvq predict --input example:sdd_nexus_3``).

No other module locates a shipped file, and nothing here guesses where a repository lies: the
same calls work from a source checkout (an editable install) and from an installed wheel. The
package must be installed as files (pip always does); a zipped package is refused with a message.
"""

from __future__ import annotations

import functools
import hashlib
import json
import lzma
from importlib.resources import files
from pathlib import Path


class DamagedInstall(ValueError):
    """A shipped file is missing or fails its checksum: the installation is damaged."""


REINSTALL = "reinstall lrvq (pip install --force-reinstall lrvq, or pip install -e . in a checkout)"


@functools.cache
def package_dir() -> Path:
    """The installed ``lrvq`` package folder."""
    root = files("lrvq")
    if not isinstance(root, Path):  # e.g. a zipimport Traversable
        raise DamagedInstall(f"lrvq is installed as {root!r}, not as files on disk; {REINSTALL}")
    return root


def _folder(name: str) -> Path:
    return package_dir() / name


# --------------------------------------------------------------------------- weights


def weights_dir() -> Path:
    return _folder("weights")


def shipped_models() -> list[str]:
    """The names of the shipped models (``sdd``, ``ethucy-eth``, ...)."""
    return sorted(p.stem for p in weights_dir().glob("*.safetensors"))


def shipped_model(name: str) -> Path:
    """The file of one shipped model."""
    if name not in shipped_models():
        raise FileNotFoundError(f"no shipped model {name!r} (shipped: {', '.join(shipped_models())})")
    return weights_dir() / f"{name}.safetensors"


def is_shipped(path: str | Path) -> bool:
    """Whether a checkpoint file is one of the shipped models (a file of the weights folder)."""
    return Path(path).resolve().parent == weights_dir().resolve()


def sample_steps_table() -> dict:
    """``weights/sample_steps.json``: the sampler settings chosen on validation per shipped model."""
    path = weights_dir() / "sample_steps.json"
    return json.loads(path.read_text()) if path.is_file() else {}


# --------------------------------------------------------------------------- configs and examples


def config_names() -> list[str]:
    return sorted(p.stem for p in _folder("configs").glob("*.yaml"))


def config_file(name: str) -> Path | None:
    """A bundled config by name (``sdd-fast``, ``sdd-fast.yaml`` or ``configs/sdd-fast.yaml``); None
    if there is none of that name."""
    stem = Path(str(name)).name.removesuffix(".yaml")
    path = _folder("configs") / f"{stem}.yaml"
    return path if stem in config_names() else None


def example_names() -> list[str]:
    return sorted(p.stem for p in _folder("examples").glob("*.csv"))


def example_file(name: str) -> Path:
    """A bundled example CSV by name (``sdd_nexus_3``)."""
    stem = str(name).removesuffix(".csv")
    if stem not in example_names():
        raise FileNotFoundError(f"no bundled example {name!r} (bundled: {', '.join(example_names())})")
    return _folder("examples") / f"{stem}.csv"


# --------------------------------------------------------------------------- embedded datasets


def embedded_dir() -> Path:
    return _folder("embedded")


@functools.cache
def embedded_manifest() -> dict[str, dict]:
    """``{path in the data-folder layout: {"stored", "sha256", "size"}}`` of the embedded files."""
    path = embedded_dir() / "MANIFEST.json"
    try:
        return json.loads(path.read_text())["files"]
    except (OSError, ValueError, KeyError) as e:
        raise DamagedInstall(f"{path}: the manifest of the embedded datasets cannot be read ({e}); {REINSTALL}") from None


def embedded_datasets() -> list[str]:
    """The datasets inside the package (the first part of each manifest path: ``sdd``, ``ethucy``)."""
    return sorted({rel.split("/", 1)[0] for rel in embedded_manifest()})


def embedded_file(rel: str) -> Path:
    """The stored (compressed) file that holds ``rel`` (a data-folder path such as
    ``sdd/test_trajnet.csv``); a file the manifest lists but the install lacks is DamagedInstall."""
    entry = embedded_manifest()[rel]
    path = embedded_dir() / entry["stored"]
    if not path.is_file():
        raise DamagedInstall(f"embedded data file {path} (holding {rel}) is missing; {REINSTALL}")
    return path


def read_embedded(rel: str) -> bytes:
    """The decompressed bytes of ``rel``, checked against the manifest's size and SHA-256."""
    path = embedded_file(rel)
    entry = embedded_manifest()[rel]
    try:
        raw = lzma.decompress(path.read_bytes())
    except lzma.LZMAError as e:
        raise DamagedInstall(f"embedded data file {path} is damaged ({e}); {REINSTALL}") from None
    if len(raw) != entry["size"] or hashlib.sha256(raw).hexdigest() != entry["sha256"]:
        raise DamagedInstall(f"embedded data file {path} fails its checksum (it should hold {rel}, "
                             f"sha256 {entry['sha256'][:12]}...); {REINSTALL}")
    return raw


def terms_file(dataset: str) -> Path:
    """The terms and provenance of an embedded dataset (``embedded/<dataset>/TERMS.md``)."""
    return embedded_dir() / dataset / "TERMS.md"
