"""The quality figures' rotation error: the stable angle, in degrees."""

from __future__ import annotations

import numpy as np

from cpmlang.compose.quality import _rotation_angle_deg


def test_rotation_error_is_exact_near_zero_and_half_a_turn():
    def about_z(angle):
        c, s = np.cos(angle), np.sin(angle)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    angles = np.array([1e-9, 0.5, np.pi - 1e-9])
    a = np.stack([np.eye(3)] * 3)
    b = np.stack([about_z(t) for t in angles])
    np.testing.assert_allclose(_rotation_angle_deg(a, b), np.degrees(angles), rtol=1e-12)
