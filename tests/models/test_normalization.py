"""The tangent-space normaliser."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cpmlang.errors import CpmError
from cpmlang.geometry.se3 import se3_exp
from cpmlang.models.normalization import DEFAULT_MIN_STD, TangentNormalizer


def random_poses(M: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    xi = torch.randn(M, 2, 6, generator=g, dtype=torch.float64)
    xi[..., :3] *= 0.05  # a few centimetres
    xi[..., 3:] *= 0.6  # tilts well inside pi
    return se3_exp(xi)


def test_statistics_and_round_trip():
    poses = random_poses(200)
    norm = TangentNormalizer.from_poses(poses)
    assert norm.mean.shape == norm.std.shape == (2, 6)
    z = norm.from_pose_matrices(poses)
    assert torch.allclose(z.mean(0), torch.zeros(2, 6, dtype=torch.float64), atol=1e-9)
    assert torch.allclose(z.std(0, unbiased=False), torch.ones(2, 6, dtype=torch.float64), atol=1e-9)
    assert torch.allclose(norm.to_poses(z), poses, atol=1e-9)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes_are_kept(dtype):
    norm = TangentNormalizer.from_poses(random_poses(50))
    xi = torch.randn(3, 5, 2, 6, dtype=dtype)
    z = norm.normalize(xi)
    assert z.dtype == dtype and z.shape == xi.shape
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    assert torch.allclose(norm.denormalize(z), xi, atol=tol)


def test_near_constant_dimension_is_floored():
    poses = random_poses(30).numpy()
    poses[:, :, :3, :3] = np.eye(3)  # never rotated: omega is exactly 0
    poses[:, 0, 2, 3] = 0.1  # start height always 10 cm
    norm = TangentNormalizer.from_poses(poses)
    assert torch.allclose(norm.std[:, 3:], torch.full((2, 3), DEFAULT_MIN_STD[3], dtype=torch.float64))
    assert norm.std[0, 2] == DEFAULT_MIN_STD[2]
    assert torch.isfinite(norm.from_pose_matrices(torch.from_numpy(poses))).all()


def test_gradients_through_denormalize_and_to_poses():
    norm = TangentNormalizer.from_poses(random_poses(40))
    z = torch.randn(3, 2, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda z: norm.to_poses(z), (z,))
    assert torch.autograd.gradcheck(lambda z: norm.denormalize(z), (z,))


def test_single_example_and_errors():
    norm = TangentNormalizer.from_poses(random_poses(1))
    assert torch.allclose(norm.std, torch.tensor(DEFAULT_MIN_STD, dtype=torch.float64).expand(2, 6))
    with pytest.raises(CpmError, match=r"\(M, N, 4, 4\)"):
        TangentNormalizer.from_poses(torch.zeros(3, 4, 4))
    with pytest.raises(CpmError, match="std > 0"):
        TangentNormalizer(torch.zeros(2, 6), torch.zeros(2, 6))
    with pytest.raises(ValueError):
        norm.normalize(torch.zeros(4, 3, 6))


def test_state_and_identity():
    norm = TangentNormalizer.from_poses(random_poses(20))
    state = norm.state_dict()
    again = TangentNormalizer(state["mean"], state["std"], norm.min_std)
    assert torch.equal(again.mean, norm.mean) and torch.equal(again.std, norm.std)
    assert norm.info()["min_std"] == list(DEFAULT_MIN_STD)
    x = torch.randn(2, 6)
    assert torch.equal(TangentNormalizer.identity().normalize(x), x)
