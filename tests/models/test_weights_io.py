"""save_primitive / load_primitive: exact round trips and clear errors for bad files."""

from __future__ import annotations

import hashlib
import json
import pickle

import pytest
import torch
from safetensors.torch import load_file, save_file

from cpmlang.errors import CpmError
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.encoders import ENCODERS
from cpmlang.models.io import WeightsError, load_primitive, save_primitive
from cpmlang.models.normalization import TangentNormalizer


def make_normalizer() -> TangentNormalizer:
    return TangentNormalizer(torch.randn(2, 6, dtype=torch.float64) * 0.01, torch.rand(2, 6, dtype=torch.float64) + 0.1)


@pytest.fixture
def saved(tmp_path, tiny_config):
    """A saved tiny primitive: (directory, denoiser, normalizer, config)."""
    config = tiny_config()
    torch.manual_seed(0)
    model = PrimitiveDenoiser(config).eval()
    normalizer = make_normalizer()
    directory = tmp_path / "primitives" / "align"
    directory.mkdir(parents=True)
    (directory / "spec.yaml").write_text("model: {config: tiny}\n")
    save_primitive(directory, model, normalizer, config, {"data": {"examples": 10}, "final_val_loss": 0.1})
    return directory, model, normalizer, config


@pytest.mark.parametrize("encoder", sorted(ENCODERS))
def test_save_then_load_gives_identical_outputs(tmp_path, tiny_config, encoder):
    config = tiny_config(encoder)
    torch.manual_seed(1)
    model = PrimitiveDenoiser(config)
    # One training-mode pass moves BatchNorm statistics (where an encoder has them) off their
    # initial values, so the round trip covers buffers too.
    model(torch.randn(4, 2, 6), torch.zeros(4, dtype=torch.long), torch.rand(4, 32, 3), torch.rand(4, 32, 3))
    model.eval()
    normalizer = make_normalizer()
    save_primitive(tmp_path, model, normalizer, config, {})
    loaded = load_primitive(tmp_path)
    assert not loaded.denoiser.training
    a, f = torch.rand(3, 32, 3) * 0.1, torch.rand(3, 32, 3) * 0.1
    x, t = torch.randn(3, 2, 6), torch.tensor([0, 5, 9])
    with torch.no_grad():
        assert torch.equal(model(x, t, a, f), loaded.denoiser(x, t, a, f))
    assert torch.equal(loaded.normalizer.mean, normalizer.mean) and loaded.normalizer.mean.dtype == torch.float64
    assert torch.equal(loaded.normalizer.std, normalizer.std)
    assert loaded.config == config
    assert loaded.schedule.config == config.schedule_config
    assert torch.equal(loaded.schedule.betas, config.make_schedule().betas)


def test_files_config_and_card(saved):
    directory, model, _, config = saved
    assert {p.name for p in directory.iterdir()} == {"model.safetensors", "config.json", "README.md", "spec.yaml"}
    assert (directory / "spec.yaml").read_text() == "model: {config: tiny}\n"  # untouched
    info = json.loads((directory / "config.json").read_text())
    assert info["_class_name"] == "PrimitiveDenoiser" and info["_cpmlang_version"]
    assert info["relation"] == "align" and info["model"] == config.to_dict()
    assert info["schedule"]["num_steps"] == config.diffusion_steps
    assert info["normalizer"]["kind"] == "tangent_zscore"
    assert info["weights"]["num_parameters"] == model.num_parameters()
    tensors = load_file(directory / "model.safetensors")
    assert tensors["normalizer.mean"].dtype == torch.float64
    card = (directory / "README.md").read_text()
    assert card.startswith("---\nlibrary_name: cpmlang")
    for heading in ("# Primitive `align`", "## Data", "- examples: 10", "## Final val loss", "## Quality"):
        assert heading in card
    assert not list(directory.glob(".*tmp"))  # no temporary files left behind


def test_load_uses_no_pickle(saved, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("pickle used")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(torch, "load", refuse)
    load_primitive(saved[0])


def test_missing_weights(tmp_path):
    with pytest.raises(WeightsError, match=r"model.safetensors: no trained weights.*cpmlang train primitive align"):
        load_primitive(tmp_path / "align")
    assert issubclass(WeightsError, CpmError)


def test_truncated_weights(saved):
    directory = saved[0]
    path = directory / "model.safetensors"
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(WeightsError, match=r"model.safetensors: .*sha256"):
        load_primitive(directory)
    with pytest.raises(WeightsError, match=r"model.safetensors: not a readable safetensors file \(truncated or corrupted\)"):
        load_primitive(directory, verify_hash=False)


def test_corrupted_weights(saved):
    directory = saved[0]
    path = directory / "model.safetensors"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # flip bits inside the tensor data
    path.write_bytes(bytes(data))
    with pytest.raises(WeightsError, match=r"model.safetensors: its sha256 does not match"):
        load_primitive(directory)
    path.write_bytes(b"\x00" * 64)  # garbage header
    with pytest.raises(WeightsError, match="not a readable safetensors file"):
        load_primitive(directory, verify_hash=False)


def _rewrite_weights(directory, change):
    """Apply ``change`` to the tensors and record the new file's hash (as a careful hand edit
    would), so that the checks behind the hash are reached."""
    tensors = load_file(directory / "model.safetensors")
    change(tensors)
    save_file(tensors, directory / "model.safetensors")
    info = json.loads((directory / "config.json").read_text())
    info["weights"]["sha256"] = hashlib.sha256((directory / "model.safetensors").read_bytes()).hexdigest()
    (directory / "config.json").write_text(json.dumps(info))


def test_missing_and_misshapen_tensors(saved):
    directory = saved[0]
    _rewrite_weights(directory, lambda t: t.pop("denoiser.head.2.weight"))
    with pytest.raises(
        WeightsError, match=r"model.safetensors: does not match config.json: missing tensors denoiser.head.2.weight"
    ):
        load_primitive(directory)
    _rewrite_weights(directory, lambda t: t.update({"denoiser.head.2.weight": torch.zeros(7, 3)}))
    with pytest.raises(WeightsError, match=r"wrong shapes: denoiser.head.2.weight \(7, 3\)"):
        load_primitive(directory)
    _rewrite_weights(directory, lambda t: t.pop("normalizer.std"))
    with pytest.raises(WeightsError, match="missing tensor normalizer.std"):
        load_primitive(directory)


def test_non_finite_weights(saved):
    directory = saved[0]
    _rewrite_weights(directory, lambda t: t["denoiser.head.2.bias"].fill_(float("nan")))
    with pytest.raises(WeightsError, match="non-finite values in denoiser.head.2.bias"):
        load_primitive(directory)


def test_config_that_does_not_match_the_weights(saved):
    directory = saved[0]
    info = json.loads((directory / "config.json").read_text())
    info["model"]["feature_dim"] = 20
    (directory / "config.json").write_text(json.dumps(info))
    with pytest.raises(WeightsError, match=r"model.safetensors: does not match config.json: .*wrong shapes"):
        load_primitive(directory)


def test_bad_config_file(saved):
    directory = saved[0]
    config_path = directory / "config.json"
    good = config_path.read_text()
    config_path.write_text(good[: len(good) // 2])
    with pytest.raises(WeightsError, match=r"config.json: cannot be read as JSON"):
        load_primitive(directory)
    info = json.loads(good)
    info["model"]["num_layerz"] = 1
    config_path.write_text(json.dumps(info))
    with pytest.raises(WeightsError, match=r"config.json: model: unknown key 'num_layerz'"):
        load_primitive(directory)
    info = json.loads(good)
    info["_class_name"] = "Something"
    config_path.write_text(json.dumps(info))
    with pytest.raises(WeightsError, match=r"config.json: _class_name"):
        load_primitive(directory)
    config_path.unlink()
    with pytest.raises(WeightsError, match=r"config.json: missing"):
        load_primitive(directory)


def test_resave_overwrites(saved, tiny_config):
    directory, _, normalizer, config = saved
    torch.manual_seed(5)
    other = PrimitiveDenoiser(config).eval()
    save_primitive(directory, other, normalizer, config, {})
    loaded = load_primitive(directory)
    for (k, v), (_, w) in zip(other.state_dict().items(), loaded.denoiser.state_dict().items()):
        assert torch.equal(v, w), k
