"""Numpy pose helpers: the stable rotation angle, the rigidity check, PyBullet's quaternion."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cpmlang.geometry.poses import is_rigid, pose_from, quaternion_xyzw, rotation_angle, transform_points


def _about_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-9, 1e-6, 0.3, 2.0, np.pi - 1e-4, np.pi - 1e-7, np.pi - 1e-10, np.pi])
def test_rotation_angle_is_accurate_near_zero_and_pi(angle):
    assert abs(rotation_angle(_about_x(angle)) - angle) <= 4e-16 * max(1.0, angle)


def test_arccos_would_lose_the_digits_the_atan2_formula_keeps():
    for angle in (1e-9, np.pi - 1e-9):
        r = _about_x(angle)
        arccos = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
        assert abs(arccos - angle) > 1e-10 and abs(rotation_angle(r) - angle) < 1e-15


def test_rotation_angle_of_a_relative_rotation_is_batched_and_symmetric():
    a, b = Rotation.random(50, random_state=1).as_matrix(), Rotation.random(50, random_state=2).as_matrix()
    expected = (Rotation.from_matrix(a).inv() * Rotation.from_matrix(b)).magnitude()
    np.testing.assert_allclose(rotation_angle(a, b), expected, atol=1e-12)
    np.testing.assert_allclose(rotation_angle(b, a), expected, atol=1e-12)
    assert rotation_angle(a[:10].reshape(2, 5, 3, 3), b[:10].reshape(2, 5, 3, 3)).shape == (2, 5)


def test_is_rigid_per_pose():
    good = pose_from(Rotation.random(random_state=3).as_matrix(), [0.1, -0.2, 0.3])
    reflected = good.copy()
    reflected[:3, 0] *= -1
    scaled = good.copy()
    scaled[:3, :3] *= 2
    bottom = good.copy()
    bottom[3, 0] = 0.01
    nearly = good.copy()
    nearly[0, 0] += 1e-6
    assert is_rigid(good) and is_rigid(nearly)
    np.testing.assert_array_equal(
        is_rigid(np.stack([good, reflected, scaled, bottom, nearly])), [True, False, False, False, True]
    )
    assert not is_rigid(nearly, tolerance=1e-7)


def test_quaternion_matches_scipy_in_every_branch():
    rotations = [
        *Rotation.random(100, random_state=4).as_matrix(),
        np.eye(3),
        np.diag([1.0, -1, -1]),
        np.diag([-1.0, 1, -1]),
        np.diag([-1.0, -1, 1]),
    ]
    for r in rotations:
        q = np.array(quaternion_xyzw(r))
        expected = Rotation.from_matrix(r).as_quat()  # (x, y, z, w)
        assert np.allclose(q, expected, atol=1e-12) or np.allclose(q, -expected, atol=1e-12)


def test_transform_points_and_pose_from():
    rotation = Rotation.random(random_state=5).as_matrix()
    pose = pose_from(rotation, [1.0, 2.0, 3.0])
    points = np.random.default_rng(0).normal(size=(7, 3)).astype(np.float32)
    moved = transform_points(pose, points)
    assert moved.dtype == np.float64
    np.testing.assert_allclose(moved, (pose @ np.c_[points, np.ones(7)].T).T[:, :3], atol=1e-12)


def test_the_numpy_modules_load_no_torch():
    code = "import sys, cpmlang.geometry.poses, cpmlang.geometry.points, cpmlang.geometry; assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
