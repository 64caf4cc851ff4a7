"""Part frames and the map between a skill's constraints: re-exported from
:mod:`cpmlang.geometry.frames`, where they live (and are explained)."""

from cpmlang.geometry.frames import (
    change_part_frame,
    change_part_frame_tangent,
    frame_change_jacobian,
    part_to_world,
    pull_back_covector,
    world_to_part,
)

__all__ = [
    "change_part_frame",
    "change_part_frame_tangent",
    "frame_change_jacobian",
    "part_to_world",
    "pull_back_covector",
    "world_to_part",
]
