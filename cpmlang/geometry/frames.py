"""Part and object frames, and the map between a skill's constraints (the paper's ``f_to_part``).

Every frame here has the world's orientation (paper, section 3.2) and is fixed by a centroid:
the object frame of X at the centroid of X's observed points, the part frame of P at the
centroid of P's points. A world-frame pose ``T_W`` (docs/formats.md, Conventions: it moves F's observed
points, ``x_target = T_W x_scene``) and the pose between the part frames of a constraint
``(P_A, P_F)`` are related by

    T_W = Trans(c_PA) @ T_part @ Trans(-c_PF)

so between the part frames of two constraints i and j

    T_j = Trans(-(c_PA_j - c_PA_i)) @ T_i @ Trans(c_PF_j - c_PF_i).

That is ``(T_{A,P_A})^-1 T_AF T_{F,P_F}`` of the paper with the offsets taken relative to the
reference constraint instead of the object centroids; the object frame is the special case of a
"part" that is the whole object.

The map's Jacobian in SE(3)'s exponential coordinates (:func:`frame_change_jacobian`): write
``xi = (v, w)`` for ``log T_i`` and ``xi'`` for ``log T_j``. Perturbing ``xi`` by ``d`` moves
``T_i`` to ``exp(J_l(xi) d) T_i`` (the left Jacobian), hence ``T_j`` to
``exp(Ad_L J_l(xi) d) T_j`` with ``L = Trans(-a)``, so

    d xi' / d xi = J_l(xi')^-1 Ad_L J_l(xi),      Ad_L = [[I, -[a]x], [0, I]].

While ``|w| < pi`` the log returns ``w' = w`` and ``J_l(xi')``, ``J_l(xi)`` share their
rotation blocks, so the product is ``[[I, M], [0, I]]``: the rotation passes through, the
translation shifts, and the one non-trivial block ``M = dv'/dw`` grows with the offsets:
``M = -J^-1 (Q(v' - v, w) + [a]x J)`` with Barfoot's ``Q``, linear in its first argument. Its
determinant is exactly 1, so the change of variables adds no log-determinant term. (Past
``|w| = pi`` the principal log re-charts the rotation, ``w'`` is no longer ``w``, and the same
formula, still exact, includes that re-charting.)
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from cpmlang.geometry.se3 import (
    se3_change_translation_frame,
    se3_left_jacobian,
    se3_left_jacobian_inverse,
    se3_q_product,
    so3_angle,
    so3_left_jacobian_product,
    translation,
    translation_adjoint,
)

__all__ = [
    "change_part_frame",
    "change_part_frame_tangent",
    "frame_change_jacobian",
    "frame_poses",
    "frame_poses_to_world",
    "part_to_world",
    "pull_back_covector",
    "world_to_part",
]


def change_part_frame(pose: Tensor, anchor_offset: Tensor, function_offset: Tensor) -> Tensor:
    """Re-express part-frame poses (*B, 4, 4) in other part frames.

    Args:
        pose: poses between the reference part frames.
        anchor_offset: (3,) ``c_PA_target - c_PA_reference``.
        function_offset: (3,) ``c_PF_target - c_PF_reference``.
    """
    return translation(-anchor_offset).to(pose) @ pose @ translation(function_offset).to(pose)


def part_to_world(pose: Tensor, anchor_part_centroid: Tensor, function_part_centroid: Tensor) -> Tensor:
    """World-frame poses (*B, 4, 4) from poses between the part frames of one constraint."""
    return change_part_frame(pose, -anchor_part_centroid, -function_part_centroid)


def world_to_part(pose: Tensor, anchor_part_centroid: Tensor, function_part_centroid: Tensor) -> Tensor:
    """Poses between one constraint's part frames from world-frame poses (*B, 4, 4)."""
    return change_part_frame(pose, anchor_part_centroid, function_part_centroid)


def frame_poses(world_poses: np.ndarray, anchor_origin: np.ndarray, function_origin: np.ndarray) -> np.ndarray:
    """World-frame poses (..., 4, 4) expressed between two frames of the world's orientation
    at ``anchor_origin`` and ``function_origin`` (part or object centroids), float64 numpy."""
    poses = torch.from_numpy(np.asarray(world_poses, dtype=np.float64))
    return world_to_part(poses, torch.as_tensor(anchor_origin), torch.as_tensor(function_origin)).numpy()


def frame_poses_to_world(poses: Tensor | np.ndarray, anchor_origin: np.ndarray, function_origin: np.ndarray) -> np.ndarray:
    """The inverse of :func:`frame_poses`: poses (..., 4, 4) between the frames back to world
    poses, float64 numpy."""
    poses = torch.as_tensor(np.asarray(poses) if isinstance(poses, np.ndarray) else poses.detach()).double()
    return part_to_world(poses, torch.as_tensor(anchor_origin).double(), torch.as_tensor(function_origin).double()).numpy()


def frame_change_jacobian(xi: Tensor, xi_changed: Tensor, anchor_offset: Tensor) -> Tensor:
    """Jacobians (*B, 6, 6) of ``xi -> log(change_part_frame(exp(xi), a, f))``, in closed form.

    Args:
        xi: tangent vectors (*B, 6) = (v, w) of the poses between the reference part frames
            (any rotation angle).
        xi_changed: their images ``log(change_part_frame(exp(xi), a, f))`` (*B, 6), principal.
        anchor_offset: (3,) ``a``. The function offset enters through ``xi_changed`` only.
    """
    adjoint = translation_adjoint(-anchor_offset.to(xi))
    return se3_left_jacobian_inverse(xi_changed) @ adjoint @ se3_left_jacobian(xi)


def change_part_frame_tangent(xi: Tensor, anchor_offset: Tensor, function_offset: Tensor) -> Tensor:
    """:func:`change_part_frame` in tangent coordinates: ``log(change_part_frame(exp(xi), a, f))``
    (*B, 6), principal, computed without 4x4 matrices (the composed sampler's every step).

    Offsets (*B, 3) broadcast against ``xi``, so one call serves every constraint.
    """
    return se3_change_translation_frame(xi, -anchor_offset.to(xi), function_offset.to(xi))


def pull_back_covector(xi: Tensor, xi_changed: Tensor, anchor_offset: Tensor, covector: Tensor) -> Tensor:
    """``J^T g`` (*B, 6) for the map's Jacobian ``J`` at ``xi`` and covectors ``g`` (*B, 6).

    A score (or a noise prediction, a scaled score) computed in a constraint's own part frames
    becomes a score in the reference frames this way (the chain rule for gradients). The
    product is taken block by block, ``J^T = J_l(xi)^T Ad^T J_l(xi')^-T``, with the blocks
    applied to vectors by cross products, never forming the 6x6 matrices of
    :func:`frame_change_jacobian` or their 3x3 blocks (the same numbers; the tests compare
    them). ``xi`` broadcasts against ``xi_changed``, so one call serves every constraint.
    """
    w, w_changed = xi[..., 3:], xi_changed[..., 3:]
    theta = so3_angle(w)
    g_v, g_w = covector[..., :3], covector[..., 3:]
    if torch.equal(w_changed, w.expand_as(w_changed)):
        # No re-charting (the common case): J = [[I, M], [0, I]] with
        # M = -J^-1 (Q(v' - v, w) + [a]x J), Q being linear in v (module docstring).
        y = so3_left_jacobian_product(w, g_v, inverse=True, transpose=True, theta=theta)
        delta = torch.cat([xi_changed[..., :3] - xi[..., :3], w_changed], dim=-1)
        shifted = torch.linalg.cross(anchor_offset.to(y).expand_as(y), y, dim=-1)
        m_t_g = so3_left_jacobian_product(w, shifted, transpose=True, theta=theta) - se3_q_product(
            delta, y, transpose=True, theta=theta
        )
        return torch.cat([g_v, g_w + m_t_g], dim=-1)
    theta_changed = so3_angle(w_changed)
    # J_l(xi')^-T = [[J'^-T, 0], [-J'^-T Q'^T J'^-T, J'^-T]]
    y_v = so3_left_jacobian_product(w_changed, g_v, inverse=True, transpose=True, theta=theta_changed)
    y_w = g_w - se3_q_product(xi_changed, y_v, transpose=True, theta=theta_changed)
    y_w = so3_left_jacobian_product(w_changed, y_w, inverse=True, transpose=True, theta=theta_changed)
    # Ad(Trans(-a))^T = [[I, 0], [[a]x, I]]
    y_w = y_w + torch.linalg.cross(anchor_offset.to(y_v).expand_as(y_v), y_v, dim=-1)
    # J_l(xi)^T = [[J^T, 0], [Q^T, J^T]], J^T applied to y_v and y_w in one call
    out_v, out_w = so3_left_jacobian_product(
        w[..., None, :], torch.stack([y_v, y_w], -2), transpose=True, theta=theta[..., None]
    ).unbind(-2)
    return torch.cat([out_v, out_w + se3_q_product(xi, y_v, transpose=True, theta=theta)], dim=-1)
