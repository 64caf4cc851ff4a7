"""Simulate and score trajectories of a task (docs/formats.md, Task scores).

A scene with other objects beside F and A (``scene.extras``: obstacles) scores every
trajectory as its task does, then 0 (a failure) when F touches one of them anywhere along the
path; the particles of a pour do not see them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["score_on", "score_trajectories", "score_trajectory", "obstacle_summary", "as_trajectories"]


def as_trajectories(poses) -> np.ndarray:
    """Key poses as a stack of trajectories (K, N, 4, 4) float64: one trajectory (N, 4, 4)
    becomes a stack of one; anything else but (K, N, 4, 4) is refused."""
    from cpmlang.errors import CpmError

    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim == 3:
        poses = poses[None]
    if poses.ndim != 4 or poses.shape[1] < 2 or poses.shape[2:] != (4, 4):
        raise CpmError(f"expected key poses (K, N >= 2, 4, 4) or one trajectory (N, 4, 4), got shape {poses.shape}")
    return poses


def score_trajectory(scene, task, poses, max_travel: float | None = None):
    """Simulate one trajectory (key poses (N, 4, 4), world frame) of ``task`` (a name or a
    :class:`~cpmlang.tasks.Task`) in ``scene`` and score it, a
    :class:`~cpmlang.sim.trials.TrialResult` (``max_travel`` as in
    :class:`~cpmlang.sim.trials.TaskSimulator`)."""
    from cpmlang.sim.trials import TaskSimulator
    from cpmlang.tasks import get_task

    task = get_task(task)
    return score_on(TaskSimulator(scene, max_travel=max_travel), task, poses)


def score_trajectories(scene, task, poses, max_travel: float | None = None) -> list:
    """Score K trajectories (K, N, 4, 4) of ``task`` in one scene, building the object models
    once; every trajectory's poses are checked before the first is simulated."""
    from cpmlang.sim.trials import TaskSimulator
    from cpmlang.tasks import get_task

    task = get_task(task)
    simulator = TaskSimulator(scene, max_travel=max_travel)
    checked = [simulator.check_poses(p) for p in as_trajectories(poses)]
    return [score_on(simulator, task, p) for p in checked]


def score_on(simulator, task, poses):
    """One trajectory (N, 4, 4) of ``task`` (a :class:`~cpmlang.tasks.Task`) scored with a
    scene's :class:`~cpmlang.sim.trials.TaskSimulator`: the task's result, unless F touches
    another object of the scene (``scene.extras``) along the path; then score 0 and failure,
    ``contact_with`` naming the object's role and ``contact_fraction`` the last free fraction
    of the path (docs/formats.md, Task scores)."""
    result = task.score(simulator, poses)
    if not simulator.extras:
        return result
    contact = simulator.extra_contact(simulator.check_poses(poses))
    details = dict(result.details)
    if contact is None:
        details["contact_with"] = None
        return type(result)(result.score, result.success, details)
    role, fraction = contact
    details |= {"contact_with": role, "contact_fraction": round(float(fraction), 4), "task_score": result.score}
    return type(result)(0.0, False, details)


def obstacle_summary(details: dict) -> str:
    """`` F touches B at 43% of the path`` (or nothing) for a result's one-line summary."""
    role = details.get("contact_with")
    if not role:
        return ""
    return f"; F touches {role} at {100 * details['contact_fraction']:.0f}% of the path (task score {details['task_score']:.1f})"
