"""Dataset manifests are written atomically and a corrupt one is a clear error naming it."""

from __future__ import annotations

import json
import os

import pytest

from cpmlang.data.clouds import generate_clouds
from cpmlang.data.generate import dataset_statistics, generate_dataset
from cpmlang.data.shards import read_manifest, write_manifest
from cpmlang.errors import CpmError


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"task": "pour", "shard_si', r"corrupt dataset manifest, not valid JSON"),
        ("[1, 2]", r"corrupt dataset manifest, expected a JSON object"),
        (
            '{"task": "pour", "shard_size": "8", "base_seed": 0}',
            r"corrupt dataset manifest, shard_size is '8', expected an integer",
        ),
        ('{"task": "pour", "shard_size": 8}', r"corrupt dataset manifest, base_seed is None"),
    ],
)
def test_corrupt_manifests_are_clear_errors(tmp_path, text, message):
    (tmp_path / "pour").mkdir()
    path = tmp_path / "pour" / "manifest.json"
    path.write_text(text)
    with pytest.raises(CpmError, match=r"pour/manifest.json: " + message + r".*delete it and rerun"):
        generate_dataset("pour", 1, tmp_path, workers=1, progress=False)
    if "not valid JSON" in message:  # listing the dataset's tasks reads every manifest
        with pytest.raises(CpmError, match=r"pour/manifest.json: corrupt dataset manifest"):
            dataset_statistics(tmp_path)
    (tmp_path / "clouds").mkdir()
    (tmp_path / "clouds" / "manifest.json").write_text(text)
    with pytest.raises(CpmError, match=r"clouds/manifest.json: " + message):
        generate_clouds(1, tmp_path, workers=1, progress=False)


def test_manifest_is_written_atomically(tmp_path, monkeypatch):
    path = tmp_path / "pour" / "manifest.json"
    real = os.fsync

    def killed(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", killed)
    with pytest.raises(KeyboardInterrupt):
        write_manifest(path, {"task": "pour", "shard_size": 8, "base_seed": 0})
    monkeypatch.setattr(os, "fsync", real)
    assert not path.exists() and not list(path.parent.iterdir())  # none, never half of one
    write_manifest(path, {"task": "pour", "shard_size": 8, "base_seed": 0})
    assert read_manifest(path) == json.loads(path.read_text()) == {"task": "pour", "shard_size": 8, "base_seed": 0}
