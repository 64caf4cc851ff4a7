"""Part and object frames (numpy wrappers, the pull-back's shortcut) and the 6D rotation vector."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cpmlang.geometry import se3_exp
from cpmlang.geometry.frames import frame_poses, frame_poses_to_world, world_to_part
from cpmlang.geometry.rotation6d import pose_to_vector, vector_to_pose


def test_frame_poses_round_trip_and_match_the_torch_map():
    generator = torch.Generator().manual_seed(0)
    world = se3_exp(torch.randn(2, 6, generator=generator, dtype=torch.float64)).numpy()
    a, f = np.array([0.1, 0.2, 0.3]), np.array([-0.3, 0.0, 0.5])
    local = frame_poses(world, a, f)
    assert local.dtype == np.float64 and local.shape == (2, 4, 4)
    np.testing.assert_array_equal(local, world_to_part(torch.from_numpy(world), torch.from_numpy(a), torch.from_numpy(f)).numpy())
    np.testing.assert_allclose(frame_poses_to_world(local, a, f), world, atol=1e-12)
    np.testing.assert_allclose(frame_poses_to_world(torch.from_numpy(local), a, f), world, atol=1e-12)
    np.testing.assert_array_equal(local[:, :3, :3], world[:, :3, :3])  # the frames keep the world's orientation


def test_rotation6d_round_trip():
    generator = torch.Generator().manual_seed(1)
    poses = se3_exp(torch.randn(5, 6, generator=generator, dtype=torch.float64))
    np.testing.assert_allclose(vector_to_pose(pose_to_vector(poses)).numpy(), poses.numpy(), atol=1e-12)


@pytest.mark.parametrize("angle", [0.05, 1.0, 2.5])
def test_pull_back_shortcut_equals_the_general_blocks(angle):
    """Below pi the pull-back takes the unit-triangular shortcut (the rotation passes through);
    it equals the transposed 6x6 Jacobian, and the general block product gives the same."""
    from cpmlang.geometry.frames import change_part_frame_tangent, frame_change_jacobian, pull_back_covector

    generator = torch.Generator().manual_seed(int(angle * 100))
    xi = torch.randn(6, 2, 6, generator=generator, dtype=torch.float64)
    xi[..., 3:] *= angle / xi[..., 3:].norm(dim=-1, keepdim=True)
    a = 0.2 * torch.randn(3, 1, 1, 3, generator=generator, dtype=torch.float64)
    f = 0.2 * torch.randn(3, 1, 1, 3, generator=generator, dtype=torch.float64)
    g = torch.randn(3, 6, 2, 6, generator=generator, dtype=torch.float64)
    changed = change_part_frame_tangent(xi, a, f)
    expected = (frame_change_jacobian(xi, changed, a).transpose(-1, -2) @ g[..., None]).squeeze(-1)
    shortcut = pull_back_covector(xi, changed, a, g)
    # a rotation part that differs by round-off takes the general product
    nudged = torch.cat([changed[..., :3], changed[..., 3:] * (1 + 1e-13)], dim=-1)
    general = pull_back_covector(xi, nudged, a, g)
    torch.testing.assert_close(shortcut, expected, atol=1e-12, rtol=0)
    torch.testing.assert_close(general, expected, atol=1e-12, rtol=0)
