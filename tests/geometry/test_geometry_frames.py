"""Part and object frames (numpy wrappers) and the 6D rotation vector."""

from __future__ import annotations

import numpy as np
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
