"""From labelled solids to a :class:`PartLabelledObject`: union, part masks, frame and info."""

from __future__ import annotations

import numpy as np

from cpmlang.objects.base import PartLabelledObject
from cpmlang.objects.catalog import CATEGORIES, TIP_BAND
from cpmlang.objects.geometry import HANDLE, HEAD, Solid, unite

RIM_BAND = 0.01  # a container's rim: faces whose centroid is within this of the rim height
BOTTOM_BAND = 0.005  # its bottom: faces whose centroid is at most this above the floor


def _object(category: str, seed: int, vertices, faces, masks: dict, pieces, info) -> PartLabelledObject:
    parts = CATEGORIES[category].parts
    return PartLabelledObject(
        category=category,
        seed=seed,
        vertices=vertices,
        faces=faces,
        face_parts={name: masks[name] for name in parts},
        convex_pieces=[np.ascontiguousarray(p, np.float64) for p in pieces],
        info={k: float(v) for k, v in info.items()},
    )


def container(category: str, seed: int, solids: list[Solid], info: dict, cut: list[Solid] = ()) -> PartLabelledObject:
    """A container from its vessel and handle solids, already in the canonical frame.

    Args:
        info: the vessel's cavity keys (every :data:`CONTAINER_INFO` key but ``handle_reach``,
            which is measured here).
    """
    vertices, faces, codes = unite(solids, list(cut))
    z = vertices[faces][:, :, 2].mean(axis=1)
    handle = codes == HANDLE
    body = ~handle
    masks = {
        "body": body,
        "handle": handle,
        "rim": body & (z >= info["rim_height"] - RIM_BAND),
        "bottom": body & (z <= info["floor_height"] + BOTTOM_BAND),
    }
    reach = float(vertices[faces[handle]][..., 0].max()) if handle.any() else 0.0
    pieces = [p for s in solids for p in s.pieces]
    return _object(category, seed, vertices, faces, masks, pieces, {**info, "handle_reach": reach})


def tool(category: str, seed: int, solids: list[Solid], cut: list[Solid] = ()) -> PartLabelledObject:
    """A tool from its solids (any placement along x, head towards +x), put into the canonical
    frame: centred on x and y, resting on z = 0."""
    vertices, faces, codes = unite(solids, list(cut))
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    vertices = vertices + shift
    lo, hi = lo + shift, hi + shift
    x = vertices[faces][:, :, 0].mean(axis=1)
    head = codes == HEAD
    masks = {"head": head, "body": ~head, "tip": head & (x >= hi[0] - TIP_BAND)}
    info = {
        "length": hi[0] - lo[0],
        "head_length": hi[0] - vertices[faces[head]][..., 0].min(),
        "tip_x": hi[0],
        "back_x": lo[0],
        "max_width": hi[1] - lo[1],
        "max_thickness": hi[2] - lo[2],
    }
    pieces = [p + shift for s in solids for p in s.pieces]
    return _object(category, seed, vertices, faces, masks, pieces, info)
