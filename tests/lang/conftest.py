"""Shared fixtures of the language tests: the repository, its registry, its skills."""

from __future__ import annotations

from pathlib import Path

import pytest

from cpmlang.registry import Registry

REPO = Path(__file__).resolve().parents[2]
SKILLS = REPO / "skills"
PRIMITIVES = REPO / "primitives"
GOLDEN = Path(__file__).resolve().parent / "golden"
SHIPPED = sorted(SKILLS.glob("*.cpm"))


@pytest.fixture(scope="session")
def registry() -> Registry:
    """The shipped primitives only (no entry points, whatever is installed)."""
    return Registry.discover(PRIMITIVES, entry_points=False)


@pytest.fixture
def in_repo(monkeypatch: pytest.MonkeyPatch) -> Path:
    """Run the test from the repository root, so paths in messages read skills/pour.cpm."""
    monkeypatch.chdir(REPO)
    return REPO


@pytest.fixture(autouse=True)
def _isolated_env(monkeypatch: pytest.MonkeyPatch) -> None:
    # A developer's own settings must not change what the tests see.
    monkeypatch.delenv("CPMLANG_PRIMITIVES", raising=False)
    monkeypatch.delenv("CPMLANG_SKILLS", raising=False)
