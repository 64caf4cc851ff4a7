"""Where cpmlang's folders are: what it ships (skills, primitives, weights), the user's own, results.

Shipped folders (``skills/``, ``primitives/``, ``weights/``) sit beside the package in a checkout
(``pip install -e .``); a wheel (``pip install .``) carries copies inside the package, under
``cpmlang/_shipped/`` (``setup.py`` puts them there), so every command works from any directory.
The copy inside the package wins when it exists: a checkout never has one.

The user's own folder (``$CPMLANG_HOME``, else ``$XDG_DATA_HOME/cpmlang``, else
``~/.local/share/cpmlang``) holds what a user trains: ``cpmlang train primitive NAME`` writes
``<home>/primitives/NAME/`` by default, and the registry looks there before the shipped primitives.
"""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
"""The checkout's root (for a wheel install: the site-packages folder, where nothing is shipped)."""

PACKAGED_DIR = Path(__file__).resolve().parent / "_shipped"
"""Where a wheel carries the shipped folders."""

SHIPPED_FOLDERS = ("skills", "primitives", "weights")

HOME_ENV_VAR = "CPMLANG_HOME"
SKILLS_ENV_VAR = "CPMLANG_SKILLS"


def shipped_dir(name: str) -> Path:
    """The shipped folder ``name`` (one of :data:`SHIPPED_FOLDERS`): the wheel's copy, else the checkout's."""
    if name not in SHIPPED_FOLDERS:
        raise ValueError(f"not a shipped folder: {name!r}; expected one of {', '.join(SHIPPED_FOLDERS)}")
    packaged = PACKAGED_DIR / name
    return packaged if packaged.is_dir() else REPO_ROOT / name


def skills_dir() -> Path:
    """The shipped skills: ``$CPMLANG_SKILLS`` if set, else the shipped ``skills/``."""
    override = os.environ.get(SKILLS_ENV_VAR)
    return Path(override) if override else shipped_dir("skills")


def shipped_primitives_dir() -> Path:
    """The shipped primitives, searched last by the registry."""
    return shipped_dir("primitives")


def shipped_weights_dir() -> Path:
    """The shipped weights that are not primitives (the part segmenters)."""
    return shipped_dir("weights")


def user_dir() -> Path:
    """The user's own cpmlang folder (trained primitives): ``$CPMLANG_HOME`` or the XDG data folder."""
    if os.environ.get(HOME_ENV_VAR):
        return Path(os.environ[HOME_ENV_VAR]).expanduser()
    data_home = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(data_home).expanduser() / "cpmlang"


def user_primitives_dir() -> Path:
    """``<user_dir>/primitives``: where ``cpmlang train primitive`` writes unless told otherwise."""
    return user_dir() / "primitives"


def is_checkout() -> bool:
    """Whether cpmlang runs from its checkout (an editable install), not from a wheel."""
    return (REPO_ROOT / "pyproject.toml").is_file() and (REPO_ROOT / "cpmlang").is_dir()


def results_dir() -> Path:
    """Where benchmarks write their reports: the checkout's ``results/``, else ``./results``."""
    return REPO_ROOT / "results" if is_checkout() else Path("results")


def runs_dir() -> Path:
    """Where benchmarks keep their caches: the checkout's ``runs/``, else ``./runs``."""
    return REPO_ROOT / "runs" if is_checkout() else Path("runs")


def is_within(path: str | os.PathLike[str], folder: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is ``folder`` or lies below it (both resolved)."""
    try:
        Path(path).resolve().relative_to(Path(folder).resolve())
    except ValueError:
        return False
    return True
