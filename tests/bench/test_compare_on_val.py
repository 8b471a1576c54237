"""bench/compare_on_val.py: the validation split is the models' own, never one they trained on."""

import copy
import re
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import lrvq

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "bench" / "compare_on_val.py"


@pytest.fixture(scope="module")
def compare():
    spec = importlib.util.spec_from_file_location("compare_on_val", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def shipped():
    # sdd: data.val_by=video; nfl: val_by=scene; ethucy-eth and -hotel: one family, other fit splits
    return {n: lrvq.load(n) for n in ("sdd", "nfl", "ethucy-eth", "ethucy-hotel")}


def test_dataset_and_carving_come_from_the_models(compare, shipped):
    split = dict(val_fraction=0.1, split_seed=0)
    assert compare.validation_of({"sdd": shipped["sdd"]}, None, None) == dict(dataset="sdd", val_by="video", **split)
    assert compare.validation_of({"nfl": shipped["nfl"]}, "nfl", "scene") == dict(dataset="nfl", val_by="scene", **split)
    # a checkpoint written before data.val_by existed was carved by scenes
    old = copy.copy(shipped["ethucy-eth"])
    old.meta = copy.deepcopy(old.meta)
    old.meta["config"]["data"].pop("val_by", None)
    assert compare.validation_of({"eth": old}, None, None)["val_by"] == "scene"
    assert compare.validation_of({"eth": old}, None, "scene")["val_by"] == "scene"


def test_other_splits_are_refused(compare, shipped):
    with pytest.raises(ValueError, match="--val-by scene: .*val_by=video"):
        compare.validation_of({"sdd": shipped["sdd"]}, None, "scene")  # its training videos' scenes
    with pytest.raises(ValueError, match="--dataset nba-cle: the models were trained on sdd"):
        compare.validation_of({"sdd": shipped["sdd"]}, "nba-cle", None)
    with pytest.raises(ValueError, match="different fit splits.*ethucy:eth.*ethucy:hotel"):
        compare.validation_of({"a": shipped["ethucy-eth"], "b": shipped["ethucy-hotel"]}, None, None)
    other_seed = copy.copy(shipped["sdd"])
    other_seed.meta = copy.deepcopy(other_seed.meta)
    other_seed.meta["config"]["data"]["split_seed"] = 1
    with pytest.raises(ValueError, match="different fit splits.*split_seed=1"):
        compare.validation_of({"sdd": shipped["sdd"], "seed1": other_seed}, None, None)


def test_a_held_out_location_is_part_of_the_split(compare, shipped):
    fold = copy.copy(shipped["ethucy-eth"])
    fold.meta = copy.deepcopy(fold.meta)
    fold.meta["config"]["data"]["hold_out"] = "zara"
    assert compare.validation_of({"fold": fold}, None, None) == dict(
        dataset="ethucy:eth", val_by="scene", val_fraction=0.1, split_seed=0, hold_out="zara")
    assert "hold_out" not in compare.validation_of({"eth": shipped["ethucy-eth"]}, None, None)
    with pytest.raises(ValueError, match="different fit splits.*hold_out=zara"):  # it trained on other scenes
        compare.validation_of({"fold": fold, "eth": shipped["ethucy-eth"]}, None, None)


def test_scenes_are_the_first_n_or_a_seeded_draw(compare):
    from tests.synthetic import scenes as synthetic_scenes

    scenes = synthetic_scenes(20)
    first = compare.pick_scenes(scenes, 5, None)
    assert torch.equal(first.scenes.past, scenes.scenes.past[:5])
    drawn = compare.pick_scenes(scenes, 5, 3)
    again = compare.pick_scenes(scenes, 5, 3)
    assert len(drawn) == 5 and torch.equal(drawn.scenes.past, again.scenes.past)
    assert not torch.equal(drawn.scenes.past, first.scenes.past)
    assert not torch.equal(drawn.scenes.past, compare.pick_scenes(scenes, 5, 4).scenes.past)
    assert len(compare.pick_scenes(scenes, 50, 3)) == 20


def test_the_script_stops_before_scoring(tmp_path):
    out = tmp_path / "val.json"
    r = subprocess.run([sys.executable, str(SCRIPT), "sdd", "nfl", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "different fit splits" in r.stderr and not out.exists()


def test_models_are_scored_at_their_own_temperature_unless_told(compare, shipped):
    """Without --temperatures a shipped model samples as it ships (its validated temperature),
    so `compare_on_val.py sdd` scores the shipped sampler, not the paper's."""
    from lrvq.checkpoints import resolve_checkpoint, validated_sampling

    for name, model in shipped.items():
        own = validated_sampling(resolve_checkpoint(name)).get("temperature", 1.0)
        assert compare.temperatures(model, None) == [own]
    assert compare.temperatures(shipped["sdd"], [0.8, 1.0]) == [0.8, 1.0]


def test_models_are_scored_at_their_own_time_weight_unless_told(compare, shipped):
    """Likewise the per-agent k-means time weight: a shipped model's validated one (else 0)."""
    from lrvq.checkpoints import resolve_checkpoint, validated_sampling

    for name, model in shipped.items():
        own = validated_sampling(resolve_checkpoint(name)).get("kmeans_time_weight", 0.0)
        assert compare.time_weights(model, None) == [own]
    assert compare.time_weights(shipped["sdd"], [0.0, 1.5]) == [0.0, 1.5]


def test_models_are_scored_at_their_own_kmeans_restarts_unless_told(compare, shipped):
    """Likewise the number of per-agent k-means runs: a shipped model's validated one (else 1)."""
    from lrvq.checkpoints import resolve_checkpoint, validated_sampling

    for name, model in shipped.items():
        own = validated_sampling(resolve_checkpoint(name)).get("kmeans_restarts", 1)
        assert compare.kmeans_restarts(model, None) == [own]
    assert compare.kmeans_restarts(shipped["sdd"], [1, 10]) == [1, 10]


def test_models_are_scored_at_their_own_speed_cap_unless_told(compare, shipped):
    from lrvq.checkpoints import resolve_checkpoint, validated_sampling

    for name, model in shipped.items():
        assert compare.speed_caps(model, None) == [validated_sampling(resolve_checkpoint(name)).get("speed_cap")]
    assert compare.speed_caps(shipped["sdd"], [float("inf"), 0.6]) == [None, 0.6]


def test_models_are_scored_at_their_own_guidance_unless_told(compare, shipped):
    for name, model in shipped.items():
        assert compare.guidances(model, None) == [model.model.guidance] == [1.0]  # no shipped prior is guided
    assert compare.guidances(shipped["sdd"], [1.0, 2.0]) == [1.0, 2.0]


def test_stretched_scales_every_scene_about_its_centre(compare):
    from lrvq.data.augment import scene_centre
    from lrvq.data.stats import scene_step_length
    from tests.synthetic import scenes

    val = scenes(5, max_agents=3, seed=2)
    twice = compare.stretched(val, 2.0).scenes
    b, m = val.scenes, val.scenes.agent_mask
    torch.testing.assert_close(scene_step_length(twice.past, m), 2 * scene_step_length(b.past, m))
    torch.testing.assert_close(scene_centre(twice.past, m), scene_centre(b.past, m))
    centre = scene_centre(b.past, m)
    torch.testing.assert_close((twice.future - centre)[m], 2 * (b.future - centre)[m])
    assert compare.stretched(val, 1.0) is val


@pytest.mark.parametrize("flags, message", [
    (["--frame-stride", "2"], "unknown option.*frame_stride.*'sdd'"),
    (["--frame-stride", "0"], "--frame-stride must be >= 1"),
    (["--stretch", "0"], "--stretch must be a positive number"),
    (["--speed-caps", "0"], "--speed-caps must be positive"),
    (["--held-out"], "--held-out: the models were not trained with data.hold_out"),
    (["--guidances", "-1"], "--guidances must be numbers >= 0"),
    (["--guidances", "1", "2"], "--guidances other than 1 need priors trained with prior.context_dropout > 0"),
])
def test_bad_validation_transforms_are_refused_before_scoring(tmp_path, flags, message):
    out = tmp_path / "val.json"
    r = subprocess.run([sys.executable, str(SCRIPT), "sdd", *flags, "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and re.search(message, r.stderr) and not out.exists()
