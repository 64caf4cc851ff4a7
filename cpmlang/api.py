"""The Python API: what ``cpmlang run``, ``scene make`` and ``eval`` do, as three functions.

::

    import cpmlang

    scene = cpmlang.make_scene("mug", "bowl", seed=0)          # or cpmlang.load_scene("scene.npz")
    result = cpmlang.run("pour", scene, samples=5)              # a shipped skill's name, or a .cpm path
    trials = cpmlang.evaluate(scene, result)                    # simulated in PyBullet, one per sample
    print([t.score for t in trials], result.poses.shape)        # (5, 2, 4, 4): start and end pose of F

Each is re-exported at the package top (``cpmlang.run``...), imported only when first used, so
``import cpmlang`` stays light.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.models.sampling import DEFAULT_SAMPLER

__all__ = ["run", "evaluate", "resolve_skill"]


def resolve_skill(skill) -> object:
    """A compiled skill (:class:`~cpmlang.lang.graph.CompositionGraph`) from a graph, a ``.cpm``
    path, or the name of a shipped skill (``"pour"``, ``"safe_place"``).

    Raises:
        CpmError: a name that is neither a file nor a shipped skill (listing the shipped ones),
            or a skill file with errors.
    """
    from cpmlang.lang import load_skill
    from cpmlang.lang.graph import CompositionGraph
    from cpmlang.paths import skills_dir

    if isinstance(skill, CompositionGraph):
        return skill
    path = Path(os.fspath(skill))
    if path.suffix != ".cpm" and not path.exists():
        shipped = skills_dir() / f"{path.name}.cpm"
        if not shipped.is_file():
            known = ", ".join(sorted(p.stem for p in skills_dir().glob("*.cpm")))
            raise CpmError(f"{skill}: no such skill file, and no shipped skill of that name (shipped: {known})")
        path = shipped
    return load_skill(path)


def run(skill, scene, *, samples: int = 5, seed: int = 0, sampler: str = DEFAULT_SAMPLER, steps: int | None = None):
    """Sample ``samples`` trajectories of ``skill`` in ``scene`` by composing its primitives, best first.

    Args:
        skill: a ``.cpm`` path, a shipped skill's name, or a compiled graph.
        scene: a :class:`~cpmlang.scene.Scene` or the path of a scene file (with part masks).
        samples: K, at least 1.
        seed: seeds the noise; the same seed gives the same samples.
        sampler: a name of :data:`cpmlang.models.sampling.SAMPLERS`; ``steps`` replaces its steps.

    Returns:
        :class:`~cpmlang.compose.pipeline.RunResult`: ``poses`` (K, N, 4, 4) world-frame key
        poses of F, start to end (N = 2 unless the skill says ``keyposes N``; docs/formats.md, Conventions), ``waypoints(k, scene)``, the used and
        dropped constraints, the sampler's settings and the sampling time.
    """
    from cpmlang.compose.pipeline import run_skill

    if not isinstance(samples, int) or samples < 1:
        raise CpmError(f"samples must be a whole number of at least 1, got {samples!r}")
    return run_skill(resolve_skill(skill), _scene(scene), num_samples=samples, seed=seed, sampler=sampler, steps=steps)


def evaluate(scene, trajectories, task: str | None = None) -> list:
    """Simulate each trajectory in PyBullet and score it (docs/formats.md, Task scores).

    Args:
        scene: a Scene or a scene file's path; it needs the objects' meshes (procedural scenes
            have them).
        trajectories: a :func:`run` result, a loaded trajectory file
            (:func:`cpmlang.trajectory.load_trajectory`), or key poses (K, N, 4, 4) or (N, 4, 4).
        task: a task's name (``"pour"``, ``"safe_place"``: :func:`cpmlang.tasks.task_names`);
            default: the task whose skill made the trajectories, else the task the scene's
            categories take part in (:func:`cpmlang.tasks.task_of`).

    Returns:
        One :class:`~cpmlang.sim.trials.TrialResult` (score 0-100, success, details) per trajectory.
    """
    from cpmlang.sim.trials import TaskSimulator
    from cpmlang.tasks import get_task, task_of
    from cpmlang.tasks.scoring import as_trajectories, score_on

    scene = _scene(scene, require_parts=False)
    skill = None
    if hasattr(trajectories, "graph"):  # a RunResult
        skill, poses = trajectories.graph.skill, trajectories.poses
    elif hasattr(trajectories, "samples"):  # a TrajectoryFile
        skill, poses = trajectories.skill, np.stack([s.poses for s in trajectories.samples])
    else:
        poses = np.asarray(trajectories, dtype=np.float64)
    task = get_task(task or task_of(skill, scene))
    simulator = TaskSimulator(scene)
    return [score_on(simulator, task, p) for p in as_trajectories(poses)]


def _scene(scene, require_parts: bool = True):
    from cpmlang.scene import Scene, load_scene

    return scene if isinstance(scene, Scene) else load_scene(scene, require_parts=require_parts)
