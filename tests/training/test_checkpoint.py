import json

import torch

from lrvq.training.checkpoint import (
    load_model_weights, load_optimizer_state, read_checkpoint, save_checkpoint, set_rng_state,
)  # the format names are re-exported here for training code


def _model():
    torch.manual_seed(0)
    return torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.ReLU(), torch.nn.Linear(4, 2))


def test_round_trip_weights_optimizer_and_rng(tmp_path):
    model = _model()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, betas=(0.5, 0.9))
    model(torch.randn(5, 3)).sum().backward()
    opt.step()
    path = tmp_path / "ckpt.safetensors"
    save_checkpoint(path, model, {"stage": "test", "epoch": 3}, opt)
    expected_draw = torch.rand(3)

    tensors, meta = read_checkpoint(path)
    assert meta["stage"] == "test" and meta["epoch"] == 3
    other = _model()
    torch.nn.init.zeros_(other[0].weight)
    load_model_weights(other, tensors)
    for a, b in zip(model.parameters(), other.parameters()):
        assert torch.equal(a, b)
    opt2 = torch.optim.AdamW(other.parameters(), lr=1e-3)
    load_optimizer_state(opt2, tensors, meta)
    assert opt2.param_groups[0]["betas"] == (0.5, 0.9)
    s1, s2 = opt.state_dict()["state"], opt2.state_dict()["state"]
    assert torch.equal(s1[0]["exp_avg"], s2[0]["exp_avg"])
    set_rng_state(tensors, meta["rng"])
    assert torch.equal(torch.rand(3), expected_draw)
    # the human-readable copy of the metadata sits beside it
    assert json.loads(path.with_suffix(".json").read_text())["epoch"] == 3


def test_write_leaves_no_temporary_files(tmp_path):
    save_checkpoint(tmp_path / "a.safetensors", _model(), {"stage": "test"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "a.safetensors"]
