"""Revolved vessels (the wall, floor, lip and base of every container) and their convex pieces.

A vessel is described by its cavity: a flat floor of radius ``floor_radius`` at ``floor_height``
and an inner wall r(s) = r_f + gain * f(s) + taper * s + bulge * sin(pi s), z = z_f + depth * s
for s in [0, 1], with f(s) = (1 - (1 - s)^p)^(1/q). Every term is concave in z, so the cavity's
(r, z) cross-section is convex; two things follow and are relied on: the frustum named by the
``info`` cavity keys lies inside the cavity, and the collision pieces can be made never to reach
into it (see :func:`wall_pieces`). The outer surface is the inner one offset along its normals
(thicker under the floor), closed over the top by a round or flat lip, and the base (flat, a
foot ring, or a stem and foot) is drawn below it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpmlang.objects.geometry import (
    BODY,
    Solid,
    resample,
    revolve,
    revolved_hull,
    sector_hulls,
    smoothstep,
)

SPACING = 0.004  # profile spacing (m): fine enough for the 1 cm rim band and the floor band
FLOOR_SPACING = 0.008
TURN_WEIGHT = 0.025  # metres of "length" per radian turned, so curved stretches get more points


@dataclass(frozen=True)
class Cavity:
    """The shape of a vessel's cavity and walls (see the module docstring for the formula)."""

    floor_radius: float
    floor_height: float
    depth: float
    gain: float
    p: float
    q: float
    taper: float = 0.0
    bulge: float = 0.0
    wall: float = 0.004  # side wall thickness
    floor: float = 0.006  # thickness under the floor
    lip: str = "round"  # "round" or "flat"
    lip_thinning: float = 0.0  # fraction by which the wall thins towards the top


@dataclass
class Vessel:
    """A built vessel: the solid (with convex pieces), its profile curves and cavity info."""

    solid: Solid
    inner: np.ndarray  # (k, 2) cavity outline from the axis along the floor, up to the top
    outer: np.ndarray  # (k, 2) the same points offset outwards
    floor_index: int  # index in ``inner`` of the floor's outer edge
    lip: np.ndarray  # (j, 2) lip points from the outer top to the inner top (exclusive)
    info: dict[str, float]

    def outer_radius(self, z):
        """Outer radius of the side wall at height(s) ``z``."""
        o = self.outer[self.floor_index :]
        return np.interp(z, o[:, 1], o[:, 0])

    def mid_radius(self, z):
        """Radius of the middle of the side wall at height(s) ``z`` (where handles are anchored)."""
        mid = 0.5 * (self.inner + self.outer)[self.floor_index :]
        return np.interp(z, mid[:, 1], mid[:, 0])

    def inner_radius(self, z) -> np.ndarray:
        """Cavity radius at height(s) ``z`` between the floor and the inner top."""
        i = self.inner[self.floor_index :]
        return np.interp(z, i[:, 1], i[:, 0])


def _curve_resample(points: np.ndarray, spacing: float) -> np.ndarray:
    """Resample by arc length plus turning, so fillets get points as well as long straights."""
    d = np.diff(points, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    turn = np.abs(np.diff(heading, prepend=heading[0]))
    metric = np.concatenate([[0.0], np.cumsum(np.linalg.norm(d, axis=1) + TURN_WEIGHT * turn)])
    n = max(3, int(np.ceil(metric[-1] / spacing)) + 1)
    t = np.linspace(0, metric[-1], n)
    return np.stack([np.interp(t, metric, points[:, 0]), np.interp(t, metric, points[:, 1])], axis=1)


def cavity_curve(c: Cavity) -> tuple[np.ndarray, np.ndarray, int]:
    """Inner outline (k, 2), its outward unit normals (k, 2) and the floor edge's index."""
    s = np.linspace(0.0, 1.0, 1200)
    f = (1 - (1 - s) ** c.p) ** (1 / c.q)
    r = c.floor_radius + c.gain * f + c.taper * s + c.bulge * np.sin(np.pi * s)
    wall = _curve_resample(np.stack([r, c.floor_height + c.depth * s], axis=1), SPACING)
    floor = resample(np.array([[0.0, c.floor_height], [c.floor_radius, c.floor_height]]), FLOOR_SPACING)
    inner = np.concatenate([floor[:-1], wall])
    k = len(floor) - 1
    tangent = np.gradient(inner, axis=0)
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    normal[: k + 1] = (0.0, -1.0)
    return inner, normal, k


def _lip(inner_top: np.ndarray, outer_top: np.ndarray, up: np.ndarray, kind: str) -> np.ndarray:
    """Lip points from the outer top to the inner top, both ends excluded."""
    if kind == "flat":
        return np.zeros((0, 2))
    centre, radius = 0.5 * (inner_top + outer_top), 0.5 * np.linalg.norm(outer_top - inner_top)
    e1 = (outer_top - centre) / radius
    e2 = up - (up @ e1) * e1
    e2 /= np.linalg.norm(e2)
    phi = np.linspace(0, np.pi, 9)[1:-1]
    return centre + radius * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)


def sector_count(radius: float, wall: float) -> int:
    """Angular sectors so that a piece's cavity face stays within ~1 mm of the true wall."""
    tol = min(0.001, 0.3 * wall)
    return int(np.clip(np.ceil(np.pi / np.arccos(radius / (radius + tol))), 12, 32))


def wall_pieces(inner: np.ndarray, outer: np.ndarray, start: int, lip: np.ndarray, sectors: int, wall: float):
    """Convex pieces of the side wall: bands along the profile, each cut into angular sectors.

    In a band, the cavity side is replaced by the line parallel to the band's inner chord and
    tangent to the inner curve; since the cavity is convex, the cavity lies wholly on one side
    of that line, so no piece enters it (the band's ends are recessed by at most ``max_sag``).
    Around the axis, :func:`sector_hulls` makes each sector's cavity face tangent to the wall.
    """
    max_sag = min(0.3 * wall, 0.0008)
    pieces, a, n = [], start, len(inner)
    while a < n - 1:
        b = a + 1
        while b + 1 < n and _sag(inner[a : b + 2]) <= max_sag and b + 1 - a <= 12:
            b += 1
        chord = inner[b] - inner[a]
        nc = np.array([chord[1], -chord[0]]) / np.linalg.norm(chord)  # points into the wall
        if nc @ (outer[a] - inner[a]) < 0:
            nc = -nc
        sag = max(0.0, float(((inner[a : b + 1] - inner[a]) @ nc).max()))
        pieces += sector_hulls(np.array([inner[a], inner[b]]) + sag * nc, outer[a : b + 1], sectors)
        a = b
    if len(lip):
        # The round lip is its own half-disc piece: its cavity side is the arc itself, which
        # leaves the wall along the wall's tangent, so it cannot reach into the opening.
        pieces += sector_hulls(np.concatenate([lip, inner[-1:]]), outer[-1:], sectors)
    return pieces


def _sag(points: np.ndarray) -> float:
    chord = points[-1] - points[0]
    nc = np.array([chord[1], -chord[0]]) / np.linalg.norm(chord)
    d = (points - points[0]) @ nc
    return float(np.abs(d).max())


def build_vessel(
    c: Cavity,
    segments: int,
    base_outline: np.ndarray | None = None,
    base_pieces: tuple[np.ndarray, ...] = (),
) -> Vessel:
    """Revolve a vessel from its cavity description.

    Args:
        c: the cavity and wall.
        segments: angular resolution of the mesh.
        base_outline: optional (k, 2) polyline from the axis outwards replacing the underside of
            the floor; it must end on the flat underside (r below ``c.floor_radius``, z at
            ``c.floor_height - c.floor``). None: the vessel stands on its flat underside.
        base_pieces: (r, z) convex regions touching the axis, each revolved into one convex
            piece covering the base outline's solid.
    """
    inner, normal, k = cavity_curve(c)
    thickness = c.wall + (c.floor - c.wall) * np.clip(-normal[:, 1], 0.0, 1.0) ** 4
    top = inner[-1, 1]
    thickness *= 1.0 - c.lip_thinning * smoothstep((inner[:, 1] - (top - 0.02)) / 0.02)
    outer = inner + thickness[:, None] * normal
    up = inner[-1] - inner[-2]
    lip = _lip(inner[-1], outer[-1], up / np.linalg.norm(up), c.lip)
    if base_outline is None:
        under = outer
    else:
        r_join = base_outline[-1, 0]
        under = np.concatenate([base_outline, outer[outer[:, 0] > r_join + 1e-6]])
    profile = np.concatenate([under, lip, inner[::-1]])
    solid = revolve(profile, segments, BODY)

    sectors = sector_count(float(inner[:, 0].max()), c.wall)
    floor_piece = np.concatenate([inner[: k + 1], outer[: k + 1]])
    pieces = [revolved_hull(floor_piece, sectors)]
    pieces += wall_pieces(inner, outer, k, lip, sectors, c.wall)
    pieces += [revolved_hull(p, sectors) for p in base_pieces]
    solid.pieces = pieces

    rim_points = np.concatenate([outer[-1:], lip, inner[-1:]])
    info = {
        "rim_height": float(profile[:, 1].max()),
        "rim_radius": float(rim_points[:, 0].max()),
        "inner_radius_top": float(rim_points[:, 0].min()),
        "inner_radius_bottom": float(c.floor_radius),
        "floor_height": float(c.floor_height),
        "max_radius": float(profile[:, 0].max()),
    }
    return Vessel(solid, inner, outer, k, lip, info)


def ring_base(floor_radius: float, ring_outer: float, width: float, height: float):
    """A foot ring under the floor: (outline, pieces) for :func:`build_vessel`.

    The floor's underside must sit at z = ``height``; the recess inside the ring is filled in
    the collision piece (it faces the table, not the cavity).
    """
    assert ring_outer < floor_radius
    chamfer = 0.3 * height
    ring_inner = ring_outer - width
    outline = np.array(
        [
            [0.0, height],
            [ring_inner, height],
            [ring_inner + chamfer, 0.0],
            [ring_outer - chamfer, 0.0],
            [ring_outer, height],
        ]
    )
    piece = np.array([[0.0, 0.0], [ring_outer - chamfer, 0.0], [ring_outer, height], [0.0, height]])
    return outline, (piece,)


def stem_base(
    foot_radius: float,
    foot_thickness: float,
    stem_radius: float,
    stem_top: float,
    fillet: float,
    knob: float = 0.0,
):
    """A wine glass's foot and stem: (outline, pieces) for :func:`build_vessel`.

    The bowl's flat underside sits at z = ``stem_top``; the stem meets it with a fillet, so
    the bowl's floor radius must exceed ``stem_radius + fillet``.
    """
    edge = 0.4 * foot_thickness
    z0 = foot_thickness  # the foot's top rises from its edge to the stem: a domed foot
    z = np.linspace(z0, stem_top, max(8, int((stem_top - z0) / 0.003)))
    d_low, d_high = z - z0, stem_top - z
    r = np.full_like(z, stem_radius)
    for d in (d_low, d_high):
        near = d < fillet
        r[near] += fillet - np.sqrt(fillet**2 - (fillet - d[near]) ** 2)
    if knob:
        mid = z0 + 0.45 * (stem_top - z0)
        r += knob * np.exp(-(((z - mid) / (0.08 * (stem_top - z0) + 0.002)) ** 2))
    outline = np.concatenate([[[0.0, 0.0], [foot_radius, 0.0], [foot_radius, edge]], np.stack([r, z], axis=1)])
    # Pieces: the foot, then the stem in three slices (fillet, shaft, fillet) so the hulls
    # do not turn the concave fillets into one wide cone.
    foot = np.array([[0.0, 0.0], [foot_radius, 0.0], [foot_radius, edge], [r[0], z0], [0.0, z0]])
    cuts = [0, np.searchsorted(z, z0 + fillet), np.searchsorted(z, stem_top - fillet), len(z) - 1]
    slices = []
    for i0, i1 in zip(cuts[:-1], cuts[1:]):
        if i1 <= i0:
            continue
        seg = np.stack([r[i0 : i1 + 1], z[i0 : i1 + 1]], axis=1)
        slices.append(np.concatenate([seg, [[0.0, z[i0]], [0.0, z[i1]]]]))
    return outline, (foot, *slices)
