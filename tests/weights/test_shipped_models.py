"""Every shipped model loads by name and forecasts (no dataset needed)."""

import pytest
import torch

from lrvq.checkpoints import load_forecaster
from lrvq.checkpoints import resolve_checkpoint
from lrvq.resources import shipped_models as shipped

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
    (weights/sample_steps.json); the same weights under another path keep their own."""
    import json
    import shutil

    import lrvq
    from lrvq.checkpoints import validated_sample_steps
    from lrvq.resources import weights_dir

    table = weights_dir() / "sample_steps.json"
    if not table.is_file():
        pytest.skip("no validation table shipped")
    for name, entry in json.loads(table.read_text())["models"].items():
        assert validated_sample_steps(resolve_checkpoint(name)) == entry["steps"]
        assert lrvq.load(name).model.sample_steps == entry["steps"]
    name = next(iter(json.loads(table.read_text())["models"]))
    copy = tmp_path / f"{name}.safetensors"
    shutil.copy(resolve_checkpoint(name), copy)
    assert validated_sample_steps(copy) is None
    from lrvq.api import recorded_sampling

    own, meta = load_forecaster(copy)  # its config's steps, or a reducer file's: those its guesses were drawn with
    assert lrvq.load(str(copy)).model.sample_steps == recorded_sampling(meta).get("steps", own.sample_steps)


def _shipped_pair(tmp_path, monkeypatch, entry_a: dict):
    """Two copies of a shipped model, "a" with the validation-table entry ``entry_a`` and "b" with
    steps only, as the shipped models (the weights folder pointed at tmp_path)."""
    import json
    import shutil

    from lrvq import checkpoints as weights, resources

    for stem in ("a", "b"):
        shutil.copy(resolve_checkpoint(shipped()[0]), tmp_path / f"{stem}.safetensors")
    (tmp_path / "sample_steps.json").write_text(json.dumps({"models": {"a": entry_a, "b": {"steps": 4}}}))
    monkeypatch.setattr(resources, "weights_dir", lambda: tmp_path)
    return weights


def test_a_validated_temperature_is_applied_by_load_and_can_be_overridden(tmp_path, monkeypatch):
    """A "temperature" in the validation table reaches the sampler of the shipped model it names
    (and only that one); ``lrvq.load(..., temperature=)`` overrides it; nonsense is refused."""
    import lrvq

    weights = _shipped_pair(tmp_path, monkeypatch, {"steps": 3, "temperature": 0.7})
    assert weights.validated_sampling(tmp_path / "a.safetensors") == {"steps": 3, "temperature": 0.7}
    a = lrvq.load("a")
    assert (a.model.sample_steps, a.model.sample_temperature) == (3, 0.7)
    assert a.predictor().params()["temperature"] == 0.7  # recorded in every results file
    b = lrvq.load("b")
    assert (b.model.sample_steps, b.model.sample_temperature) == (4, 1.0)
    assert "temperature" not in b.predictor().params()
    assert lrvq.load("a", temperature=1.0).model.sample_temperature == 1.0
    assert lrvq.load("b", temperature=0.5).model.sample_temperature == 0.5
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="temperature must be a positive number"):
            lrvq.load("a", temperature=bad)


def test_a_validated_guidance_is_read_and_refused_for_a_prior_without_a_null_memory(tmp_path, monkeypatch):
    """A "guidance" in the validation table is read like the other knobs; lrvq.load applies it
    only to a prior trained with context dropout, so for the shipped (plain) prior it is a clear
    error unless overridden by guidance=1; nonsense is refused."""
    import lrvq

    weights = _shipped_pair(tmp_path, monkeypatch, {"steps": 3, "guidance": 2.0})
    assert weights.validated_sampling(tmp_path / "a.safetensors") == {"steps": 3, "guidance": 2.0}
    with pytest.raises(ValueError, match="trained without context dropout"):
        lrvq.load("a")
    assert lrvq.load("a", guidance=1.0).model.guidance == 1.0
    assert lrvq.load("b").model.guidance == 1.0
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="guidance must be a number >= 0"):
            lrvq.load("b", guidance=bad)


@pytest.mark.parametrize("key, argument, chosen, default, other, bads, message", [
    ("kmeans_time_weight", "time_weight", 1.5, 0.0, 2.0, (-1.0, float("nan"), float("inf")),
     "time_weight must be a number >= 0"),
    ("kmeans_restarts", "kmeans_restarts", 10, 1, 4, (0, -2, 1.5, True), "kmeans_restarts must be a positive integer"),
])
def test_a_validated_kmeans_knob_is_applied_by_load_and_can_be_overridden(tmp_path, monkeypatch, key, argument,
                                                                        chosen, default, other, bads, message):
    """A "kmeans_time_weight" or "kmeans_restarts" in the validation table (the model's attribute of
    the same name) reaches the per-agent k-means of the shipped model it names (only that one) and its
    results' params; ``lrvq.load(..., time_weight= / kmeans_restarts=)`` overrides it; a value out of
    range is refused."""
    import lrvq

    weights = _shipped_pair(tmp_path, monkeypatch, {"steps": 3, key: chosen})
    assert weights.validated_sampling(tmp_path / "a.safetensors") == {"steps": 3, key: chosen}
    a, b = lrvq.load("a"), lrvq.load("b")
    assert getattr(a.model, key) == chosen and a.predictor().params()[key] == chosen
    assert key not in a.predictor(select="kmeans-scene").params()  # per-agent k-means only
    assert getattr(b.model, key) == default and key not in b.predictor().params()
    assert getattr(lrvq.load("a", **{argument: default}).model, key) == default
    assert getattr(lrvq.load("b", **{argument: other}).model, key) == other
    for bad in bads:
        with pytest.raises(ValueError, match=message):
            lrvq.load("a", **{argument: bad})


def test_a_validated_speed_cap_is_applied_by_load_and_can_be_overridden(tmp_path, monkeypatch):
    """A "speed_cap" in the validation table reaches the model it names (every selection records it);
    ``lrvq.load(..., speed_cap=)`` overrides it, ``inf`` turning it off; nonsense is refused."""
    import lrvq

    weights = _shipped_pair(tmp_path, monkeypatch, {"steps": 3, "speed_cap": 0.6})
    assert weights.validated_sampling(tmp_path / "a.safetensors") == {"steps": 3, "speed_cap": 0.6}
    a, b = lrvq.load("a"), lrvq.load("b")
    assert a.model.speed_cap == 0.6 and b.model.speed_cap is None
    for select in ("kmeans", "kmeans-scene"):
        assert a.predictor(select=select).params()["speed_cap"] == 0.6
        assert "speed_cap" not in b.predictor(select=select).params()
    assert lrvq.load("a", speed_cap=float("inf")).model.speed_cap is None
    assert lrvq.load("b", speed_cap=0.3).model.speed_cap == 0.3
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="speed_cap must be a positive number"):
            lrvq.load("a", speed_cap=bad)


def test_several_selections_record_the_time_weight_on_per_agent_kmeans_only(tmp_path, monkeypatch):
    """One draw scored by several selections: only the per-agent k-means results carry the
    time weight (the scene-level reductions never use it)."""
    import json
    import shutil

    import lrvq
    from lrvq import resources
    from tests import synthetic

    shutil.copy(resolve_checkpoint("ethucy-eth"), tmp_path / "a.safetensors")  # 8 past, 12 future steps
    (tmp_path / "sample_steps.json").write_text(json.dumps({"models": {"a": {"steps": 2, "kmeans_time_weight": 0.5}}}))
    monkeypatch.setattr(resources, "weights_dir", lambda: tmp_path)
    model = lrvq.load("a")
    runs = lrvq.evaluate_selections(model, synthetic.scenes(2), k=3, samples=6, selects=("kmeans", "kmeans-scene"),
                                    allow_other_dataset=True)
    assert runs[0].extra["params"]["kmeans_time_weight"] == 0.5
    assert "kmeans_time_weight" not in runs[1].extra["params"]


def test_a_validated_reduction_and_number_of_guesses_are_the_defaults(tmp_path, monkeypatch):
    """"select" and "samples" in the validation table become the shipped model's defaults of
    predict / evaluate (the learned reducer where validation chose it); the others keep kmeans, 200."""
    import lrvq

    weights = _shipped_pair(tmp_path, monkeypatch, {"steps": 3, "select": "kmeans-scene", "samples": 50})
    assert weights.validated_sampling(tmp_path / "a.safetensors") == {"steps": 3, "select": "kmeans-scene",
                                                                       "samples": 50}
    a, b = lrvq.load("a"), lrvq.load("b")
    assert (a.default_select, a.default_samples) == ("kmeans-scene", 50)
    assert a.predictor().params()["select"] == "kmeans-scene" and a.predictor().params()["samples"] == 50
    assert (b.default_select, b.default_samples) == ("kmeans", 200)  # with or without a reducer in the file


def test_a_shipped_reducer_is_the_default_only_where_its_validation_entry_says_so(tmp_path, monkeypatch):
    """A shipped file that carries a learned reducer forecasts with k-means unless its entry of the
    validation table names ``select``; the same file under another path (a user's checkpoint) uses
    the reducer it carries."""
    import json
    import shutil

    import lrvq
    from lrvq import resources

    source = resolve_checkpoint("nfl")
    for stem in ("a", "b"):
        shutil.copy(source, tmp_path / f"{stem}.safetensors")
    shutil.copy(source, tmp_path / "c.safetensors")  # shipped, with no entry at all
    entries = {"a": {"steps": 3}, "b": {"steps": 3, "select": "learned", "samples": 50}}
    (tmp_path / "sample_steps.json").write_text(json.dumps({"models": entries}))
    monkeypatch.setattr(resources, "weights_dir", lambda: tmp_path)
    a, b, c = lrvq.load("a"), lrvq.load("b"), lrvq.load("c")
    assert a.model.reducer is not None and (a.default_select, a.default_samples) == ("kmeans", 200)
    assert (b.default_select, b.default_samples) == ("learned", 50)
    assert c.model.reducer is not None and c.default_select == "kmeans"
    other = tmp_path / "user" / "a.safetensors"
    other.parent.mkdir()
    shutil.copy(source, other)
    assert lrvq.load(str(other)).default_select == "learned"
