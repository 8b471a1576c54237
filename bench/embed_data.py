"""Write the datasets embedded in the package (``src/lrvq/embedded/``) from a data folder.

    python bench/embed_data.py ../shared/data

Only the files the readers need are stored: SDD's two TrajNet CSVs and every ETH/UCY text file
of the five leave-one-out folders. Each is xz-compressed (preset 9e, which is deterministic, so
a rerun on the same data writes the same bytes); an ETH/UCY file that repeats across folders
(the same bytes under the same name) is stored once. ``MANIFEST.json`` maps every file's path in
the data-folder layout (``ethucy/eth/train/biwi_hotel_train.txt``) to its stored file, and
records the SHA-256 and size of the *decompressed* bytes, which must equal the data folder's own
``SHA256SUMS``: this script refuses a source file whose checksum does not match it. The terms
and provenance files beside the data (``sdd/TERMS.md``, ``ethucy/TERMS.md``) are written by hand.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import lzma
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "src" / "lrvq" / "embedded"
DATASETS = {
    "sdd": ["sdd/train_trajnet.csv", "sdd/test_trajnet.csv"],
    "ethucy": None,  # every *.txt of ethucy/<scene>/<train|val|test>/
}


def _sums(folder: Path) -> dict[str, str]:
    """The ``SHA256SUMS`` of one dataset folder: relative path -> sha256."""
    out = {}
    for line in (folder / "SHA256SUMS").read_text().splitlines():
        digest, _, name = line.strip().partition("  ")
        out[name.removeprefix("./")] = digest
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path, help="the data folder (with sdd/ and ethucy/)")
    parser.add_argument("--out", type=Path, default=OUT, help=f"embedded folder (default: {OUT})")
    args = parser.parse_args(argv)
    files: dict[str, dict] = {}
    for name, wanted in DATASETS.items():
        folder = args.data / name
        sums = _sums(folder)
        rels = wanted or sorted(str(p.relative_to(args.data)) for p in folder.glob("*/*/*.txt"))
        for rel in rels:
            raw = (args.data / rel).read_bytes()
            digest = hashlib.sha256(raw).hexdigest()
            inner = rel.split("/", 1)[1]
            if sums.get(inner) != digest:
                print(f"{rel}: sha256 {digest} does not match {folder / 'SHA256SUMS'}", file=sys.stderr)
                return 1
            stored = f"{name}/{Path(rel).name}.xz"  # ETH/UCY: one stored file per distinct name
            clash = [e for e in files.values() if e["stored"] == stored and e["sha256"] != digest]
            if clash:
                print(f"{rel}: another file named {Path(rel).name} has other bytes", file=sys.stderr)
                return 1
            target = args.out / stored
            if not target.is_file() or lzma.decompress(target.read_bytes()) != raw:
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(lzma.compress(raw, preset=9 | lzma.PRESET_EXTREME))
            files[rel] = {"stored": stored, "sha256": digest, "size": len(raw)}
    manifest = {"format": 1, "files": dict(sorted(files.items()))}
    (args.out / "MANIFEST.json").write_text(json.dumps(manifest, indent=1) + "\n")
    stored = {e["stored"] for e in files.values()}
    total = sum((args.out / s).stat().st_size for s in stored)
    print(f"{len(files)} files ({sum(e['size'] for e in files.values()) / 1e6:.1f} MB) as {len(stored)} stored "
          f"files ({total / 1e6:.2f} MB) -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
