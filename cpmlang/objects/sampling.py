"""Full-surface point samples with part labels (the renderer makes the partial clouds)."""

from __future__ import annotations

import numpy as np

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
    tri = obj.vertices[obj.faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    face = rng.choice(len(tri), size=n, p=area / area.sum())
    # Uniform barycentric coordinates: the square-root trick keeps the density flat.
    s, t = np.sqrt(rng.random(n)), rng.random(n)
    a, b, c = tri[face, 0], tri[face, 1], tri[face, 2]
    points = (1 - s)[:, None] * a + (s * (1 - t))[:, None] * b + (s * t)[:, None] * c
    return points, {name: mask[face] for name, mask in obj.face_parts.items()}
