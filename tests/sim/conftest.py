"""Shared fixtures: scenes made once per test session (rendering is cheap, but not free)."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    # Decompositions of foreign meshes go to a per-session folder, never the user's cache.
    monkeypatch.setenv("CPMLANG_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="session")
def pour_scene():
    from cpmlang.sim import make_scene

    return make_scene("mug", "bowl", 0)


@pytest.fixture(scope="session")
def place_scene():
    from cpmlang.sim import make_scene

    return make_scene("fork", "cup", 0)
