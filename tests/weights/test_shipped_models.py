"""Every shipped model loads by name and forecasts (no dataset needed)."""

import pytest
import torch

from lrvq.checkpoints import load_forecaster
from lrvq.weights import resolve_checkpoint, shipped

torch.set_num_threads(1)


def test_the_models_named_in_the_readme_are_shipped():
    assert {"sdd", "nfl", "nba-cle"} <= set(shipped())


@pytest.mark.parametrize("name", shipped())
def test_shipped_model_forecasts_a_random_walk_scene(name):
    model, meta = load_forecaster(resolve_checkpoint(name))
    info = meta["info"]
    assert info["name"] == name.replace("ethucy-", "ethucy:")
    assert all(p.dtype == torch.float32 for p in model.parameters())  # float16 files load as float32
    gen = torch.Generator().manual_seed(0)
    steps = torch.randn(2, 3, info["past_len"], 2, generator=gen) * info["scale"] / 20
    past = steps.cumsum(2)
    mask = torch.tensor([[True, True, True], [True, True, False]])
    pred = model.forecast(past, mask, k=4, num_samples=8, select="kmeans", steps=2, generator=gen)
    assert pred.shape == (2, 3, 4, info["future_len"], 2)
    assert torch.isfinite(pred[mask]).all()
    # forecasts start near the last observed position, in the data's own unit
    first = pred[mask][:, :, 0]
    last = past[mask][:, None, -1]
    assert ((first - last).norm(dim=-1) < 2 * info["scale"]).all()


def test_shipped_default_steps_come_from_the_validation_table(tmp_path):
    """lrvq.load gives a shipped model the reverse steps chosen on validation
    (weights/sample_steps.json); the same weights under another path keep their config's."""
    import json
    import shutil

    import lrvq
    from lrvq.weights import WEIGHTS_DIR, validated_sample_steps

    table = WEIGHTS_DIR / "sample_steps.json"
    if not table.is_file():
        pytest.skip("no validation table shipped")
    for name, entry in json.loads(table.read_text())["models"].items():
        assert validated_sample_steps(resolve_checkpoint(name)) == entry["steps"]
        assert lrvq.load(name).model.sample_steps == entry["steps"]
    name = next(iter(json.loads(table.read_text())["models"]))
    copy = tmp_path / f"{name}.safetensors"
    shutil.copy(resolve_checkpoint(name), copy)
    assert validated_sample_steps(copy) is None
    own, _ = load_forecaster(copy)
    assert lrvq.load(str(copy)).model.sample_steps == own.sample_steps
