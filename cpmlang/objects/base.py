"""The part-labelled object that every generator produces and every other layer consumes."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class PartLabelledObject:
    """One procedurally generated object instance in its canonical frame.

    Canonical frame (metres, z up): the object rests on the plane z = 0 in its natural resting
    pose. Containers stand upright with their axis on z and their opening up; a handle points
    along +x. Tools (knife, pen, ...) lie flat along x with their head towards +x.

    Attributes:
        category: category name, e.g. ``"mug"``.
        seed: the seed that generated it; (category, seed) identifies the instance.
        vertices: (V, 3) float64 vertices of a watertight triangle mesh.
        faces: (F, 3) int64 triangle indices into ``vertices``.
        face_parts: part name -> (F,) bool mask of the faces that belong to that part. Parts
            may overlap (a knife's ``tip`` faces are also ``head`` faces).
        convex_pieces: vertex arrays (k_i, 3), each the vertices of one convex solid; together
            they approximate the object for collision (hollow containers keep their cavity).
        info: named scalar or small-vector geometry the simulator and the expert
            demonstrations need (see :data:`CONTAINER_INFO` and :data:`TOOL_INFO`).
    """

    category: str
    seed: int
    vertices: np.ndarray
    faces: np.ndarray
    face_parts: dict[str, np.ndarray]
    convex_pieces: list[np.ndarray]
    info: dict[str, float] = field(default_factory=dict)

    @property
    def part_names(self) -> list[str]:
        return list(self.face_parts)


# Keys of `info` for containers (all in the canonical frame, metres).
CONTAINER_INFO = {
    "rim_height": "z of the top of the rim",
    "rim_radius": "outer radius of the rim (the opening's outer edge)",
    "inner_radius_top": "radius of the cavity at the rim",
    "inner_radius_bottom": "radius of the cavity at its floor",
    "floor_height": "z of the cavity's floor (top of the bottom slab)",
    "max_radius": "largest outer radius of the body (handle excluded)",
    "handle_reach": "x of the handle's outermost point, 0 without a handle",
}

# Keys of `info` for tools (canonical frame, tool along x, head towards +x).
TOOL_INFO = {
    "length": "total length along x",
    "head_length": "length of the head along x, measured from the tip",
    "tip_x": "x of the tip (the largest x of the object)",
    "back_x": "x of the far end of the body (the smallest x)",
    "max_width": "largest extent along y",
    "max_thickness": "largest extent along z",
}
