"""The catalogue of object categories: their parts and the tasks that use them.

This table is the one source of truth for part names (docs/formats.md, Part names): the language checks a
skill's part names against :data:`PART_NAMES`, ``cpmlang objects`` prints it, and the
generators in :mod:`cpmlang.objects` must produce exactly the parts listed here.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CategoryInfo:
    """A category's parts and its roles in the shipped tasks."""

    name: str
    kind: str  # "container" or "tool"
    parts: tuple[str, ...]
    function_in: tuple[str, ...] = ()  # tasks in which it is the moving function object F
    anchor_in: tuple[str, ...] = ()  # tasks in which it is the static anchor A


_CONTAINER = ("rim", "body", "bottom")
_TOOL = ("head", "tip", "body")

CATEGORIES: dict[str, CategoryInfo] = {
    info.name: info
    for info in [
        # Containers: poured from (function) or into (anchor), or holding a placed tool.
        CategoryInfo("mug", "container", _CONTAINER + ("handle",), ("pour",), ("safe_place",)),
        CategoryInfo("pan", "container", _CONTAINER + ("handle",), ("pour",)),
        CategoryInfo("bowl", "container", _CONTAINER, ("pour",), ("pour",)),
        CategoryInfo("wine_glass", "container", _CONTAINER, ("pour",)),
        CategoryInfo("cup", "container", _CONTAINER, (), ("safe_place",)),  # cup / tool holder
        CategoryInfo("pot", "container", _CONTAINER, (), ("pour",)),
        # Tools, placed head-down into a holder.
        CategoryInfo("knife", "tool", _TOOL, ("safe_place",)),
        CategoryInfo("can_opener", "tool", _TOOL, ("safe_place",)),
        CategoryInfo("scissors", "tool", _TOOL, ("safe_place",)),
        CategoryInfo("screwdriver", "tool", _TOOL, ("safe_place",)),
        CategoryInfo("fork", "tool", _TOOL, ("safe_place",)),
        CategoryInfo("spoon", "tool", _TOOL, ("safe_place",)),
        CategoryInfo("marker", "tool", _TOOL, ("safe_place",)),
        CategoryInfo("pen", "tool", _TOOL, ("safe_place",)),
        CategoryInfo("flashlight", "tool", _TOOL, ("safe_place",)),
    ]
}

PART_NAMES: tuple[str, ...] = ("rim", "body", "handle", "bottom", "head", "tip")

TASKS: tuple[str, ...] = ("pour", "safe_place")

# Parts that lie within another part on every object that has both: a tool's tip is the end of
# its head, a container's rim and bottom are part of its body (the generators label them so).
PART_WITHIN: dict[str, str] = {"tip": "head", "rim": "body", "bottom": "body"}


def function_categories(task: str) -> list[str]:
    """Categories that act as the function object F in ``task``."""
    return [c.name for c in CATEGORIES.values() if task in c.function_in]


def anchor_categories(task: str) -> list[str]:
    """Categories that act as the anchor object A in ``task``."""
    return [c.name for c in CATEGORIES.values() if task in c.anchor_in]
