"""The files shipped inside the package, all found through lrvq.resources."""

from __future__ import annotations

import ast
import hashlib
import lzma
import shutil
from pathlib import Path

import pytest

from lrvq import resources

SRC = Path(resources.__file__).resolve().parent
SHARED = [p / "shared" / "data" for p in (Path.cwd().resolve(), *Path.cwd().resolve().parents)]


def test_every_manifest_entry_is_shipped_and_decompresses_to_its_checksum():
    manifest = resources.embedded_manifest()
    assert {rel.split("/")[0] for rel in manifest} == {"sdd", "ethucy"}
    assert {"sdd/test_trajnet.csv", "sdd/train_trajnet.csv", "ethucy/eth/test/biwi_eth.txt"} <= set(manifest)
    assert len([r for r in manifest if r.startswith("ethucy/")]) == 74  # the five leave-one-out folders
    for rel, entry in manifest.items():
        raw = lzma.decompress(resources.embedded_file(rel).read_bytes())
        assert hashlib.sha256(raw).hexdigest() == entry["sha256"] and len(raw) == entry["size"], rel


def test_the_embedded_data_is_small_and_stores_repeated_files_once():
    stored = {resources.embedded_file(rel) for rel in resources.embedded_manifest()}
    assert len(stored) == 24  # 2 SDD files, 22 distinct ETH/UCY files for 74 names
    assert sum(p.stat().st_size for p in stored) <= 10_000_000
    assert resources.terms_file("sdd").is_file() and resources.terms_file("ethucy").is_file()
    assert "CC BY-NC-SA 3.0" in resources.terms_file("sdd").read_text()


def test_the_embedded_files_equal_the_data_folder_wherever_it_exists():
    """Identical content: each embedded file's SHA-256 is the one the data folder's SHA256SUMS lists."""
    folder = next((p for p in SHARED if (p / "sdd" / "SHA256SUMS").is_file()), None)
    if folder is None:
        pytest.skip("no shared/data folder with SHA256SUMS above the working folder")
    manifest = resources.embedded_manifest()
    for dataset in ("sdd", "ethucy"):
        sums = {}
        for line in (folder / dataset / "SHA256SUMS").read_text().splitlines():
            digest, _, name = line.partition("  ")
            sums[f"{dataset}/{name.removeprefix('./')}"] = digest
        ours = {rel: e["sha256"] for rel, e in manifest.items() if rel.startswith(dataset + "/")}
        assert all(sums[rel] == digest for rel, digest in ours.items())
        needed = {rel for rel in sums if rel.endswith((".csv", ".txt")) and not rel.endswith("H_SDD.txt")}
        assert needed == set(ours)  # every file a reader needs, and nothing else


def test_a_damaged_embedded_file_names_the_file_and_says_to_reinstall(tmp_path, monkeypatch):
    copy = tmp_path / "embedded"
    shutil.copytree(resources.embedded_dir(), copy)
    target = copy / "sdd" / "test_trajnet.csv.xz"
    raw = bytearray(lzma.decompress(target.read_bytes()))
    raw[1000] ^= 1  # one flipped bit, recompressed: a valid xz file with other content
    target.write_bytes(lzma.compress(bytes(raw)))
    monkeypatch.setattr(resources, "embedded_dir", lambda: copy)
    with pytest.raises(resources.DamagedInstall, match=r"test_trajnet.csv.xz fails its checksum.*reinstall lrvq"):
        resources.read_embedded("sdd/test_trajnet.csv")
    target.write_bytes(b"not xz")
    with pytest.raises(resources.DamagedInstall, match=r"test_trajnet.csv.xz is damaged.*reinstall"):
        resources.read_embedded("sdd/test_trajnet.csv")
    target.unlink()
    with pytest.raises(resources.DamagedInstall, match=r"test_trajnet.csv.xz .*is missing.*reinstall"):
        resources.read_embedded("sdd/test_trajnet.csv")


def test_models_configs_and_examples_by_name():
    assert {"sdd", "nfl", "nba-cle", "ethucy-eth"} <= set(resources.shipped_models())
    assert resources.is_shipped(resources.shipped_model("sdd"))
    assert "models" in resources.sample_steps_table()
    for name in ("sdd-fast", "sdd-fast.yaml", "configs/sdd-fast.yaml"):
        assert resources.config_file(name).name == "sdd-fast.yaml"
    assert resources.config_file("nope") is None
    assert resources.example_file("sdd_nexus_3").read_text().startswith("scene,frame,agent_id,x,y")
    with pytest.raises(FileNotFoundError, match="sdd_nexus_3"):
        resources.example_file("nope")


def test_no_module_guesses_the_repository_root_and_no_import_circle_is_left():
    """Shipped files are found through importlib.resources only: no ``__file__`` parents walk
    up to a checkout, and the old weights <-> checkpoints circle is gone (weights/ holds data only)."""
    for path in SRC.rglob("*.py"):
        text = path.read_text()
        assert ".parents[" not in text and "REPO_ROOT" not in text, path
    assert not (SRC / "weights" / "__init__.py").exists()
    imports = {n.module for n in ast.walk(ast.parse((SRC / "checkpoints.py").read_text()))
               if isinstance(n, ast.ImportFrom) and n.module}
    assert not any(m.startswith("lrvq.weights") for m in imports)
