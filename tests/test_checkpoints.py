"""The checkpoint format (one writer, one reader) and loading trained models for use."""

import json

import pytest
import torch
from safetensors import safe_open

from lrvq.checkpoints import META_KEY, load_forecaster, load_vqvae, read_checkpoint, write_tensors

torch.set_num_threads(1)


def test_write_tensors_round_trip_without_temporary_files(tmp_path):
    path = tmp_path / "x.safetensors"
    tensors = {"model.w": torch.arange(6.0).view(2, 3), "model.n": torch.tensor([1, 2])}
    write_tensors(path, tensors, {"stage": "prior", "note": "ü"})
    back, meta = read_checkpoint(path)
    assert meta == {"stage": "prior", "note": "ü"}
    assert back.keys() == tensors.keys() and all(torch.equal(back[k], tensors[k]) for k in tensors)
    with safe_open(str(path), "pt") as f:  # the metadata is plain JSON under one key
        assert json.loads(f.metadata()[META_KEY])["stage"] == "prior"
    assert [p.name for p in tmp_path.iterdir()] == ["x.safetensors"]


def test_foreign_or_missing_files_give_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        read_checkpoint(tmp_path / "missing.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x80\x04not a safetensors file")  # a pickle header: must not be unpickled
    with pytest.raises(ValueError, match="not a readable safetensors"):
        read_checkpoint(bad)
    bare = tmp_path / "bare.safetensors"
    from safetensors.torch import save_file

    save_file({"a": torch.zeros(1)}, str(bare))
    with pytest.raises(ValueError, match="without lrvq metadata"):
        read_checkpoint(bare)


def test_loaders_check_the_stage(tiny_runs):
    root = tiny_runs.root
    model, meta = load_forecaster(root / "prior" / "best.safetensors")
    assert meta["stage"] == "prior" and not model.training
    vq, vq_meta = load_vqvae(root / "vqvae" / "best.safetensors")
    assert vq_meta["stage"] == "vqvae" and not vq.training
    with pytest.raises(ValueError, match="not a stage-2"):
        load_forecaster(root / "vqvae" / "best.safetensors")
    with pytest.raises(ValueError, match="not a stage-1"):
        load_vqvae(root / "prior" / "best.safetensors")
