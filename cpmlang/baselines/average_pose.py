"""Average pose: the mean training pose in the object frames, a reference without learning.

It "trains" by averaging the object-frame key poses (F's object frame -> A's, docs/formats.md,
Conventions) of the split's training demonstrations, start and end separately: the mean
translation and the chordal mean rotation (the rotation nearest the mean of the rotation
matrices). For every test scene it returns that one trajectory, mapped into the scene's object
frames, K times. A world in which it scores well forgives an average pose; the benchmark's
gates (:mod:`cpmlang.bench.gates`) require it to score at most 30 on the novel-category pour
splits. It is not in the paper.
"""

from __future__ import annotations

import numpy as np

from cpmlang.baselines.data import object_frame_to_world
from cpmlang.baselines.replay import Replay
from cpmlang.errors import CpmError


def mean_pose(poses: np.ndarray) -> np.ndarray:
    """The mean (4, 4) of rigid poses (n, 4, 4): mean translation, chordal mean rotation."""
    poses = np.asarray(poses, np.float64)
    if not len(poses):
        raise CpmError("the mean of no poses is undefined: the split has no training demonstrations")
    u, _, vt = np.linalg.svd(poses[:, :3, :3].mean(axis=0))
    rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    mean = np.eye(4)
    mean[:3, :3], mean[:3, 3] = rotation, poses[:, :3, 3].mean(axis=0)
    return mean


class AveragePose(Replay):
    """The training demonstrations' mean object-frame trajectory, for every scene. It trains as
    :class:`~cpmlang.baselines.replay.Replay` does (storing the poses) and averages on load."""

    name = "average_pose"
    display_name = "Average pose (no learning, reference)"

    def load(self, artifacts) -> AveragePose:
        super().load(artifacts)
        self.pose = np.stack([mean_pose(self.poses[:, 0]), mean_pose(self.poses[:, 1])])
        return self

    def sample(self, scene, num_samples: int, seed: int) -> np.ndarray:
        poses = np.repeat(self.pose[None], num_samples, axis=0)
        return object_frame_to_world(poses, scene.anchor.centroid, scene.function.centroid)
