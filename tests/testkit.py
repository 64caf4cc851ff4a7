"""Helpers shared by test folders (imported as ``testkit``: ``tests/`` is on the path through its conftest)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path


def edit_json(path: Path, change: Callable[[dict], None]) -> None:
    """Apply ``change`` to the JSON object in ``path`` in place (to damage a config on purpose)."""
    data = json.loads(Path(path).read_text())
    change(data)
    Path(path).write_text(json.dumps(data))
