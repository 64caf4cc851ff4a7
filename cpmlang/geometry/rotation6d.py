"""The continuous "6D rotation + 3D translation" pose vector (Zhou et al. 2019).

A pose ``T = [R t]`` is the 9-vector ``[R e_1; R e_2; t]`` (the first two columns of R, then
t); :func:`vector_to_pose` maps any 9-vector back to a rigid pose by Gram-Schmidt.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cpmlang.geometry.se3 import to_matrix

__all__ = ["POSE_DIM", "pose_to_vector", "vector_to_pose"]

POSE_DIM = 9


def pose_to_vector(poses: Tensor) -> Tensor:
    """(*B, 4, 4) rigid poses -> (*B, 9) vectors ``[R[:, 0]; R[:, 1]; t]``."""
    return torch.cat([poses[..., :3, 0], poses[..., :3, 1], poses[..., :3, 3]], dim=-1)


def vector_to_pose(vectors: Tensor, eps: float = 1e-8) -> Tensor:
    """(*B, 9) vectors -> (*B, 4, 4) rigid poses (Gram-Schmidt on the two rotation columns)."""
    a1, a2, t = vectors[..., 0:3], vectors[..., 3:6], vectors[..., 6:9]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(eps)
    a2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2 / a2.norm(dim=-1, keepdim=True).clamp_min(eps)
    b3 = torch.cross(b1, b2, dim=-1)
    return to_matrix(torch.stack([b1, b2, b3], dim=-1), t)
