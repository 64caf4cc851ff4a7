"""Simulate and score trajectories of a task (docs/formats.md, Task scores)."""

from __future__ import annotations

import numpy as np

__all__ = ["score_trajectories", "score_trajectory"]


def score_trajectory(scene, task, poses, max_travel: float | None = None):
    """Simulate one trajectory (key poses (2, 4, 4), world frame) of ``task`` (a name or a
    :class:`~cpmlang.tasks.Task`) in ``scene`` and score it, a
    :class:`~cpmlang.sim.trials.TrialResult` (``max_travel`` as in
    :class:`~cpmlang.sim.trials.TaskSimulator`)."""
    from cpmlang.sim.trials import TaskSimulator
    from cpmlang.tasks import get_task

    task = get_task(task)
    return task.score(TaskSimulator(scene, max_travel=max_travel), poses)


def score_trajectories(scene, task, poses, max_travel: float | None = None) -> list:
    """Score K trajectories (K, 2, 4, 4) of ``task`` in one scene, building the object models
    once; every trajectory's poses are checked before the first is simulated."""
    from cpmlang.sim.trials import TaskSimulator
    from cpmlang.tasks import get_task

    task = get_task(task)
    simulator = TaskSimulator(scene, max_travel=max_travel)
    checked = [simulator.check_poses(p) for p in np.asarray(poses, dtype=np.float64).reshape(-1, 2, 4, 4)]
    return [task.score(simulator, p) for p in checked]
