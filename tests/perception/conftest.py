"""Shared fixtures of the perception tests."""

import pytest

from cpmlang.data.clouds import generate_clouds


@pytest.fixture(scope="session")
def cloud_data_dir(tmp_path_factory):
    """A folder with ``clouds/``: 16 rendered segmenter clouds in two shards."""
    out = tmp_path_factory.mktemp("segmenter-data")
    generate_clouds(16, out, shard_size=8, progress=False)
    return out
