"""The tangent-space normaliser: the coordinates the diffusion model actually works in.

A primitive's target is its key poses (start, end; or N of them for a model of more key poses)
as 4x4 matrices, each mapping the function part's frame to the anchor part's frame. The DDPM
runs on

    z = (se3_log(T) - mean) / std,        z of shape (*B, N, 6), one row per pose,

with ``mean`` and ``std`` taken per dimension over the (N, 6) pose tokens of the training
split. Why this choice:

* The diffusion prior is N(0, I) and the schedule's signal-to-noise ratio is the same for every
  dimension. Raw tangent vectors mix metres (translations of a few centimetres) with radians
  (tilts of up to ~2); z-scoring each of the 12 dimensions gives each one the prior's scale, so
  no dimension is drowned by noise at early steps or left under-noised at late ones.
* Per token (start and end separately) rather than shared: the two key poses of a skill have
  different distributions (e.g. pouring starts upright and ends tilted).
* ``std`` is floored (default 5 mm on the translational part ``v``, 0.02 rad ~ 1.1 degrees on
  the rotation vector ``omega``): a dimension that hardly varies in the data (no yaw in a
  demonstration set, say) would otherwise be divided by ~0 and turn the sampler's unit-scale
  noise into metres or radians of error. The floors lie below the tasks' tolerances, so a
  floored dimension is still resolved finely enough.
* Statistics come from the training split only and are stored with the weights, so a model
  always denormalises with the statistics it was trained with.

The rotation part is the rotation vector with angle in [0, pi]; poses rotated by nearly pi lie
near the log map's cut and would be split between two far-apart tangent vectors. The skills'
key poses (tilts, placements) stay well inside that range.

All methods work in the input's dtype and device (float32 or float64) and are differentiable:
the composed sampler differentiates through :meth:`TangentNormalizer.denormalize` and
:meth:`TangentNormalizer.to_poses`.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from cpmlang.errors import CpmError
from cpmlang.geometry.se3 import se3_exp, se3_log

__all__ = ["TangentNormalizer", "DEFAULT_MIN_STD"]

# (v_x, v_y, v_z) in metres, (omega_x, omega_y, omega_z) in radians.
DEFAULT_MIN_STD = (0.005, 0.005, 0.005, 0.02, 0.02, 0.02)


class TangentNormalizer:
    """Per-dimension affine map between tangent 6-vectors and the model's z coordinates.

    Attributes:
        mean: float64 tensor (N, 6), N the number of poses (2).
        std: float64 tensor (N, 6), already floored, strictly positive.
        min_std: the floors (6,) that were applied, for the record.
    """

    def __init__(self, mean: Tensor, std: Tensor, min_std: tuple[float, ...] = DEFAULT_MIN_STD) -> None:
        mean = torch.as_tensor(mean, dtype=torch.float64).detach().clone()
        std = torch.as_tensor(std, dtype=torch.float64).detach().clone()
        if mean.ndim != 2 or mean.shape[-1] != 6 or std.shape != mean.shape:
            raise CpmError(f"normaliser: mean and std must both have shape (N, 6), got {tuple(mean.shape)}, {tuple(std.shape)}")
        if not (torch.isfinite(mean).all() and torch.isfinite(std).all() and (std > 0).all()):
            raise CpmError("normaliser: statistics must be finite with std > 0")
        self.mean = mean
        self.std = std
        self.min_std = tuple(float(x) for x in min_std)

    @property
    def num_poses(self) -> int:
        return self.mean.shape[0]

    @classmethod
    def identity(cls, num_poses: int = 2) -> TangentNormalizer:
        """mean 0, std 1 (for tests and untrained models)."""
        return cls(torch.zeros(num_poses, 6), torch.ones(num_poses, 6), min_std=(0.0,) * 6)

    @classmethod
    def from_tangents(cls, xi: Tensor | np.ndarray, min_std: tuple[float, ...] = DEFAULT_MIN_STD) -> TangentNormalizer:
        """Statistics of tangent vectors ``xi`` (M, N, 6) over the M examples."""
        xi = torch.as_tensor(np.asarray(xi) if isinstance(xi, np.ndarray) else xi, dtype=torch.float64)
        if xi.ndim != 3 or xi.shape[-1] != 6 or xi.shape[0] < 1:
            raise CpmError(f"normaliser: need tangents of shape (M >= 1, N, 6), got {tuple(xi.shape)}")
        if not torch.isfinite(xi).all():
            raise CpmError("normaliser: the training poses contain non-finite values")
        mean = xi.mean(0)
        std = xi.std(0, unbiased=False) if xi.shape[0] > 1 else torch.zeros_like(mean)
        floor = torch.as_tensor(min_std, dtype=torch.float64)
        return cls(mean, torch.maximum(std, floor), min_std=tuple(floor.tolist()))

    @classmethod
    def from_poses(cls, poses: Tensor | np.ndarray, min_std: tuple[float, ...] = DEFAULT_MIN_STD) -> TangentNormalizer:
        """Statistics of the tangent vectors of poses (M, N, 4, 4) (rigid transforms)."""
        poses = torch.as_tensor(np.asarray(poses) if isinstance(poses, np.ndarray) else poses, dtype=torch.float64)
        if poses.ndim != 4 or poses.shape[-2:] != (4, 4):
            raise CpmError(f"normaliser: need poses of shape (M, N, 4, 4), got {tuple(poses.shape)}")
        return cls.from_tangents(se3_log(poses), min_std)

    # -- the maps ------------------------------------------------------------------------------

    def _stats(self, like: Tensor) -> tuple[Tensor, Tensor]:
        if like.shape[-2:] != self.mean.shape:
            raise ValueError(f"expected (*B, {self.num_poses}, 6), got {tuple(like.shape)}")
        return self.mean.to(like.device, like.dtype), self.std.to(like.device, like.dtype)

    def normalize(self, xi: Tensor) -> Tensor:
        """z (*B, N, 6) from tangent vectors xi (*B, N, 6)."""
        mean, std = self._stats(xi)
        return (xi - mean) / std

    def denormalize(self, z: Tensor) -> Tensor:
        """Tangent vectors xi (*B, N, 6) from z (*B, N, 6)."""
        mean, std = self._stats(z)
        return z * std + mean

    def to_poses(self, z: Tensor) -> Tensor:
        """Poses (*B, N, 4, 4) from z (*B, N, 6): ``se3_exp(denormalize(z))``."""
        return se3_exp(self.denormalize(z))

    def from_pose_matrices(self, poses: Tensor) -> Tensor:
        """z (*B, N, 6) from poses (*B, N, 4, 4): ``normalize(se3_log(poses))``."""
        return self.normalize(se3_log(poses))

    # -- storage -------------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Tensor]:
        """Tensors stored beside the weights (``normalizer.mean``, ``normalizer.std``)."""
        return {"mean": self.mean.clone(), "std": self.std.clone()}

    def info(self) -> dict:
        """What ``config.json`` records about the normaliser (the statistics live in the weights)."""
        return {
            "kind": "tangent_zscore",
            "space": "se3_log (v, omega) per pose, standardised per dimension over the training split",
            "num_poses": self.num_poses,
            "min_std": list(self.min_std),
        }

    def __repr__(self) -> str:
        return f"TangentNormalizer(num_poses={self.num_poses}, min_std={self.min_std})"
