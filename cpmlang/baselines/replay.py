"""Replay: a reference without learning, to show how much a task's scorer forgives.

It "trains" by storing the object-frame key poses (F's object frame -> A's, docs/formats.md, Conventions)
of the split's training demonstrations, and for a test scene replays K of them drawn at random,
mapped into that scene's object frames. It never looks at the point clouds, so what it scores
is what the task gives away to the data's average placement: wide anchors, a pose relative to
A's centroid that fits most A's. It is not in the paper; the report prints it as a reference row.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from cpmlang.baselines.base import PoseModel
from cpmlang.baselines.data import object_frame_poses, object_frame_to_world, split_demonstrations
from cpmlang.errors import CpmError
from cpmlang.files import atomic_write_bytes

POSES_FILE = "poses.npy"


class Replay(PoseModel):
    """Random training demonstrations' object-frame poses, replayed (no learning)."""

    name = "replay"
    display_name = "Replay (no learning, reference)"

    def train(self, data_dir, split, task, config, run_dir, *, max_steps=None, max_time=None) -> Path:
        artifacts = Path(run_dir) / "artifacts"
        demos = split_demonstrations(data_dir, task, split)["train"]
        poses = []
        for demo in demos:
            scene = demo.to_scene()
            poses.append(object_frame_poses(demo.poses, scene.anchor.centroid, scene.function.centroid))
        buffer = io.BytesIO()
        np.save(buffer, np.stack(poses).astype(np.float64), allow_pickle=False)
        atomic_write_bytes(artifacts / POSES_FILE, buffer.getvalue())
        self.write_info(artifacts, task, split, config, training={"demonstrations": len(demos)})
        self.load(artifacts)
        return artifacts

    def load(self, artifacts) -> Replay:
        self.read_info(artifacts)
        path = Path(artifacts) / POSES_FILE
        if not path.is_file():
            raise CpmError(f"{path}: missing; train the {self.name} method first")
        self.poses = np.load(path, allow_pickle=False)
        return self

    def sample(self, scene, num_samples: int, seed: int) -> np.ndarray:
        chosen = np.random.default_rng(seed).choice(len(self.poses), num_samples, replace=len(self.poses) < num_samples)
        return object_frame_to_world(self.poses[chosen], scene.anchor.centroid, scene.function.centroid)
