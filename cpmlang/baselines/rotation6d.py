"""The continuous "6D rotation + 3D translation" pose vector (Zhou et al. 2019) and its z-scoring.

A pose ``T = [R t]`` is the 9-vector ``[R e_1; R e_2; t]`` (the first two columns of R, then
t); :func:`vector_to_pose` maps any 9-vector back to a rigid pose by Gram-Schmidt. The
``cpm_6d`` ablation diffuses in this space and Transformer-BC regresses it.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["POSE_DIM", "VectorNormalizer", "pose_to_vector", "vector_to_pose"]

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
    rotation = torch.stack([b1, b2, b3], dim=-1)
    top = torch.cat([rotation, t[..., None]], dim=-1)
    bottom = torch.zeros(*top.shape[:-2], 1, 4, dtype=top.dtype, device=top.device)
    bottom[..., 0, 3] = 1
    return torch.cat([top, bottom], dim=-2)


class VectorNormalizer:
    """Per-dimension z-scoring of (*B, N, D) pose vectors, statistics from the training split.

    The std is floored (``min_std``) so a dimension that hardly varies (a rotation column that is
    nearly constant) does not amplify noise; a floor of 1e-2 lies below the tasks' tolerances
    for both rotation-matrix entries and metres.
    """

    def __init__(self, mean: Tensor, std: Tensor) -> None:
        self.mean = torch.as_tensor(mean, dtype=torch.float64).clone()
        self.std = torch.as_tensor(std, dtype=torch.float64).clone()

    @classmethod
    def from_vectors(cls, vectors: Tensor, min_std: float = 1e-2) -> VectorNormalizer:
        vectors = torch.as_tensor(vectors, dtype=torch.float64)
        std = vectors.std(0, unbiased=False) if len(vectors) > 1 else torch.zeros(vectors.shape[1:], dtype=torch.float64)
        return cls(vectors.mean(0), std.clamp_min(min_std))

    def normalize(self, x: Tensor) -> Tensor:
        return (x - self.mean.to(x)) / self.std.to(x)

    def denormalize(self, z: Tensor) -> Tensor:
        return z * self.std.to(z) + self.mean.to(z)

    def to_dict(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, data: dict) -> VectorNormalizer:
        return cls(torch.tensor(data["mean"]), torch.tensor(data["std"]))
