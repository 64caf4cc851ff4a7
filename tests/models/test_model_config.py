"""ModelConfig: presets, files, validation."""

from __future__ import annotations

import json

import pytest

from cpmlang.errors import CpmError
from cpmlang.models.config import PRESETS, ModelConfig, preset, resolve_config


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_build_and_round_trip(name):
    config = preset(name)
    assert config.name == name
    assert ModelConfig.from_dict(config.to_dict()) == config
    assert json.loads(json.dumps(config.to_dict())) == config.to_dict()


def test_small_preset_is_cpu_sized():
    config = preset("small")
    assert (config.encoder, config.num_points) == ("pointnet", 256)
    assert config.encoder_options["widths"] == [64, 128, 256]


def test_tiny_preset_is_tiny():
    config = preset("tiny")
    assert config.num_points == 32 and config.num_layers == 1
    assert max(config.encoder_options["widths"]) <= 16


def test_yaml_file_with_base(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("base: small\nnum_layers: 2\nlr: 3.0e-4\nprecision: 32-true\n")
    config = resolve_config(str(path))
    assert config.num_layers == 2 and config.lr == 3e-4 and config.precision == "32-true"
    assert config.encoder == "pointnet" and config.num_points == 256  # from the base


def test_json_file(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(preset("tiny").to_dict()))
    assert ModelConfig.from_file(path) == preset("tiny")


def test_unknown_key_names_it(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("base: tiny\nnum_layer: 2\n")
    with pytest.raises(CpmError, match=r"bad.yaml: unknown key 'num_layer'; did you mean 'num_layers'\?"):
        resolve_config(path)


def test_wrong_type_names_the_key():
    with pytest.raises(CpmError, match="num_layers has the wrong type"):
        ModelConfig.from_dict({"num_layers": "four"})
    with pytest.raises(CpmError, match="lr has the wrong type"):
        ModelConfig.from_dict({"lr": True})
    assert ModelConfig.from_dict({"lr": 1}).lr == 1.0  # an int where a float goes is fine


def test_inconsistent_values():
    with pytest.raises(CpmError, match="divisible by num_heads"):
        preset("paper").replace(num_heads=3)
    with pytest.raises(CpmError, match="unknown encoder 'pointnett'; did you mean 'pointnet'"):
        preset("tiny").replace(encoder="pointnett")
    with pytest.raises(CpmError, match="loss"):
        preset("tiny").replace(loss="l1")


def test_resolve_config_forms():
    assert resolve_config(None).name == "small"
    assert resolve_config("tiny") == preset("tiny")
    spec_entry = {"config": "tiny", "num_layers": 2}  # a primitive's spec.yaml `model:` entry
    assert resolve_config(spec_entry).num_layers == 2
    with pytest.raises(CpmError, match="did you mean 'small'"):
        resolve_config("smal")


def test_schedule_from_config():
    schedule = preset("paper").make_schedule()
    assert schedule.num_steps == 200 and schedule.config.beta_end == 0.02
