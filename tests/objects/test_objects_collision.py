"""Convex collision pieces: non-degenerate, covering the surface, and keeping cavities empty."""

from __future__ import annotations

import numpy as np
import pytest
from objects_testkit import CONTAINERS, SEED_GROUPS, cavity_points, hull_planes, instances, outside_distance
from scipy.spatial import ConvexHull

from cpmlang.objects import CATEGORIES, sample_points

ALL = list(CATEGORIES)
CHECKED = range(3)  # seeds per category for the (slower) point-in-piece checks


@pytest.mark.parametrize("category", ALL)
@pytest.mark.parametrize("seeds", SEED_GROUPS)
def test_pieces_are_convex_solids(category, seeds):
    for obj in instances(category, seeds):
        assert obj.convex_pieces
        for piece in obj.convex_pieces:
            assert piece.ndim == 2 and piece.shape[1] == 3 and len(piece) >= 4
            assert np.isfinite(piece).all()
            assert ConvexHull(piece).volume > 1e-10


@pytest.mark.parametrize("category", ALL)
def test_pieces_cover_the_surface(category):
    rng = np.random.default_rng(1)
    for obj in instances(category, CHECKED):
        planes = [hull_planes(p) for p in obj.convex_pieces]
        pts, _ = sample_points(obj, 2000, rng)
        near = outside_distance(pts, planes) <= 0.003
        assert near.mean() > 0.97, (category, obj.seed, near.mean())


@pytest.mark.parametrize("category", CONTAINERS)
def test_cavity_stays_empty(category):
    rng = np.random.default_rng(2)
    for obj in instances(category, CHECKED):
        planes = [hull_planes(p) for p in obj.convex_pieces]
        pts = cavity_points(obj, 3000, rng)
        filled = (outside_distance(pts, planes) < 0).mean()
        assert filled < 0.001, (category, obj.seed, filled)
