"""The catalogue of object categories: their kinds and parts.

This table is the one source of truth for part names (docs/formats.md, Part names): the language checks a
skill's part names against :data:`PART_NAMES`, ``cpmlang objects`` prints it, and the
generators in :mod:`cpmlang.objects` must produce exactly the parts listed here. Which categories
play F and A in which task is the task's to say (:mod:`cpmlang.tasks`, :func:`cpmlang.tasks.roles`).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CategoryInfo:
    """A category's kind and parts."""

    name: str
    kind: str  # "container" or "tool"
    parts: tuple[str, ...]


_CONTAINER = ("rim", "body", "bottom")
_TOOL = ("head", "tip", "body")

CATEGORIES: dict[str, CategoryInfo] = {
    info.name: info
    for info in [
        # Containers: poured from or into, or holding a placed tool.
        CategoryInfo("mug", "container", _CONTAINER + ("handle",)),
        CategoryInfo("pan", "container", _CONTAINER + ("handle",)),
        CategoryInfo("bowl", "container", _CONTAINER),
        CategoryInfo("wine_glass", "container", _CONTAINER),
        CategoryInfo("cup", "container", _CONTAINER),  # cup / tool holder
        CategoryInfo("pot", "container", _CONTAINER),
        # Tools, placed head-down into a holder.
        CategoryInfo("knife", "tool", _TOOL),
        CategoryInfo("can_opener", "tool", _TOOL),
        CategoryInfo("scissors", "tool", _TOOL),
        CategoryInfo("screwdriver", "tool", _TOOL),
        CategoryInfo("fork", "tool", _TOOL),
        CategoryInfo("spoon", "tool", _TOOL),
        CategoryInfo("marker", "tool", _TOOL),
        CategoryInfo("pen", "tool", _TOOL),
        CategoryInfo("flashlight", "tool", _TOOL),
        # Tools no task plays, rendered for the part segmenter only: their head is their wide
        # end, as on a fork or spoon (cpmlang.objects.wide_tools).
        CategoryInfo("spatula", "tool", _TOOL),
        CategoryInfo("ladle", "tool", _TOOL),
    ]
}

PART_NAMES: tuple[str, ...] = ("rim", "body", "handle", "bottom", "head", "tip")

# Parts that lie within another part on every object that has both: a tool's tip is the end of
# its head, a container's rim and bottom are part of its body (the generators label them so).
PART_WITHIN: dict[str, str] = {"tip": "head", "rim": "body", "bottom": "body"}
# A tool's tip: the head within this many metres of the tool's far end along its length (the
# generators label it so; the segmenter derives its tip from its head the same way).
TIP_BAND = 0.015
