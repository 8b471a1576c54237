"""Config validation: every numeric setting is checked (type and range) when a config is built."""

import pytest

from lrvq.config import RANGES, Config, ConfigError


@pytest.mark.parametrize("override, message", [
    ("train.epochs=0", r"train\.epochs must be >= 1"),
    ("train.epochs=true", r"train\.epochs expects an integer"),
    ("train.batch_size=0", r"train\.batch_size must be >= 1"),
    ("train.batch_size=2.5", r"train\.batch_size expects an integer"),
    ("train.lr=0", r"train\.lr must be in \(0, 1\]"),
    ("train.betas=[0.5, 1.5]", r"train\.betas must be in \[0, 1\)"),
    ("train.betas=[0.5]", r"train\.betas must be two numbers"),
    ("train.seed=-1", r"train\.seed must be an integer in \[0, 2\^32\)"),
    ("data.val_fraction=1", r"data\.val_fraction must be in \[0, 1\)"),
    ("data.val_by=game", r"data\.val_by must be one of scene, video"),
    ("data.hold_out=zara1", r"data\.hold_out must be one of , eth, hotel, univ, zara"),
    ("model.dropout=1.5", r"model\.dropout must be in \[0, 1\)"),
    ("model.heads=3", r"model\.d_model \(64\) must be a multiple of model\.heads \(3\)"),
    ("model.scale=0", r"model\.scale must be > 0"),
    ("model.speed_frame=-0.1", r"model\.speed_frame must be >= 0"),
    ("prior.k=500", r"prior\.k \(500\) must be <= prior\.samples"),
    ("prior.select=best", r"prior\.select must be one of kmeans, kmeans-scene, medoid-scene, uniform, learned, learned-scene, none"),
    ("prior.select=none,kmeans", r"prior\.select must be one of .* without none"),
    ("train.device=gpu", r"train\.device must be cpu, cuda"),
    ("train.out_dir=5", r"train\.out_dir expects a string"),
])
def test_bad_values_name_their_key(override, message):
    with pytest.raises(ConfigError, match=message):
        Config.load(None, [override])


def test_yaml_1_1_exponents_and_ints_are_numbers():
    cfg = Config.load(None, ["train.lr=5e-4", "train.weight_decay=0", "model.scale=null"])
    assert cfg.train.lr == 5e-4 and isinstance(cfg.train.weight_decay, float) and cfg.model.scale is None


def test_every_range_names_a_real_field():
    fields = set()
    for section, values in Config().to_dict().items():
        fields |= {f"{section}.{k}" for k in values}
    assert set(RANGES) <= fields
    Config().validate()  # the defaults are valid


def test_unknown_key_is_a_config_error_not_a_key_error():
    with pytest.raises(ConfigError, match="unknown config key 'train.nope'"):
        Config.load(None, ["train.nope=1"])


def test_select_names_match_the_sampler():
    """config names the selections without importing torch; they must be the sampler's."""
    from lrvq.config import _SELECT_NAMES
    from lrvq.sampling import SCENE_COHERENT

    assert set(_SELECT_NAMES) == set(SCENE_COHERENT)
    assert Config.load(None, ["prior.select=kmeans,kmeans-scene"]).prior.select == "kmeans,kmeans-scene"


def test_a_bundled_config_is_named_without_a_path(tmp_path, monkeypatch):
    """--config sdd-fast works from any folder (the configs ship inside the package); a file of
    that name in the working folder wins; an unknown name lists the bundled ones."""
    from lrvq.config import Config, ConfigError, config_path

    monkeypatch.chdir(tmp_path)
    for name in ("sdd-fast", "sdd-fast.yaml", "configs/sdd-fast.yaml"):
        assert Config.load(name).train.out_dir == "runs/sdd-fast"
    (tmp_path / "sdd-fast.yaml").write_text("train:\n  out_dir: runs/mine\n")
    assert config_path("sdd-fast.yaml").resolve() == tmp_path / "sdd-fast.yaml"
    with pytest.raises(ConfigError, match=r"not the name of a bundled config \(ethucy, ethucy-cpu, .*sdd-fast\)"):
        Config.load("nope")
