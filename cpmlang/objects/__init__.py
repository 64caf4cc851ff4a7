"""Procedural part-labelled object categories (see :mod:`cpmlang.objects.catalog`).

``generate(category, seed)`` gives one instance in its canonical frame (see
:class:`PartLabelledObject`); ``sample_points`` samples its whole surface with part labels.

Importing this package is light: the catalogue (:data:`CATEGORIES`, :data:`PART_NAMES`) is
plain data, so ``cpmlang check`` learns the part names without loading the
mesh code (manifold3d). The other names are loaded on first use (:pep:`562`); loading them
imports the generator modules, which register their categories.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from cpmlang.objects.catalog import CATEGORIES, PART_NAMES

if TYPE_CHECKING:
    from cpmlang.objects.base import CONTAINER_INFO, TOOL_INFO, PartLabelledObject
    from cpmlang.objects.generators import GENERATORS, generate
    from cpmlang.objects.sampling import sample_points

# Name -> the module that defines it, imported on first access.
_LAZY: dict[str, str] = {
    "CONTAINER_INFO": "cpmlang.objects.base",
    "TOOL_INFO": "cpmlang.objects.base",
    "PartLabelledObject": "cpmlang.objects.base",
    "GENERATORS": "cpmlang.objects.generators",
    "generate": "cpmlang.objects.generators",
    "sample_points": "cpmlang.objects.sampling",
}

__all__ = [
    "CATEGORIES",
    "CONTAINER_INFO",
    "GENERATORS",
    "PART_NAMES",
    "TOOL_INFO",
    "PartLabelledObject",
    "generate",
    "sample_points",
]


def load_generators() -> None:
    """Import the generator modules (they register their categories) and check the registry.

    Idempotent; done before any lazy name of this package is handed out.
    """
    for module in ("cpmlang.objects.containers", "cpmlang.objects.tools", "cpmlang.objects.wide_tools"):
        importlib.import_module(module)  # each registers its categories on import
    from cpmlang.objects.generators import check_registry

    check_registry()


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    load_generators()
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
