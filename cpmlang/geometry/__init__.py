"""Pose and point math: the one implementation every layer uses.

* :mod:`~cpmlang.geometry.se3`: batched SE(3) / so(3) exp, log, Jacobians, compose, invert and
  geodesic interpolation in torch (numpy in/out for :func:`interpolate`);
* :mod:`~cpmlang.geometry.poses`: numpy pose helpers (build a pose, move points, the rigidity
  check, the rotation angle, a rotation's quaternion for PyBullet);
* :mod:`~cpmlang.geometry.frames`: part and object frames (torch, with numpy wrappers);
* :mod:`~cpmlang.geometry.points`: resampling and centring clouds, sampling triangle surfaces;
* :mod:`~cpmlang.geometry.rotation6d`: the continuous 6D rotation (+ translation) pose vector.

Names are imported on first use, so the numpy modules (``poses``, ``points``) load no torch.
"""

from __future__ import annotations

import importlib

_SE3 = (
    "compose",
    "from_matrix",
    "geodesic_path",
    "interpolate",
    "keypose_path",
    "path_segments",
    "invert",
    "se3_exp",
    "se3_left_jacobian",
    "se3_left_jacobian_blocks",
    "se3_left_jacobian_inverse",
    "se3_log",
    "so3_exp",
    "so3_left_jacobian",
    "so3_left_jacobian_inverse",
    "so3_log",
    "to_matrix",
    "translation",
    "translation_adjoint",
    "waypoint_fractions",
)

__all__ = list(_SE3)


def __getattr__(name: str):
    if name not in _SE3:
        raise AttributeError(f"module 'cpmlang.geometry' has no attribute '{name}'")
    value = getattr(importlib.import_module("cpmlang.geometry.se3"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_SE3})
