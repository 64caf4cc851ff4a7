"""SE(3) geometry and frames: the one implementation used by every layer."""

from cpmlang.geometry.se3 import (
    compose,
    from_matrix,
    interpolate,
    invert,
    se3_exp,
    se3_left_jacobian,
    se3_left_jacobian_blocks,
    se3_left_jacobian_inverse,
    se3_log,
    so3_exp,
    so3_left_jacobian,
    so3_left_jacobian_inverse,
    so3_log,
    to_matrix,
    translation,
    translation_adjoint,
)

__all__ = [
    "compose",
    "from_matrix",
    "interpolate",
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
]
