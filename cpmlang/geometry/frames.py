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
translation shifts, and the one non-trivial block ``M = dv'/dw`` grows with the offsets. Its
determinant is exactly 1, so the change of variables adds no log-determinant term. (Past
``|w| = pi`` the principal log re-charts the rotation, ``w'`` is no longer ``w``, and the same
formula, still exact, includes that re-charting.)
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from cpmlang.geometry.se3 import (
    se3_left_jacobian,
    se3_left_jacobian_blocks,
    se3_left_jacobian_inverse,
    translation,
    translation_adjoint,
)

__all__ = [
    "change_part_frame",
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


def pull_back_covector(xi: Tensor, xi_changed: Tensor, anchor_offset: Tensor, covector: Tensor) -> Tensor:
    """``J^T g`` (*B, 6) for the map's Jacobian ``J`` at ``xi`` and covectors ``g`` (*B, 6).

    A score (or a noise prediction, a scaled score) computed in a constraint's own part frames
    becomes a score in the reference frames this way (the chain rule for gradients). The
    product is taken block by block, ``J^T = J_l(xi)^T Ad^T J_l(xi')^-T``, without forming the
    6x6 matrices of :func:`frame_change_jacobian` (the same numbers; the tests compare them).
    ``xi`` broadcasts against ``xi_changed``, so one call serves every constraint.
    """
    j, q = se3_left_jacobian_blocks(xi)
    j_inv, q_changed = se3_left_jacobian_blocks(xi_changed, inverse=True)

    def t_apply(matrix: Tensor, vector: Tensor) -> Tensor:  # matrix^T @ vector, batched
        return (vector[..., None, :] @ matrix).squeeze(-2)

    g_v, g_w = covector[..., :3], covector[..., 3:]
    y_v = t_apply(j_inv, g_v)
    y_w = t_apply(j_inv, g_w - t_apply(q_changed, y_v))
    # Ad(Trans(-a))^T = [[I, 0], [[a]x, I]]
    y_w = y_w + torch.linalg.cross(anchor_offset.to(y_v).expand_as(y_v), y_v, dim=-1)
    return torch.cat([t_apply(j, y_v), t_apply(q, y_v) + t_apply(j, y_w)], dim=-1)
