"""Fixtures for the whole suite."""

import pytest


@pytest.fixture(autouse=True)
def isolated_user_folder(tmp_path_factory, monkeypatch):
    """Every test gets its own empty ``$CPMLANG_HOME``: nothing a test trains lands in (or is read
    from) the user's real ``~/.local/share/cpmlang``."""
    monkeypatch.setenv("CPMLANG_HOME", str(tmp_path_factory.mktemp("cpmlang-home")))
