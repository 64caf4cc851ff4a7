"""Part frames and the map between a skill's constraints (the paper's ``f_to_part``).

Every frame here has the world's orientation (paper, section 3.2) and is fixed by a centroid:
the object frame of X at the centroid of X's observed points, the part frame of P at the
centroid of P's points. A world-frame pose ``T_W`` (DESIGN section 1: it moves F's observed
points, ``x_target = T_W x_scene``) and the pose between the part frames of a constraint
``(P_A, P_F)`` are related by

    T_W = Trans(c_PA) @ T_part @ Trans(-c_PF)

so between the part frames of two constraints i and j

    T_j = Trans(-(c_PA_j - c_PA_i)) @ T_i @ Trans(c_PF_j - c_PF_i).

That is ``(T_{A,P_A})^-1 T_AF T_{F,P_F}`` of the paper with the offsets taken relative to the
reference constraint instead of the object centroids; the object frame is the special case of a
"part" that is the whole object.
"""

from __future__ import annotations

from torch import Tensor

from cpmlang.geometry import translation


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
