"""Procedural part-labelled object categories (see :mod:`cpmlang.objects.catalog`).

``generate(category, seed)`` gives one instance in its canonical frame (see
:class:`PartLabelledObject`); ``sample_points`` samples its whole surface with part labels.
"""

from cpmlang.objects.base import CONTAINER_INFO, TOOL_INFO, PartLabelledObject
from cpmlang.objects.catalog import CATEGORIES, PART_NAMES, TASKS
from cpmlang.objects.generators import GENERATORS, check_registry, generate

# The generator modules register their categories on import.
from cpmlang.objects import containers, tools  # noqa: E402, F401  isort: skip

check_registry()
from cpmlang.objects.sampling import sample_points

__all__ = [
    "CATEGORIES",
    "CONTAINER_INFO",
    "GENERATORS",
    "PART_NAMES",
    "TASKS",
    "TOOL_INFO",
    "PartLabelledObject",
    "generate",
    "sample_points",
]
