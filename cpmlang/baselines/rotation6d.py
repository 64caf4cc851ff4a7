"""The continuous "6D rotation + 3D translation" pose vector (Zhou et al. 2019) and its z-scoring.

A pose ``T = [R t]`` is the 9-vector ``[R e_1; R e_2; t]``; the map and its inverse by
Gram-Schmidt live in :mod:`cpmlang.geometry.rotation6d` (re-exported here). The ``cpm_6d``
ablation diffuses in this space and Transformer-BC regresses it.
"""

from __future__ import annotations

import torch
from torch import Tensor

from cpmlang.geometry.rotation6d import POSE_DIM, pose_to_vector, vector_to_pose

__all__ = ["POSE_DIM", "VectorNormalizer", "pose_to_vector", "vector_to_pose"]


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
