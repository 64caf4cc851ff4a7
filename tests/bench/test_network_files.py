"""The baselines' network files and the benchmark's cache entries: the sha256 is recorded and
required, shapes are checked on the header before the network is built, and a corrupt cache
entry is a clear error naming it."""

from __future__ import annotations

import hashlib
import json

import pytest
import torch
from torch import nn

from cpmlang.baselines.training import load_network, save_network
from cpmlang.bench.cache import _read_entry
from cpmlang.errors import CpmError


def _build(info):
    if torch.empty(0).device.type != "meta" and info["width"] > 1000:
        raise AssertionError("built from an unchecked config")
    return nn.Linear(3, info["width"])


def test_network_round_trip_and_its_checks(tmp_path):
    torch.manual_seed(0)
    network = nn.Linear(3, 4)
    path = save_network(tmp_path, network, {"width": 4})
    info = json.loads((tmp_path / "config.json").read_text())
    assert info["weights"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    loaded, _ = load_network(tmp_path, _build)
    assert torch.equal(loaded.weight, network.weight)

    config = tmp_path / "config.json"
    config.write_text(json.dumps({**info, "width": 10**9}))
    with pytest.raises(CpmError, match=r"model.safetensors: does not match .*config.json"):
        load_network(tmp_path, _build)
    config.write_text(json.dumps({k: v for k, v in info.items() if k != "weights"}))
    with pytest.raises(CpmError, match=r"config.json: records no valid sha256.*train the method again"):
        load_network(tmp_path, _build)
    config.write_text(json.dumps(info))
    blob = bytearray(path.read_bytes())
    blob[-1] ^= 0x01
    path.write_bytes(bytes(blob))
    with pytest.raises(CpmError, match=r"model.safetensors: its sha256 does not match"):
        load_network(tmp_path, _build)
    config.write_text("{")
    with pytest.raises(CpmError, match=r"config.json: cannot be read as JSON"):
        load_network(tmp_path, _build)


def test_a_corrupt_cache_entry_is_a_clear_error(tmp_path):
    entry = tmp_path / "done.json"
    entry.write_text('{"ok": tr')
    with pytest.raises(CpmError, match=r"done.json: cannot be read as JSON .*corrupt benchmark cache entry: delete it and rerun"):
        _read_entry(entry)
    entry.write_text('{"ok": true}')
    assert _read_entry(entry) == {"ok": True}
