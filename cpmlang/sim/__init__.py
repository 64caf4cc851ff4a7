"""Simulation: procedural scenes, task physics and scores, pictures (docs/formats.md, Scene file and Task scores).

* :func:`make_scene` renders two generated objects on a table into a :class:`~cpmlang.scene.Scene`.
* :func:`score_trajectory` simulates a trajectory of F in PyBullet and scores it
  (:class:`TrialResult`); :class:`TaskSimulator` scores many in one scene.
* :mod:`cpmlang.sim.reference_poses` computes good pours and placements by hand.
* :func:`draw_scene` and :func:`draw_trajectory` save pictures.

PyBullet is imported on first use (:mod:`cpmlang.sim.bullet`), never at import time.
"""

from cpmlang.sim.pictures import draw_scene, draw_trajectory
from cpmlang.sim.scenes import make_scene
from cpmlang.sim.scores import TASKS, TaskSimulator, TrialResult, score_trajectories, score_trajectory

__all__ = [
    "TASKS",
    "TaskSimulator",
    "TrialResult",
    "draw_scene",
    "draw_trajectory",
    "make_scene",
    "score_trajectories",
    "score_trajectory",
]
