"""Numpy pose helpers (docs/formats.md, Conventions: 4x4 matrices acting on column vectors).

No torch here: the simulator, the file readers and the object generator use these.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RIGID_TOLERANCE", "is_rigid", "pose_from", "quaternion_xyzw", "rotation_angle", "transform_points"]

RIGID_TOLERANCE = 1e-4  # JSON round trips and float32 upstream leave ~1e-7; 1e-4 catches real errors


def pose_from(rotation: np.ndarray, translation) -> np.ndarray:
    """The (4, 4) float64 pose ``[R t; 0 1]``."""
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = translation
    return pose


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``pose @ x`` for points (n, 3) (float64)."""
    return np.asarray(points, np.float64) @ pose[:3, :3].T + pose[:3, 3]


def is_rigid(poses: np.ndarray, tolerance: float = RIGID_TOLERANCE) -> np.ndarray:
    """Per pose of ``poses`` (*B, 4, 4): is it a rotation and a translation?

    Orthonormal rotation block (every entry of ``R^T R - I`` within ``tolerance``), positive
    determinant and a bottom row ``(0, 0, 0, 1)`` (within ``tolerance``). Returns a bool array
    of shape (*B,) (a 0-d array for one pose); poses must be finite.
    """
    poses = np.asarray(poses, np.float64)
    rot = poses[..., :3, :3]
    orthonormal = np.abs(np.swapaxes(rot, -1, -2) @ rot - np.eye(3)).max(axis=(-2, -1)) < tolerance
    bottom = np.abs(poses[..., 3, :] - [0, 0, 0, 1]).max(axis=-1) < tolerance
    return orthonormal & (np.linalg.det(rot) > 0) & bottom


def rotation_angle(a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """The angle (rad, in [0, pi]) of rotations (*B, 3, 3), or of ``a^T b`` given ``b``.

    ``atan2(sin, cos)`` with ``sin = |vee(R - R^T)| / 2`` and ``cos = (tr R - 1) / 2``: accurate to
    round-off at every angle, where ``arccos((tr R - 1) / 2)`` loses half the digits near 0 and
    near pi (there the cosine is flat).
    """
    r = np.asarray(a) if b is None else np.einsum("...ji,...jk->...ik", a, b)
    vee = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], axis=-1)
    cosine = (np.trace(r, axis1=-2, axis2=-1) - 1) / 2
    return np.arctan2(np.linalg.norm(vee, axis=-1) / 2, cosine)


def quaternion_xyzw(rotation: np.ndarray) -> list[float]:
    """(x, y, z, w), PyBullet's order, of one rotation matrix (3, 3).

    Plain Python on one matrix (scipy's is ~50x slower per call; the batched, differentiable
    torch version is :func:`cpmlang.geometry.se3.so3_log`'s Shepperd step).
    """
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    return [float(x) for x in q]
