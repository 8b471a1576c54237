"""Where each dataset is read from: one rule, and the ``lrvq data list / verify / export`` commands.

The rule (:func:`data_source`):

1. An explicit folder (``data_dir=``, ``--data-dir`` or ``$LRVQ_DATA``) wins, for every dataset.
   A dataset that is not in it is an error naming the missing file: lrvq never switches to
   another source behind the caller's back.
2. Otherwise the datasets embedded in the package (SDD TrajNet and ETH/UCY) come from the package:
   xz-compressed files read straight by pandas, each checked against the manifest's SHA-256 when
   it is parsed (a damaged install is an error that says to reinstall).
3. The others (NFL, nba-cle) come from the folder search (:func:`lrvq.data.paths.search_folders`);
   when none holds them, the error names the files, the folders searched and the README section
   that says how to get them.

Every folder keeps the data-folder layout (``sdd/test_trajnet.csv``,
``ethucy/<scene>/<train|val|test>/*.txt``, ``nfl/nfl_test.npz``, ``nba/nba5hz_cle_test.npz``), so
``lrvq data export`` writes a folder that ``--data-dir`` reads back to the same numbers.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from lrvq import resources

from .paths import DataError, explicit_data_dir, search_folders

HOW_TO_GET = "README.md, section Datasets > NFL and nba-cle (details: docs/DATASETS.md)"


@dataclass(frozen=True)
class Dataset:
    """A dataset of the catalog: the files its reader needs (data-folder paths; ``*`` for ETH/UCY's
    text files), one line on its terms, and whether lrvq may ship it."""

    name: str
    folder: str
    files: tuple[str, ...]
    terms: str
    embedded: bool


CATALOG = {
    "sdd": Dataset("sdd", "sdd", ("sdd/train_trajnet.csv", "sdd/test_trajnet.csv"),
                   "CC BY-NC-SA 3.0 (Stanford Drone Dataset, Robicquet et al. 2016); TrajNet split", True),
    "ethucy": Dataset("ethucy", "ethucy", ("ethucy/<scene>/<train|val|test>/*.txt",),
                      "research use, cite the papers (ETH BIWI: Pellegrini et al. 2009; UCY: Lerner et al. 2007)", True),
    "nfl": Dataset("nfl", "nfl", ("nfl/nfl_train.npz", "nfl/nfl_test.npz"),
                   "NFL Next Gen Stats / Big Data Bowl terms: research use, not redistributable", False),
    "nba-cle": Dataset("nba-cle", "nba", ("nba/nba5hz_cle_train.npz", "nba/nba5hz_cle_test.npz"),
                       "NBA SportVU tracking: terms unclear, not redistributed", False),
    "nba": Dataset("nba", "nba", ("nba/nba_train.npz", "nba/nba_test.npz"),
                   "NBA SportVU tracking (LED's benchmark; not built yet)", False),
}


@dataclass(frozen=True)
class Source:
    """Where one dataset's files are read from: ``kind`` is "embedded" (the package) or "folder";
    ``root`` the folder (for "embedded", the package's ``embedded/``); ``origin`` how it was chosen."""

    kind: str
    root: Path
    origin: str

    def __str__(self) -> str:
        return "embedded in lrvq" if self.kind == "embedded" else f"{self.root} ({self.origin})"

    def file(self, rel: str, what: str = "") -> Path:
        """The file to read for the data-folder path ``rel`` (compressed for "embedded")."""
        if self.kind == "embedded":
            if rel not in resources.embedded_manifest():
                raise DataError(f"{rel} is not among the files embedded in lrvq")
            return resources.embedded_file(rel)
        path = self.root / rel
        if not path.is_file():
            hint = f" ({what})" if what else ""
            raise DataError(f"data file {path} not found{hint}: the data folder {self.root} comes from "
                            f"{self.origin}, so lrvq reads nothing from anywhere else; "
                            + ("leave it unset to read the copy embedded in lrvq"
                               if _dataset_of(rel) in resources.embedded_datasets() else f"see {HOW_TO_GET}"))
        return path

    def listdir(self, rel: str) -> list[Path]:
        """The ``*.txt`` files of the data-folder folder ``rel``, sorted by their names."""
        if self.kind == "embedded":
            names = sorted(r for r in resources.embedded_manifest() if r.rpartition("/")[0] == rel and r.endswith(".txt"))
            return [resources.embedded_file(r) for r in names]
        return sorted((self.root / rel).glob("*.txt"))

    def check(self, paths: list[Path]) -> None:
        """Embedded files: decompress and compare with the manifest (a damaged install fails here,
        naming the file); a folder's files are the user's and are checked by their readers."""
        if self.kind != "embedded":
            return
        by_stored = {resources.embedded_file(r).resolve(): r for r in resources.embedded_manifest()}
        for path in paths:
            resources.read_embedded(by_stored[Path(path).resolve()])


def _dataset_of(rel: str) -> str:
    return rel.split("/", 1)[0]


def catalog_entry(kind: str) -> Dataset:
    """The catalog entry of a dataset kind (``sdd``, ``ethucy``, ``nfl``, ``nba``, ``nba-cle``)."""
    return CATALOG[kind]


def data_source(kind: str, data_dir: str | None = None) -> Source:
    """Where ``kind`` is read from now, by the module's rule."""
    explicit = explicit_data_dir(data_dir)
    if explicit is not None:
        return Source("folder", *explicit)
    entry = CATALOG[kind]
    if entry.embedded:
        return Source("embedded", resources.embedded_dir(), "the package")
    searched = search_folders()
    for folder in searched:
        if all((folder / rel).is_file() for rel in entry.files):
            return Source("folder", folder, "the folder search")
    raise DataError(
        f"{kind}: not found. lrvq does not ship it ({entry.terms}); it reads {' and '.join(entry.files)} from "
        f"a data folder. Searched: {', '.join(map(str, _short(searched)))}. Put the files in one of these, "
        f"or pass --data-dir DIR (or set LRVQ_DATA=DIR); how to get them: {HOW_TO_GET}")


def _short(folders: list[Path]) -> list[Path]:
    """The searched folders for a message: the first three ``shared/data``s, '...', the data home."""
    return folders if len(folders) <= 5 else [*folders[:3], Path("..."), folders[-1]]


# --------------------------------------------------------------------------- list, verify, export


def dataset_files_of(kind: str, source: Source) -> list[str]:
    """The data-folder paths of a dataset's files in ``source`` (ETH/UCY: every text file)."""
    entry = CATALOG[kind]
    if kind != "ethucy":
        return list(entry.files)
    if source.kind == "embedded":
        return sorted(r for r in resources.embedded_manifest() if r.startswith("ethucy/"))
    return sorted(str(p.relative_to(source.root)) for p in (source.root / "ethucy").glob("*/*/*.txt"))


def describe_sources(data_dir: str | None = None) -> list[dict]:
    """One row per dataset of the catalog: name, where it would be read from now, its size (the
    stored bytes; for embedded ones also the decompressed bytes), its terms."""
    rows = []
    for kind, entry in CATALOG.items():
        row = {"dataset": kind, "terms": entry.terms}
        try:
            source = data_source(kind, data_dir)
        except DataError:
            rows.append({**row, "source": "not found (see README.md, Datasets)", "size": "-"})
            continue
        rels = dataset_files_of(kind, source)
        if source.kind == "embedded":
            stored = {resources.embedded_file(r) for r in rels}
            raw = sum(resources.embedded_manifest()[r]["size"] for r in rels)
            size = f"{sum(p.stat().st_size for p in stored) / 1e6:.1f} MB ({raw / 1e6:.1f} MB unpacked)"
        else:
            present = [source.root / r for r in rels if (source.root / r).is_file()]
            size = f"{sum(p.stat().st_size for p in present) / 1e6:.1f} MB" if present else "-"
            if len(present) < len(rels) or not rels:
                size += " (files missing)"
        rows.append({**row, "source": str(source), "size": size})
    return rows


def _sha256(path: Path) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def verify_embedded() -> list[str]:
    """Every embedded file decompressed and checked against the manifest; the problems found (each
    names the file), or none."""
    problems = []
    for rel in resources.embedded_manifest():
        try:
            resources.read_embedded(rel)
        except resources.DamagedInstall as e:
            problems.append(str(e))
    return list(dict.fromkeys(problems))


def verify_folder(root: Path) -> tuple[int, list[str]]:
    """The ``SHA256SUMS`` files of a data folder's datasets (``<root>/<dataset>/SHA256SUMS``, as the
    data folders and ``lrvq data export`` write them) checked: (files checked, problems found)."""
    checked, problems = 0, []
    for sums in sorted(root.glob("*/SHA256SUMS")):
        for n, line in enumerate(sums.read_text(errors="replace").splitlines(), 1):
            digest, _, name = line.strip().partition("  ")
            if not name:
                continue
            path = sums.parent / name.removeprefix("./")
            checked += 1
            if not path.is_file():
                problems.append(f"{path}: missing ({sums}, line {n})")
            elif _sha256(path) != digest:
                problems.append(f"{path}: sha256 differs from {sums}, line {n}")
    return checked, problems


def _read_sums(path: Path) -> dict[str, str]:
    """An existing ``SHA256SUMS`` as {relative path: sha256} (an export adds to it)."""
    if not path.is_file():
        return {}
    pairs = (line.strip().partition("  ") for line in path.read_text(errors="replace").splitlines())
    return {name.removeprefix("./"): digest for digest, _, name in pairs if name}


def export_dataset(name: str, target: str | Path) -> list[Path]:
    """Write an embedded dataset (``sdd``, ``ethucy`` or ``ethucy:<scene>``) or the bundled
    examples (``examples``) out as plain files under ``target``, in the data-folder layout, with
    a ``SHA256SUMS`` per dataset. Files already there with the same bytes are kept; one with
    other bytes is an error before anything is written."""
    from lrvq.files import check_output, write_bytes_atomic

    target = Path(target)
    if name == "examples":
        plan = {target / f"{n}.csv": resources.example_file(n).read_bytes() for n in resources.example_names()}
    else:
        kind, _, scene = name.partition(":")
        if kind not in resources.embedded_datasets() or (scene and kind != "ethucy"):
            raise DataError(f"lrvq data export: {name!r} is not embedded in lrvq (embedded: "
                            f"{', '.join(resources.embedded_datasets())}, ethucy:<scene>, and examples)")
        prefix = f"{kind}/{scene}/" if scene else f"{kind}/"
        rels = [r for r in resources.embedded_manifest() if r.startswith(prefix)]
        if not rels:
            raise DataError(f"lrvq data export: no embedded files for {name!r}")
        plan = {target / r: resources.read_embedded(r) for r in rels}
        sums_file = target / kind / "SHA256SUMS"
        sums = _read_sums(sums_file) | {r.split("/", 1)[1]: resources.embedded_manifest()[r]["sha256"] for r in rels}
        plan[sums_file] = "".join(f"{digest}  {rel}\n" for rel, digest in sorted(sums.items())).encode()
    for path, data in plan.items():  # every refusal before the first write
        check_output(path)
        if path.is_file() and path.read_bytes() != data and path.name != "SHA256SUMS":
            raise DataError(f"{path} already exists with other content; export into an empty folder")
    written = []
    for path, data in plan.items():
        if path.is_file() and path.read_bytes() == data:
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(path, data)
        written.append(path)
    return written
