"""The energies of the shipped analytic relations: ``clear``, ``above``, ``upright``, ``level``.

Each is a function ``energy(transforms, function_points, object_points, options) -> (K,)`` of

* ``transforms`` (K, M, 4, 4): F's trajectory transforms (docs/formats.md, Poses) at the M
  fractions of its phase: 0 for ``start``, 1 for ``end``, evenly spaced fractions for
  ``path`` (:func:`cpmlang.compose.analytic.phase_fractions`), interpolated as the trajectory
  file's waypoints are;
* ``function_points`` (P, 3): the observed points of F's part (world frame, float64);
* ``object_points`` (Q, 3) or ``None``: the points of the other object's part (or what the
  energy's ``prepare`` made of them);
* ``options``: the relation's numbers (``margin``, ``by``, ``until``), defaults filled in.

Energies are written to be about 1 at a violation of one length scale (:data:`LENGTH_SCALE`),
so one guidance scale fits them all. An energy may carry two attributes:

* ``reach(options) -> metres`` (clear's: its margin): a promise that the energy is 0 wherever
  every point of F's part is farther than that from the other part's bounding box, so the
  guidance may skip such samples before interpolating any path;
* ``prepare(object_points) -> object`` (clear's: :func:`solid_hull`, a :class:`Solid`), run once per run; the
  energy then receives that object in place of the points.

A spec names its energy as ``module:function``: ``cpmlang.compose.energies:clear`` (the names
are also importable from :mod:`cpmlang.compose.analytic`, where specs written before this
module existed point).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from cpmlang.errors import CpmError

__all__ = ["LENGTH_SCALE", "LEVEL_TOLERANCE_DEG", "Solid", "above", "clear", "level", "solid_hull", "upright"]

LENGTH_SCALE = 0.01  # m: an energy is ~1 at a violation of this size


def _moved(transforms: Tensor, points: Tensor) -> Tensor:
    """``points`` (P, 3) moved by each transform: (K, M, P, 3)."""
    return torch.einsum("kmij,pj->kmpi", transforms[..., :3, :3], points) + transforms[..., None, :3, 3]


class Solid(NamedTuple):
    """The other part as a solid (:func:`solid_hull`): its convex hull's facet planes (H, 4),
    rows ``(n, b)`` with unit outward normals ``n``, so ``max_h (n_h . p + b_h)`` is negative
    inside and, outside, a lower bound on the distance to it; and its bounding box."""

    planes: Tensor
    low: Tensor  # (3,)
    high: Tensor  # (3,)


def solid_hull(object_points: Tensor) -> Solid:
    """The convex hull of ``object_points`` (Q, 3) as a :class:`Solid` (:func:`clear`'s ``prepare``)."""
    from scipy.spatial import ConvexHull, QhullError

    points = object_points.detach().double().numpy()
    try:
        equations = ConvexHull(points).equations
    except (QhullError, ValueError):  # flat or too few points: joggled, still a hull
        try:
            equations = ConvexHull(points, qhull_options="QJ").equations
        except (QhullError, ValueError) as error:
            raise CpmError(f"clear: cannot build a solid from {len(points)} points of the other part ({error})") from None
    return Solid(torch.from_numpy(equations).to(object_points), object_points.amin(dim=0), object_points.amax(dim=0))


def clear(transforms: Tensor, function_points: Tensor, object_points: Solid | None, options: dict) -> Tensor:
    """``clear(part(F), part(B)) margin M``: every point of F's part stays at least ``margin``
    outside the other part, taken as a solid: the convex hull of its points (so F may not
    pass through a glass's bowl, nor under it beside the stem; a cloud's points alone have
    no inside, and a point of F that got inside B would be pushed deeper by the distance to
    B's nearest point). Energy: the mean over evaluated poses of the sum over F's points of
    ``(max(0, margin - d) / LENGTH_SCALE)^2``, ``d`` the signed distance to the hull (negative
    inside; outside, a lower bound on the distance, exact beside a facet).

    ``object_points`` here is the :class:`Solid` of the part's points, made once per run
    (``clear.prepare``)."""
    if object_points is None:
        raise CpmError("clear needs a part of the other object")
    margin = float(options.get("margin", 0.01))
    normals, offsets = object_points.planes[:, :3], object_points.planes[:, 3]
    moved = _moved(transforms, function_points).reshape(-1, 3)  # (K M P, 3)
    with torch.no_grad():
        # Only F's points inside the solid's box widened by the margin can be too close (the
        # hull lies in its box); of those, only the ones that are enter the graph.
        low, high = object_points.low - margin, object_points.high + margin
        near = ((moved >= low) & (moved <= high)).all(dim=-1).nonzero()[:, 0]
        near = near[(moved[near] @ normals.T + offsets).amax(dim=-1) < margin]
    distance = (moved[near] @ normals.T + offsets).amax(dim=-1)
    violation = (torch.relu(margin - distance) / LENGTH_SCALE) ** 2
    num_poses, num_points = transforms.shape[1], len(function_points)
    return transforms.new_zeros(len(transforms)).index_add(0, near // (num_poses * num_points), violation) / num_poses


clear.prepare = solid_hull
clear.reach = lambda options: float(options.get("margin", 0.01))


def above(transforms: Tensor, function_points: Tensor, object_points: Tensor | None, options: dict) -> Tensor:
    """``above(part(F), part(A)) by H``: the lowest point of F's part is at least ``by`` higher
    than the highest point of the other part. Energy: ``(max(0, by - gap) / LENGTH_SCALE)^2``
    averaged over the evaluated poses."""
    if object_points is None:
        raise CpmError("above needs a part of the other object")
    height = float(options.get("by", 0.0))
    lowest = _moved(transforms, function_points)[..., 2].amin(dim=-1)  # (K, M)
    gap = lowest - object_points[:, 2].max()
    return ((torch.relu(height - gap) / LENGTH_SCALE) ** 2).mean(dim=-1)


def upright(transforms: Tensor, function_points: Tensor, object_points: Tensor | None, options: dict) -> Tensor:
    """``upright(part(F))``: F keeps the orientation it was observed in about the vertical (its
    observed up stays up; it may turn about the vertical). Energy: ``(1 - cos(tilt)) / (1 -
    cos(10 degrees))``, the tilt of the transform's rotation away from the vertical, averaged
    over the evaluated poses: 1 at a 10-degree tilt."""
    cosine = transforms[..., 2, 2]  # the vertical's image, projected on the vertical
    return ((1.0 - cosine) / (1.0 - math.cos(math.radians(10.0)))).mean(dim=-1)


LEVEL_TOLERANCE_DEG = 10.0  # level(F): the tilt F may take before the energy rises


def level(transforms: Tensor, function_points: Tensor, object_points: Tensor | None, options: dict) -> Tensor:
    """``level(F) until U``: F tilts at most :data:`LEVEL_TOLERANCE_DEG` from the orientation
    it was observed in (it may turn about the vertical), e.g. over the first part of a pour's
    path so nothing spills on the way. A hinge, unlike :func:`upright`: zero within the
    tolerance. Energy: ``(max(0, c_tol - cos(tilt)) / (1 - c_tol))^2`` averaged over the
    evaluated poses, ``c_tol`` the tolerance's cosine: 1 at a ~14-degree tilt."""
    tolerance = math.cos(math.radians(LEVEL_TOLERANCE_DEG))
    cosine = transforms[..., 2, 2]
    return ((torch.relu(tolerance - cosine) / (1.0 - tolerance)) ** 2).mean(dim=-1)
