"""A primitive's files held to their contract: the sha256 is required, config.json's values are
type-checked naming the key, sizes are checked against the safetensors header before anything
is built, and an export replaces the previous one only once the new one is complete."""

from __future__ import annotations

import hashlib
import json
import os

import pytest
import torch
from testkit import edit_json

import cpmlang.models.io as io
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.io import WeightsError, load_primitive, save_primitive
from cpmlang.models.normalization import TangentNormalizer


def _normalizer():
    return TangentNormalizer(torch.zeros(2, 6, dtype=torch.float64), torch.ones(2, 6, dtype=torch.float64))


@pytest.fixture
def primitive(tmp_path, tiny_config):
    config = tiny_config()
    torch.manual_seed(0)
    model = PrimitiveDenoiser(config).eval()
    directory = tmp_path / "align"
    save_primitive(directory, model, _normalizer(), config, {})
    return directory, model, config


def _edit(directory, change):
    edit_json(directory / "config.json", change)


@pytest.fixture
def never_built_for_real(monkeypatch):
    """Fail (instead of allocating) if load_primitive builds a network outside the meta device."""
    real = io.PrimitiveDenoiser

    def guarded(config):
        if torch.empty(0).device.type != "meta":
            raise AssertionError(f"a network was built from an unchecked config ({config.ff_dim=}, {config.feature_dim=})")
        return real(config)

    monkeypatch.setattr(io, "PrimitiveDenoiser", guarded)


def test_the_sha256_is_required(primitive):
    directory = primitive[0]
    weights = directory / "model.safetensors"
    data = bytearray(weights.read_bytes())
    data[len(data) // 2] ^= 0x01  # a flipped bit in the tensor data...
    weights.write_bytes(bytes(data))
    _edit(directory, lambda info: info["weights"].pop("sha256"))  # ... and no hash recorded
    with pytest.raises(
        WeightsError,
        match=r"config.json: records no sha256 of model.safetensors.*"
        r"cpmlang train primitive align --resume.*sha256sum",
    ):
        load_primitive(directory)
    for bad in (123, "abc", None):
        _edit(directory, lambda info: info["weights"].__setitem__("sha256", bad))
        with pytest.raises(WeightsError, match=r"config.json: (weights.sha256 must be|records no sha256)"):
            load_primitive(directory)
    _edit(directory, lambda info: info.__setitem__("weights", [1]))
    with pytest.raises(WeightsError, match=r"config.json: weights must be an object"):
        load_primitive(directory)


@pytest.mark.parametrize(
    "changes",
    [
        {"ff_dim": 65536, "feature_dim": 65536},  # at the limits: a 16 GiB layer if it were built
        {"pose_hidden_dim": 65536},
        {"pos_dim": 20000},
        {"encoder_options": {"widths": [8, 65536]}},
    ],
)
def test_big_sizes_fail_on_the_header_before_anything_is_built(primitive, never_built_for_real, changes):
    directory = primitive[0]
    _edit(directory, lambda info: info["model"].update(changes))
    with pytest.raises(WeightsError, match=r"model.safetensors: does not match config.json: .*wrong shapes"):
        load_primitive(directory)


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("num_points", 10**9, r"num_points = 1000000000 is too large \(at most 8192\)"),
        ("diffusion_steps", 10**9, r"diffusion_steps = 1000000000 is too large"),
        ("num_layers", 10**6, r"num_layers = 1000000 is too large"),
        ("ff_dim", 10**12, r"ff_dim = 1000000000000 is too large"),
        ("encoder_options", {"widths": [8, 10**9]}, r"encoder_options.widths\[1\] = 1000000000 is too large"),
    ],
)
def test_sizes_beyond_the_limits_are_refused(primitive, never_built_for_real, key, value, message):
    directory = primitive[0]
    _edit(directory, lambda info: info["model"].__setitem__(key, value))
    with pytest.raises(WeightsError, match=r"config.json: .*" + message):
        load_primitive(directory)


@pytest.mark.parametrize(
    "section, key, value, message",
    [
        ("model", "ff_dim", "16", r"config.json: model: ff_dim has the wrong type \(str: '16'\)"),
        ("model", "ff_dim", [16], r"config.json: model: ff_dim has the wrong type \(list"),
        ("model", "ff_dim", None, r"config.json: model: ff_dim must not be null"),
        ("model", "num_points", 32.0, r"config.json: model: num_points has the wrong type \(float"),
        ("model", "encoder_options", {"widths": [[8]]}, r"config.json: .*encoder_options.widths\[0\] must be a number"),
        ("model", "encoder_options", "pointnet", r"config.json: model: encoder_options has the wrong type"),
        ("schedule", "num_steps", "200", r"config.json: schedule: num_steps has the wrong type \(str"),
        ("schedule", "beta_start", None, r"config.json: schedule: beta_start has the wrong type \(null"),
        ("schedule", "variance", 3, r"config.json: schedule: variance has the wrong type \(int"),
        (None, "format_version", "1", r"config.json: format_version must be an integer"),
        (None, "relation", ["align"], r"config.json: relation must be a string"),
        (None, "normalizer", [1], r"config.json: normalizer must be an object"),
        ("normalizer", "min_std", "small", r"config.json: normalizer.min_std must be a list of 6 numbers"),
        (None, "model", None, r"config.json: missing or invalid 'model' section"),
    ],
)
def test_values_of_the_wrong_type_name_the_file_and_key(primitive, never_built_for_real, section, key, value, message):
    directory = primitive[0]
    _edit(directory, lambda info: (info[section] if section else info).__setitem__(key, value))
    with pytest.raises(WeightsError, match=message):
        load_primitive(directory)


def _files(directory):
    return {p.name: p.read_bytes() for p in directory.iterdir()}


def test_an_export_killed_while_writing_leaves_the_previous_primitive(primitive, monkeypatch):
    directory, model, config = primitive
    before = _files(directory)
    torch.manual_seed(1)
    other = PrimitiveDenoiser(config).eval()
    calls = []
    real_fsync = os.fsync

    def dying(fd):
        calls.append(fd)
        if len(calls) == 3:  # the last file (config.json) is being flushed: the run dies here
            raise KeyboardInterrupt
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", dying)
    with pytest.raises(KeyboardInterrupt):
        save_primitive(directory, other, _normalizer(), config, {})
    monkeypatch.undo()
    assert _files(directory) == before  # nothing replaced, no temporary file left
    loaded = load_primitive(directory)
    for (k, v), w in zip(model.state_dict().items(), loaded.denoiser.state_dict().values()):
        assert torch.equal(v, w), k


def test_an_export_killed_between_its_renames_is_detected(primitive, monkeypatch):
    directory, _, config = primitive
    torch.manual_seed(2)
    other = PrimitiveDenoiser(config).eval()
    renamed = []
    real_replace = os.replace

    def dying(source, target):
        if renamed and str(target).endswith("config.json"):
            raise KeyboardInterrupt  # the weights (and card) are in place, config.json is not
        renamed.append(target)
        return real_replace(source, target)

    monkeypatch.setattr(os, "replace", dying)
    with pytest.raises(KeyboardInterrupt):
        save_primitive(directory, other, _normalizer(), config, {})
    monkeypatch.undo()
    assert [os.path.basename(t) for t in renamed] == ["model.safetensors", "README.md"]
    assert not [p for p in directory.iterdir() if p.name.endswith(".tmp")]
    with pytest.raises(WeightsError, match=r"sha256 does not match.*different exports"):
        load_primitive(directory)


def test_shipped_primitives_record_the_sha256_of_their_weights():
    from cpmlang.paths import shipped_primitives_dir

    folders = [p for p in shipped_primitives_dir().iterdir() if (p / "model.safetensors").is_file()]
    assert folders
    for folder in folders:
        info = json.loads((folder / "config.json").read_text())
        assert info["weights"]["sha256"] == hashlib.sha256((folder / "model.safetensors").read_bytes()).hexdigest(), folder
