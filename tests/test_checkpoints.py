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


def _mlp(width: int = 4):
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Linear(3, width), torch.nn.ReLU(), torch.nn.Linear(width, 2))


def _weights(model):
    return {f"model.{k}": v.detach().clone() for k, v in model.state_dict().items()}


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_weights_are_refused_naming_the_tensor(tmp_path, bad):
    tensors = _weights(_mlp())
    tensors["model.2.bias"][0] = bad
    path = tmp_path / "bad.safetensors"
    write_tensors(path, tensors, {"stage": "test"})
    with pytest.raises(ValueError, match=r"bad\.safetensors: weight 2\.bias holds NaN or infinite"):
        read_checkpoint(path)


def test_weights_of_another_architecture_are_a_clear_error(tmp_path):
    from lrvq.checkpoints import load_model_weights

    path = tmp_path / "small.safetensors"
    write_tensors(path, _weights(_mlp()), {"stage": "test"})
    with pytest.raises(ValueError, match=r"small\.safetensors: its weights do not fit .*different model config"):
        load_model_weights(_mlp(8), read_checkpoint(path)[0], path)


def test_export_refuses_to_overwrite_its_source(tmp_path):
    from lrvq.files import OutputError
    from lrvq.checkpoints import export_checkpoint

    path = tmp_path / "last.safetensors"
    write_tensors(path, {**_weights(_mlp()), "optim.0.step": torch.tensor(1.0)}, {"stage": "prior"})
    before = path.read_bytes()
    with pytest.raises(OutputError, match="would replace .*, a file this command reads"):
        export_checkpoint(path, path)
    assert path.read_bytes() == before


def test_export_drops_the_machines_data_folder(tmp_path):
    """An exported file carries no data path of the machine it was trained on; the rest of the
    config and the weights are kept."""
    from lrvq.checkpoints import export_checkpoint

    src = tmp_path / "run" / "best.safetensors"
    src.parent.mkdir()
    config = {"data": {"dataset": "sdd", "data_dir": "/home/someone/data"}, "model": {"d_model": 4}}
    write_tensors(src, _weights(_mlp()), {"stage": "prior", "config": config})
    out = export_checkpoint(src, tmp_path / "shipped.safetensors", half=False)
    tensors, meta = read_checkpoint(out)
    assert meta["config"] == {"data": {"dataset": "sdd", "data_dir": None}, "model": {"d_model": 4}}
    assert all(torch.equal(tensors[k], v) for k, v in _weights(_mlp()).items())
    assert read_checkpoint(src)[1]["config"]["data"]["data_dir"] == "/home/someone/data"  # source untouched


@pytest.mark.parametrize("key, value", [("d_model", 10**9), ("layers", 10**6), ("codebook_size", 10**9)])
def test_size_like_metadata_is_bounded_before_anything_is_built(tmp_path, key, value):
    """Round three: a crafted file claiming a huge model is refused by the config's bounds, at once,
    naming the file and the key (before: a storage overflow, or minutes building a million layers)."""
    import lrvq
    from lrvq.checkpoints import resolve_checkpoint

    tensors, meta = read_checkpoint(resolve_checkpoint("ethucy-hotel"))
    meta["config"]["model"][key] = value
    write_tensors(tmp_path / "evil.safetensors", tensors, meta)
    with pytest.raises(ValueError, match=rf"evil.safetensors: its config: config key model.{key} must be >= "):
        lrvq.load(str(tmp_path / "evil.safetensors"))
