"""Full-surface point samples with part labels (the renderer makes the partial clouds)."""

from __future__ import annotations

import numpy as np

from cpmlang.geometry.points import sample_surface
from cpmlang.objects.base import PartLabelledObject


def sample_points(
    obj: PartLabelledObject, n: int, rng: np.random.Generator | int | None = None
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Sample ``n`` points uniformly (by area) over an object's whole surface.

    Args:
        obj: the object, in its canonical frame.
        n: number of points.
        rng: a generator or a seed.

    Returns:
        points (n, 3) float64 and part name -> (n,) bool mask of the points on that part's faces
        (masks overlap where parts do).
    """
    rng = np.random.default_rng(rng)
    # Uniform barycentric coordinates: the square-root trick keeps the density flat.
    points, face = sample_surface(obj.vertices, obj.faces, n, rng, barycentric="sqrt", return_faces=True)
    return points, {name: mask[face] for name, mask in obj.face_parts.items()}
