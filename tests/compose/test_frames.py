"""Part-frame maps: round trips and agreement with the paper's f_to_part."""

import torch

from cpmlang.compose.frames import change_part_frame, part_to_world, world_to_part
from cpmlang.geometry import invert, se3_exp, translation


def _random_poses(n, seed=0):
    generator = torch.Generator().manual_seed(seed)
    return se3_exp(torch.randn(n, 6, generator=generator, dtype=torch.float64))


def test_world_part_round_trip():
    poses = _random_poses(16)
    anchor, function = torch.randn(3, dtype=torch.float64), torch.randn(3, dtype=torch.float64)
    back = part_to_world(world_to_part(poses, anchor, function), anchor, function)
    assert torch.allclose(back, poses, atol=1e-12)


def test_part_pose_moves_part_points_like_world_pose():
    """A world pose moves F's part points exactly as the part pose moves them between part frames."""
    poses = _random_poses(8, seed=1)
    anchor_centroid, function_centroid = torch.randn(3, dtype=torch.float64), torch.randn(3, dtype=torch.float64)
    points = function_centroid + 0.05 * torch.randn(100, 3, dtype=torch.float64)
    part = world_to_part(poses, anchor_centroid, function_centroid)
    for world, local in zip(poses, part):
        moved_world = points @ world[:3, :3].T + world[:3, 3]
        local_points = points - function_centroid
        moved_local = local_points @ local[:3, :3].T + local[:3, 3] + anchor_centroid
        assert torch.allclose(moved_world, moved_local, atol=1e-12)


def test_matches_paper_f_to_part():
    """(T_{A,PA})^-1 T_AF T_{F,PF} with object-centroid offsets, as in the paper's section 3.3."""
    T_AF = _random_poses(4, seed=2)
    c_A, c_F, c_PA, c_PF = (torch.randn(3, dtype=torch.float64) for _ in range(4))
    paper = invert(translation(c_PA - c_A)) @ T_AF @ translation(c_PF - c_F)
    ours = change_part_frame(T_AF, c_PA - c_A, c_PF - c_F)
    assert torch.allclose(paper, ours, atol=1e-12)


def test_change_between_constraints_composes():
    poses = _random_poses(4, seed=3)
    a1, f1, a2, f2 = (torch.randn(3, dtype=torch.float64) for _ in range(4))
    direct = change_part_frame(poses, a1 + a2, f1 + f2)
    stepwise = change_part_frame(change_part_frame(poses, a1, f1), a2, f2)
    assert torch.allclose(direct, stepwise, atol=1e-12)
