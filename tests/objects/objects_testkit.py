"""Shared, cached object instances and geometry checks for the object tests."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from cpmlang.objects import CATEGORIES, generate

SEEDS = range(20)
# The per-instance checks run on every seed of SEEDS in two groups; the second only with the
# slow tests, so `-m "not slow"` still checks 8 instances of every category.
SEED_GROUPS = [
    pytest.param(range(8), id="seeds0-7"),
    pytest.param(range(8, 20), id="seeds8-19", marks=pytest.mark.slow),
]
CONTAINERS = [c for c, info in CATEGORIES.items() if info.kind == "container"]
TOOLS = [c for c, info in CATEGORIES.items() if info.kind == "tool"]


@cache
def instance(category: str, seed: int):
    """The (cached) object ``seed`` of ``category``."""
    return generate(category, seed)


def instances(category: str, seeds=SEEDS):
    return [instance(category, s) for s in seeds]


def hull_planes(piece: np.ndarray) -> np.ndarray:
    """(k, 4) outward plane equations n.x + d of a piece's convex hull (unit normals)."""
    return ConvexHull(piece).equations


def outside_distance(points: np.ndarray, planes: list[np.ndarray]) -> np.ndarray:
    """Per point, the smallest over pieces of the largest plane value: <= 0 inside some piece,
    otherwise a lower bound of the distance to the nearest piece (exact off edges and corners)."""
    best = np.full(len(points), np.inf)
    for eq in planes:
        best = np.minimum(best, (points @ eq[:, :3].T + eq[:, 3]).max(axis=1))
    return best


def cavity_points(obj, n: int, rng: np.random.Generator) -> np.ndarray:
    """Points filling a container's cavity, from the mesh alone: slice the body at many heights;
    the cavity radius at a height is the smallest radius of the slice (the inner wall)."""
    info = obj.info
    z0, z1 = info["floor_height"] + 2e-4, info["rim_height"] - 1e-3
    heights = np.linspace(z0, z1, 80)
    mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    lines, _, faces = trimesh.intersections.mesh_multiplane(mesh, [0, 0, 0], [0, 0, 1], heights)
    body = obj.face_parts["body"]
    edge = np.array([np.linalg.norm(seg[body[f]].reshape(-1, 2), axis=1).min() for seg, f in zip(lines, faces)])
    pts = []
    while sum(len(p) for p in pts) < n:
        z = rng.uniform(z0, z1, n)
        limit = 0.995 * np.interp(z, heights, edge) - 2e-4  # inside the faceted inner wall
        r = info["max_radius"] * np.sqrt(rng.random(n))
        a = rng.uniform(0, 2 * np.pi, n)
        pts.append(np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)[r < limit])
    return np.concatenate(pts)[:n]


def vertical_hits(obj, x: float, y: float) -> np.ndarray:
    """Sorted heights where the vertical line through (x, y) crosses the mesh surface."""
    tri = obj.vertices[obj.faces]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(det) > 1e-18
    u = ((x - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (y - a[:, 1])) / np.where(ok, det, 1)
    v = ((b[:, 0] - a[:, 0]) * (y - a[:, 1]) - (x - a[:, 0]) * (b[:, 1] - a[:, 1])) / np.where(ok, det, 1)
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1)
    z = a[hit, 2] + u[hit] * (b[hit, 2] - a[hit, 2]) + v[hit] * (c[hit, 2] - a[hit, 2])
    return np.sort(z)


def inside_on_line(obj, x: float, y: float, z: np.ndarray) -> np.ndarray:
    """Whether points (x, y, z_i) are inside the (watertight) mesh, by crossing parity."""
    hits = vertical_hits(obj, x, y)
    return (len(hits) - np.searchsorted(hits, z)) % 2 == 1
