"""Where the project's shipped folders are: skills, primitives, results.

cpmlang is installed from its checkout (``pip install -e .``), so the shipped ``skills/`` and
``primitives/`` folders sit beside the package. ``CPMLANG_SKILLS`` overrides the skills folder.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def skills_dir() -> Path:
    return Path(os.environ.get("CPMLANG_SKILLS", REPO_ROOT / "skills"))


def results_dir() -> Path:
    return REPO_ROOT / "results"
