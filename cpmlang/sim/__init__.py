"""Simulation: procedural scenes, trials of F in PyBullet, pictures (docs/formats.md, Scene file and Task scores).

* :func:`make_scene` renders two generated objects on a table into a :class:`~cpmlang.scene.Scene`.
* :class:`TaskSimulator` runs trials of F in one scene (:mod:`cpmlang.sim.trials`), the
  machinery of every task's score (:func:`cpmlang.tasks.score_trajectory`).
* :mod:`cpmlang.sim.reference_poses` computes good pours and placements by hand.
* :func:`draw_scene` and :func:`draw_trajectory` save pictures.

PyBullet is imported on first use (:mod:`cpmlang.sim.bullet`), never at import time.
"""

from cpmlang.sim.pictures import draw_scene, draw_trajectory
from cpmlang.sim.scenes import make_scene
from cpmlang.sim.trials import TaskSimulator, TrialResult

__all__ = [
    "TaskSimulator",
    "TrialResult",
    "draw_scene",
    "draw_trajectory",
    "make_scene",
]
