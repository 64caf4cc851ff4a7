"""Point clouds: resampling to a fixed count, centring on a frame origin, sampling surfaces.

Numpy only. Every resampling in the project draws ``rng.choice(n, count, replace=n < count)``
(:func:`resample_indices`), so a given generator gives the same points wherever it is used.
"""

from __future__ import annotations

import numpy as np

__all__ = ["centred", "resample_centred", "resample_covering", "resample_indices", "sample_surface", "triangle_areas"]


def resample_indices(size: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` indices into ``size`` points: without replacement when there are enough."""
    return rng.choice(size, count, replace=size < count)


def resample_covering(size: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` indices into ``size`` points that keep every point when there are too few: the
    same draw as :func:`resample_indices` when ``size >= count``, else all ``size`` points and
    ``count - size`` random repeats (a segmenter must label every point, so none may be lost)."""
    if size >= count:
        return resample_indices(size, count, rng)
    return np.concatenate([np.arange(size), rng.choice(size, count - size, replace=True)])


def centred(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Points (n, 3) relative to ``origin`` (float64 arithmetic), as float32."""
    return (np.asarray(points, np.float64) - origin).astype(np.float32)


def resample_centred(points: np.ndarray, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``count`` of ``points`` centred on the centroid of *all* of them (a part or object frame).

    Returns:
        (count, 3) float32 centred points and the (3,) float64 centroid (the frame's origin).
    """
    centroid = points.astype(np.float64).mean(axis=0)
    return centred(points[resample_indices(len(points), count, rng)], centroid), centroid


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Areas (m,) of the triangles ``vertices[faces]``."""
    t = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)


def sample_surface(
    vertices: np.ndarray,
    faces: np.ndarray,
    count: int,
    rng: np.random.Generator,
    *,
    barycentric: str = "fold",
    return_faces: bool = False,
):
    """``count`` points uniformly (by area) on the triangles ``faces``.

    Args:
        barycentric: how a point is placed in its triangle, both uniform: ``"fold"`` (two
            uniforms, folded back into the triangle when they sum past 1) or ``"sqrt"``
            (the square-root trick). They consume the generator alike but give different points.
        return_faces: also return the (count,) index of each point's face.

    Returns:
        (count, 3) float64 points (and face indices); no points when there is no area.
    """
    triangles = vertices[faces]
    area = triangle_areas(vertices, faces)
    if len(faces) == 0 or area.sum() <= 0:
        empty = np.zeros((0, 3))
        return (empty, np.zeros(0, np.int64)) if return_faces else empty
    chosen = rng.choice(len(faces), size=count, p=area / area.sum())
    t = triangles[chosen]
    if barycentric == "fold":
        u, v = rng.random((2, count))
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        points = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    elif barycentric == "sqrt":
        s, w = np.sqrt(rng.random(count)), rng.random(count)
        points = (1 - s)[:, None] * t[:, 0] + (s * (1 - w))[:, None] * t[:, 1] + (s * w)[:, None] * t[:, 2]
    else:
        raise ValueError(f"barycentric must be 'fold' or 'sqrt', not {barycentric!r}")
    return (points, chosen) if return_faces else points
