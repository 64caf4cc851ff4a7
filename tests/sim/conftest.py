"""The simulator tests' own cache folder (the scenes they share are in tests/conftest.py)."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    # Decompositions of foreign meshes go to a per-session folder, never the user's cache.
    monkeypatch.setenv("CPMLANG_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))
