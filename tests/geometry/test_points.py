"""Resampling, centring and surface sampling of point clouds."""

from __future__ import annotations

import numpy as np
import pytest

from cpmlang.geometry.points import centred, resample_centred, resample_indices, sample_surface, triangle_areas


@pytest.mark.parametrize("size", [3, 100, 600])
def test_resample_centred_centres_on_the_centroid_of_every_point(size):
    points = np.random.default_rng(1).normal(size=(size, 3)).astype(np.float32) + 5
    chosen, centroid = resample_centred(points, 512, np.random.default_rng(2))
    assert chosen.shape == (512, 3) and chosen.dtype == np.float32 and centroid.dtype == np.float64
    np.testing.assert_allclose(centroid, points.astype(np.float64).mean(axis=0))
    index = resample_indices(size, 512, np.random.default_rng(2))
    np.testing.assert_array_equal(chosen, centred(points[index], centroid))
    if size >= 512:
        assert len(set(index.tolist())) == 512  # no repeats when there are enough points


def _square():
    vertices = np.array([[0.0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0], [5, 5, 5]])
    return vertices, np.array([[0, 1, 2], [0, 2, 3], [4, 4, 4]])


def test_triangle_areas():
    np.testing.assert_allclose(triangle_areas(*_square()), [1.0, 1.0, 0.0])


@pytest.mark.parametrize("barycentric", ["fold", "sqrt"])
def test_sample_surface_stays_on_the_triangles_and_is_uniform(barycentric):
    vertices, faces = _square()
    points, face = sample_surface(vertices, faces, 4000, np.random.default_rng(0), barycentric=barycentric, return_faces=True)
    assert points.shape == (4000, 3) and face.shape == (4000,)
    assert (points[:, 2] == 0).all() and (points[:, 0] >= 0).all() and (points[:, 0] <= 2).all()
    assert (face != 2).all()  # a degenerate face is never drawn
    assert abs((points[:, 0] < 1).mean() - 0.5) < 0.05  # area-uniform over the square
    lower = points[face == 0]
    assert (lower[:, 1] <= lower[:, 0] / 2 + 1e-12).all()  # each point in its own triangle


def test_sample_surface_of_nothing_is_empty():
    vertices, faces = _square()
    assert sample_surface(vertices, faces[:0], 10, np.random.default_rng(0)).shape == (0, 3)
    assert sample_surface(vertices, faces[2:], 10, np.random.default_rng(0)).shape == (0, 3)
    with pytest.raises(ValueError, match="barycentric"):
        sample_surface(vertices, faces, 10, np.random.default_rng(0), barycentric="nope")
