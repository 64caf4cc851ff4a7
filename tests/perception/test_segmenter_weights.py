"""The segmenter's files held to their contract: its export records the weights' sha256 and
loading requires and checks it; config.json's values are type-checked naming the key; sizes are
checked against the safetensors header before the network is built; an interrupted export
leaves the previous segmenter; the shipped configs record their weights' hashes."""

from __future__ import annotations

import hashlib
import json
import os

import pytest
import torch
from testkit import edit_json

import cpmlang.perception.segmenter as segmenter
from cpmlang.errors import CpmError
from cpmlang.perception.segmenter import PartSegmenter, SegmenterConfig, load_segmenter, save_segmenter

TINY = SegmenterConfig(num_points=64, neighbours=4, edge_widths=(8, 8), global_width=16, head_widths=(8,))


@pytest.fixture
def saved(tmp_path):
    torch.manual_seed(0)
    model = PartSegmenter(TINY).eval()
    save_segmenter(model, tmp_path / "seg", "# card\n")
    return tmp_path / "seg", model


def _edit(directory, change):
    edit_json(directory / "config.json", change)


@pytest.fixture
def never_built_for_real(monkeypatch):
    real = segmenter.PartSegmenter

    def guarded(config=None):
        if torch.empty(0).device.type != "meta":
            raise AssertionError(f"a segmenter was built from an unchecked config ({config})")
        return real(config)

    monkeypatch.setattr(segmenter, "PartSegmenter", guarded)


def test_export_records_the_sha256_and_loading_checks_it(saved):
    directory, model = saved
    weights = directory / "model.safetensors"
    data = json.loads((directory / "config.json").read_text())
    assert data["sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()
    assert list(data)[:3] == ["class_name", "library", "sha256"]
    blob = bytearray(weights.read_bytes())
    blob[len(blob) // 2] ^= 0x01
    weights.write_bytes(bytes(blob))
    with pytest.raises(CpmError, match=r"model.safetensors: unreadable weights: their sha256 does not match"):
        load_segmenter(directory)
    _edit(directory, lambda d: d.pop("sha256"))
    with pytest.raises(CpmError, match=r"config.json: records no sha256 of model.safetensors.*cpmlang train segmenter"):
        load_segmenter(directory)
    _edit(directory, lambda d: d.__setitem__("sha256", 7))
    with pytest.raises(CpmError, match=r"config.json: sha256 must be 64 lower-case hex digits"):
        load_segmenter(directory)


@pytest.mark.parametrize(
    "changes",
    [
        {"global_width": 65536},
        {"edge_widths": [8, 65536]},
        {"head_widths": [60000, 8]},
        {"part_names": ["rim", "body"]},
        {"edge_widths": [8]},
    ],
)
def test_sizes_that_the_weights_do_not_have_fail_on_the_header(saved, never_built_for_real, changes):
    directory = saved[0]
    _edit(directory, lambda d: d.update(changes))
    with pytest.raises(CpmError, match=r"model.safetensors: weights do not match .*config.json"):
        load_segmenter(directory)


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("num_points", 10**9, r"num_points = 1000000000 is out of range \(1 to 8192\)"),
        ("global_width", 10**9, r"global_width = 1000000000 is out of range"),
        ("neighbours", 0, r"neighbours = 0 is out of range"),
        ("num_points", "512", r"num_points must be an integer, got str '512'"),
        ("num_points", None, r"num_points must be an integer, got null"),
        ("num_points", [512], r"num_points must be an integer, got list"),
        ("neighbours", True, r"neighbours must be an integer"),
        ("edge_widths", None, r"edge_widths must be a list of 1 to 64 widths, got null"),
        ("edge_widths", [64, "64"], r"edge_widths\[1\] must be an integer"),
        ("head_widths", [], r"head_widths must be a list of 1 to 64 widths"),
        ("part_names", ["rim", 3], r"part_names must be a list of 1 to 64 distinct names"),
        ("part_names", ["rim", "rim"], r"part_names must be a list"),
        ("class_name", "Other", r"class_name is 'Other', expected 'PartSegmenter'"),
    ],
)
def test_bad_values_name_config_json_and_the_key(saved, never_built_for_real, key, value, message):
    directory = saved[0]
    _edit(directory, lambda d: d.__setitem__(key, value))
    with pytest.raises(CpmError, match=r"config.json: " + message):
        load_segmenter(directory)


def test_config_json_that_is_not_an_object(saved):
    directory = saved[0]
    (directory / "config.json").write_text("[1, 2]")
    with pytest.raises(CpmError, match=r"config.json: expected a JSON object"):
        load_segmenter(directory)


def test_an_interrupted_export_leaves_the_previous_segmenter(saved, monkeypatch):
    directory, model = saved
    before = {p.name: p.read_bytes() for p in directory.iterdir()}
    torch.manual_seed(1)
    other = PartSegmenter(TINY)
    real_fsync = os.fsync
    calls = []

    def dying(fd):
        calls.append(fd)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", dying)
    with pytest.raises(KeyboardInterrupt):
        save_segmenter(other, directory, "# new card\n")
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in directory.iterdir()} == before
    points = torch.rand(1, 64, 3)
    torch.testing.assert_close(model(points), load_segmenter(directory)(points), atol=0, rtol=0)

    real_replace = os.replace

    def dying_replace(source, target):
        if str(target).endswith("config.json"):
            raise KeyboardInterrupt
        return real_replace(source, target)

    monkeypatch.setattr(os, "replace", dying_replace)
    with pytest.raises(KeyboardInterrupt):
        save_segmenter(other, directory, "# new card\n")
    monkeypatch.undo()
    with pytest.raises(CpmError, match=r"sha256 does not match"):  # new weights, old config: detected
        load_segmenter(directory)


def test_shipped_segmenters_record_the_sha256_of_their_weights():
    from cpmlang.paths import shipped_weights_dir

    configs = sorted(shipped_weights_dir().glob("**/config.json"))
    assert len(configs) >= 1
    for path in configs:
        data = json.loads(path.read_text())
        assert data["sha256"] == hashlib.sha256(path.with_name("model.safetensors").read_bytes()).hexdigest(), path
        load_segmenter(path.parent)
