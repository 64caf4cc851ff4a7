"""Shared building blocks of the generators: labelled solids, their convex pieces, the union.

Every object is the union of a few closed solids, each built here as a revolved profile
(:func:`revolve`) or a loft of cross-sections (:func:`loft`). A solid carries a part code per
face (:data:`BODY`, :data:`HANDLE`, :data:`HEAD`); :func:`unite` joins solids with manifold3d and
keeps every output face's code exactly, because each input triangle gets its own ``face_id``,
which manifold3d carries through the boolean (a split triangle keeps its id, and edges between
different ids are never simplified away). The finer parts (``rim``, ``bottom``, ``tip``) are
drawn afterwards from face positions, which is why the builders keep a fine spacing.

Collision geometry is built next to the mesh from the same construction parameters
(:func:`revolved_hull`, :func:`sector_hulls`, :func:`chunk_hulls`), never by decomposing the
mesh: an approximate decomposition fills a bowl's cavity.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import manifold3d
import numpy as np

BODY, HANDLE, HEAD = 0, 1, 2  # part codes: container body / handle, tool head (tool body = BODY)


@dataclass
class Solid:
    """A closed, outward-oriented triangle mesh with a part code per face and its convex pieces.

    Attributes:
        vertices: (V, 3) float64.
        faces: (F, 3) int64, counter-clockwise seen from outside.
        codes: (F,) int8 part code of every face (:data:`BODY`, :data:`HANDLE`, :data:`HEAD`).
        pieces: vertex arrays (k, 3) of convex solids approximating this solid.
    """

    vertices: np.ndarray
    faces: np.ndarray
    codes: np.ndarray
    pieces: list[np.ndarray] = field(default_factory=list)

    def moved(self, rotation: np.ndarray | None = None, offset=(0.0, 0.0, 0.0), scale=1.0) -> Solid:
        """The solid scaled (per axis if ``scale`` is a 3-vector), rotated, then translated."""
        rotation = np.eye(3) if rotation is None else np.asarray(rotation, float)
        scale = np.broadcast_to(np.asarray(scale, float), (3,))
        move = lambda p: (p * scale) @ rotation.T + np.asarray(offset, float)  # noqa: E731
        faces = self.faces if np.prod(scale) * np.linalg.det(rotation) > 0 else self.faces[:, ::-1]
        return Solid(move(self.vertices), faces.copy(), self.codes, [move(p) for p in self.pieces])


def rotation_x(angle: float) -> np.ndarray:
    """Rotation matrix about x by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Volume enclosed by a closed mesh, positive when its faces are oriented outwards."""
    v = vertices[faces]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def _orient(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    return faces if signed_volume(vertices, faces) > 0 else faces[:, ::-1].copy()


# ---------------------------------------------------------------------------------------------
# 2-D helpers
# ---------------------------------------------------------------------------------------------


def superellipse(a, b, exponent, m: int = 16, phase: float = 0.0) -> np.ndarray:
    """Points of superellipses |u/a|^e + |v/b|^e = 1, counter-clockwise.

    ``a``, ``b`` and ``exponent`` may be arrays of shape (n,) for n sections at once; the result is
    (m, 2) or (n, m, 2). An exponent of 2 is an ellipse, larger ones tend to a rounded rectangle.
    """
    a, b, e = (np.asarray(x, float)[..., None] for x in (a, b, exponent))
    t = phase + 2 * np.pi * np.arange(m) / m
    c, s = np.cos(t), np.sin(t)
    u = a * np.sign(c) * np.abs(c) ** (2 / e)
    v = b * np.sign(s) * np.abs(s) ** (2 / e)
    return np.stack(np.broadcast_arrays(u, v), axis=-1)


def resample(points: np.ndarray, spacing: float, min_points: int = 2) -> np.ndarray:
    """A polyline resampled at (about) uniform arc length ``spacing``, keeping both ends."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(min_points, int(np.ceil(s[-1] / spacing)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, points[:, k]) for k in range(points.shape[1])], axis=1)


def smoothstep(t):
    """0 below 0, 1 above 1, a C1 ramp between."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


# ---------------------------------------------------------------------------------------------
# Solids
# ---------------------------------------------------------------------------------------------


def revolve(profile: np.ndarray, segments: int, code: int = BODY) -> Solid:
    """Revolve a closed (r, z) polygon about the z axis.

    Args:
        profile: (n, 2) simple polygon with r >= 0; points with r == 0 become single axis
            vertices, so a profile that touches the axis gives a solid without a hole.
        segments: number of angular steps.
        code: part code of every face.
    """
    p = np.asarray(profile, float)
    on_axis = p[:, 0] <= 1e-12
    ang = 2 * np.pi * np.arange(segments) / segments
    index = np.zeros((len(p), segments), dtype=np.int64)
    verts, count = [], 0
    for i, (r, z) in enumerate(p):
        if on_axis[i]:
            verts.append([[0.0, 0.0, z]])
            index[i] = count
            count += 1
        else:
            verts.append(np.stack([r * np.cos(ang), r * np.sin(ang), np.full(segments, z)], axis=1))
            index[i] = count + np.arange(segments)
            count += segments
    a, b = index, np.roll(index, -1, axis=0)
    a1, b1 = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    tris = np.concatenate([np.stack([a, b, b1], -1), np.stack([a, b1, a1], -1)], axis=1).reshape(-1, 3)
    keep = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
    vertices = np.concatenate(verts)
    faces = _orient(vertices, tris[keep])
    return Solid(vertices, faces, np.full(len(faces), code, np.int8))


def loft(rings: np.ndarray, codes=BODY) -> Solid:
    """A closed solid through a sequence of cross-section rings, capped at both ends.

    Args:
        rings: (n, m, 3) ring j of station i; each ring a closed polygon, star-shaped about its
            mean (the caps are fans around it), the stations ordered along the solid.
        codes: one part code, or (n - 1,) codes of the faces between consecutive stations (the
            caps take the code of their neighbouring band).
    """
    rings = np.asarray(rings, float)
    n, m, _ = rings.shape
    codes = np.broadcast_to(np.asarray(codes, np.int8), (n - 1,))
    idx = np.arange(n * m).reshape(n, m)
    a, b = idx[:-1], idx[1:]
    a1, b1 = np.roll(a, -1, axis=1), np.roll(b, -1, axis=1)
    sides = np.concatenate([np.stack([a, b, b1], -1), np.stack([a, b1, a1], -1)], axis=1).reshape(-1, 3)
    # The sides hold the edges ring0[j+1] -> ring0[j] and ringN[j] -> ringN[j+1]; the fans
    # around each end's centre take the reverse edges, so the whole is consistently oriented.
    c0, c1 = n * m, n * m + 1
    j, j1 = np.arange(m), np.roll(np.arange(m), -1)
    first = np.stack([np.full(m, c0), idx[0, j], idx[0, j1]], axis=1)
    last = np.stack([np.full(m, c1), idx[-1, j1], idx[-1, j]], axis=1)
    faces = np.concatenate([sides, first, last])
    centres = np.stack([rings[0].mean(axis=0), rings[-1].mean(axis=0)])
    vertices = np.concatenate([rings.reshape(-1, 3), centres])
    volume = signed_volume(vertices, faces)
    if abs(volume) < 1e-15:
        raise ValueError("loft rings give a degenerate solid")
    if volume < 0:
        faces = faces[:, ::-1].copy()
    face_codes = np.concatenate([np.repeat(codes, 2 * m), np.full(m, codes[0]), np.full(m, codes[-1])])
    return Solid(vertices, faces, face_codes.astype(np.int8))


def x_rings(xs: np.ndarray, sections: np.ndarray, cy=0.0, cz=0.0) -> np.ndarray:
    """Rings (n, m, 3) of sections (n, m, 2) in the (y, z) plane at stations ``xs`` along x,
    centred at (cy, cz) (scalars or arrays of shape (n,))."""
    xs = np.asarray(xs, float)
    n, m, _ = sections.shape
    cy = np.broadcast_to(np.asarray(cy, float), (n,))[:, None]
    cz = np.broadcast_to(np.asarray(cz, float), (n,))[:, None]
    x = np.broadcast_to(xs[:, None], (n, m))
    return np.stack([x, cy + sections[..., 0], cz + sections[..., 1]], axis=-1)


def sweep_rings(path: np.ndarray, sections: np.ndarray) -> np.ndarray:
    """Rings (n, m, 3) of sections (n, m, 2) swept along a path (n, 3) in the x-z plane.

    A section's first coordinate runs along the path's in-plane normal, its second along y.
    """
    tangent = np.gradient(path, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.stack([tangent[:, 2], np.zeros(len(path)), -tangent[:, 0]], axis=1)
    y = np.array([0.0, 1.0, 0.0])
    return path[:, None, :] + sections[..., :1] * normal[:, None, :] + sections[..., 1:] * y


# ---------------------------------------------------------------------------------------------
# Convex pieces
# ---------------------------------------------------------------------------------------------


def _around(rz: np.ndarray, angles: np.ndarray, radial_scale: float = 1.0) -> np.ndarray:
    r, z = rz[:, 0] * radial_scale, rz[:, 1]
    return np.stack(
        [
            (r[:, None] * np.cos(angles)).ravel(),
            (r[:, None] * np.sin(angles)).ravel(),
            np.repeat(z, len(angles)),
        ],
        axis=1,
    )


def revolved_hull(rz: np.ndarray, sectors: int) -> np.ndarray:
    """One convex piece: a convex (r, z) region that touches the axis, revolved in full.

    The points sit on a polygon circumscribing each circle, so the piece contains the exact
    solid of revolution rather than cutting chords into it.
    """
    angles = 2 * np.pi * np.arange(sectors) / sectors
    return _around(np.asarray(rz, float), angles, 1.0 / np.cos(np.pi / sectors))


def sector_hulls(inner: np.ndarray, outer: np.ndarray, sectors: int, phase: float = 0.0) -> list[np.ndarray]:
    """Convex pieces of a revolved band, one per angular sector.

    Args:
        inner: (k, 2) (r, z) points on the band's cavity side; they are pushed out so that each
            piece's cavity face is tangent to the circle at the sector's middle, so no piece
            reaches into the cavity.
        outer: (j, 2) the band's other points, used at the sector's ends and middle.
        sectors: number of sectors.
        phase: angle of the first sector's start.
    """
    half = np.pi / sectors
    pieces = []
    for s in range(sectors):
        a0 = phase + 2 * half * s
        ends = np.array([a0, a0 + 2 * half])
        cavity_side = _around(inner, ends, 1.0 / np.cos(half))
        pieces.append(np.concatenate([cavity_side, _around(outer, np.array([a0, a0 + half, a0 + 2 * half]))]))
    return pieces


def chunk_hulls(rings: np.ndarray, chunks: int) -> list[np.ndarray]:
    """Convex pieces of a loft: the hulls of ``chunks`` runs of consecutive rings (sharing ends)."""
    n = len(rings)
    chunks = max(1, min(chunks, n - 1))
    cuts = np.linspace(0, n - 1, chunks + 1).round().astype(int)
    return [rings[i0 : i1 + 1].reshape(-1, 3).copy() for i0, i1 in zip(cuts[:-1], cuts[1:])]


# ---------------------------------------------------------------------------------------------
# Union
# ---------------------------------------------------------------------------------------------


def _manifold(solid: Solid, first_id: int) -> manifold3d.Manifold:
    mesh = manifold3d.Mesh64(
        vert_properties=np.ascontiguousarray(solid.vertices, np.float64),
        tri_verts=np.ascontiguousarray(solid.faces, np.uint64),
        face_id=np.arange(first_id, first_id + len(solid.faces), dtype=np.uint64),
    )
    result = manifold3d.Manifold(mesh)
    if result.status() != manifold3d.Error.NoError:
        raise ValueError(f"solid is not a closed manifold: {result.status()}")
    return result


def unite(solids: list[Solid], cut: list[Solid] = ()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Union of ``solids`` minus ``cut``, with every output face's part code.

    Returns:
        vertices (V, 3) float64, faces (F, 3) int64, codes (F,) int8.
    """
    if len(solids) == 1 and not cut:  # nothing to unite: the solid is already closed
        return solids[0].vertices, solids[0].faces, solids[0].codes
    codes, manifolds, first = [], [], 0
    for group in (solids, cut):
        made = []
        for solid in group:
            made.append(_manifold(solid, first))
            codes.append(solid.codes)
            first += len(solid.faces)
        manifolds.append(made)
    result = manifold3d.Manifold.batch_boolean(manifolds[0], manifold3d.OpType.Add)
    if manifolds[1]:
        result = manifold3d.Manifold.batch_boolean([result, *manifolds[1]], manifold3d.OpType.Subtract)
    out = result.to_mesh64()
    vertices = np.asarray(out.vert_properties, np.float64)[:, :3]
    faces = np.asarray(out.tri_verts, np.int64)
    return vertices, faces, np.concatenate(codes)[np.asarray(out.face_id, np.int64)]
