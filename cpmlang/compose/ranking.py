"""Ranking the K sampled trajectories, best first.

Criterion (lower is better), computed from the scene's point clouds only, so it works on any
scene (no meshes, no simulator):

    rank_score = denoising_error + COLLISION_WEIGHT * start_collision

* ``denoising_error``: the weighted sum over constraints of each primitive's denoising error at
  a small diffusion step (:meth:`ComposedSampler.denoising_error`): each primitive re-noises
  the sample in its own part frames and predicts that noise; a sample every primitive finds
  likely has a low error.
* ``start_collision``: the fraction of F's observed points that, moved to the start pose, lie
  within ``CONTACT_DISTANCE`` of A's observed points. Both tasks score 0 when the objects
  interpenetrate at the start, and a start pose that touches A is a likely interpenetration.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from cpmlang.compose.sampler import ComposedSampler

RANKING_STEP = 10  # of 200: a small t, where the error measures the sample itself
COLLISION_WEIGHT = 10.0
CONTACT_DISTANCE = 0.004  # metres


def start_collision(world_poses: np.ndarray, function_points: np.ndarray, anchor_points: np.ndarray) -> np.ndarray:
    """Fraction (K,) of F's points within CONTACT_DISTANCE of A's points at each start pose."""
    tree = cKDTree(anchor_points)
    fractions = []
    for pose in world_poses:
        moved = function_points @ pose[0, :3, :3].T + pose[0, :3, 3]
        distance, _ = tree.query(moved, k=1, distance_upper_bound=CONTACT_DISTANCE)
        fractions.append(float(np.isfinite(distance).mean()))
    return np.asarray(fractions)


def rank_samples(
    sampler: ComposedSampler,
    world_poses: torch.Tensor,
    function_points: np.ndarray,
    anchor_points: np.ndarray,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Order samples best first.

    Returns:
        The permutation (K,) that sorts the samples best first, and each sample's rank score.
    """
    error = sampler.denoising_error(world_poses, RANKING_STEP, seed=seed).numpy()
    collision = start_collision(world_poses.numpy(), function_points, anchor_points)
    score = error + COLLISION_WEIGHT * collision
    return np.argsort(score, kind="stable"), score
