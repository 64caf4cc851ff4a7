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
* ``contact="path"`` (an option, measured in results/sampler.md) uses instead the mean of that
  fraction over the start pose, the end pose and the interpolated poses between them
  (:data:`PATH_FRACTIONS`).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from cpmlang.compose.sampler import ComposedSampler
from cpmlang.errors import CpmError
from cpmlang.geometry import keypose_path

RANKING_STEP = 10  # of 200: a small t, where the error measures the sample itself
COLLISION_WEIGHT = 10.0
CONTACT_DISTANCE = 0.004  # metres
PATH_FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)
CONTACTS = ("start", "path")


def _touching(tree: cKDTree, function_points: np.ndarray, pose: np.ndarray) -> float:
    """Fraction of F's points that, moved by ``pose`` (4, 4), lie within CONTACT_DISTANCE of the tree's."""
    moved = function_points @ pose[:3, :3].T + pose[:3, 3]
    distance, _ = tree.query(moved, k=1, distance_upper_bound=CONTACT_DISTANCE)
    return float(np.isfinite(distance).mean())


def start_collision(world_poses: np.ndarray, function_points: np.ndarray, anchor_points: np.ndarray) -> np.ndarray:
    """Fraction (K,) of F's points within CONTACT_DISTANCE of A's points at each start pose."""
    tree = cKDTree(anchor_points)
    return np.asarray([_touching(tree, function_points, pose[0]) for pose in world_poses])


def path_collision(world_poses: np.ndarray, function_points: np.ndarray, anchor_points: np.ndarray) -> np.ndarray:
    """Mean (K,) over the poses of :data:`PATH_FRACTIONS` along each sample's trajectory of the
    fraction of F's points within CONTACT_DISTANCE of A's points."""
    centre = function_points.astype(np.float64).mean(axis=0)
    tree = cKDTree(anchor_points)
    fractions = []
    for pose in world_poses:
        path = keypose_path(pose, np.asarray(PATH_FRACTIONS), center=centre)
        fractions.append(float(np.mean([_touching(tree, function_points, waypoint) for waypoint in path])))
    return np.asarray(fractions)


def rank_samples(
    sampler: ComposedSampler,
    world_poses: torch.Tensor,
    function_points: np.ndarray,
    anchor_points: np.ndarray,
    seed: int = 0,
    contact: str = "start",
) -> tuple[np.ndarray, np.ndarray]:
    """Order samples best first.

    Args:
        contact: ``"start"`` (the default) or ``"path"`` (see the module docstring).

    Returns:
        The permutation (K,) that sorts the samples best first, and each sample's rank score.
    """
    if contact not in CONTACTS:
        raise CpmError(f"unknown ranking contact '{contact}': expected one of {', '.join(CONTACTS)}")
    error = sampler.denoising_error(world_poses, RANKING_STEP, seed=seed).numpy()
    measure = start_collision if contact == "start" else path_collision
    collision = measure(world_poses.numpy(), function_points, anchor_points)
    score = error + COLLISION_WEIGHT * collision
    return np.argsort(score, kind="stable"), score
