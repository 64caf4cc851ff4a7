"""Fixtures for the whole suite."""

import pytest

import cpmlang  # noqa: F401 - first, before any test module loads numpy: the suite runs the pinned numerics (cpmlang.numerics)


@pytest.fixture(autouse=True)
def isolated_user_folder(tmp_path_factory, monkeypatch):
    """Every test gets its own empty ``$CPMLANG_HOME``: nothing a test trains lands in (or is read
    from) the user's real ``~/.local/share/cpmlang``."""
    monkeypatch.setenv("CPMLANG_HOME", str(tmp_path_factory.mktemp("cpmlang-home")))


# Scenes made once per test session (rendering is cheap, but not free); every test treats them as read-only.
@pytest.fixture(scope="session")
def pour_scene():
    from cpmlang.sim import make_scene

    return make_scene("mug", "bowl", 0)


@pytest.fixture(scope="session")
def place_scene():
    from cpmlang.sim import make_scene

    return make_scene("fork", "cup", 0)
