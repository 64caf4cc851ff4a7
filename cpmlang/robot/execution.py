"""Executing a trajectory of F with a simulated Franka Panda: grasp, plan, move, score.

:func:`execute_trajectory` (``cpmlang execute``) takes a scene and one sampled trajectory (key
poses, docs/formats.md) and does what a robot would:

1. **Grasps** on F (:mod:`cpmlang.robot.grasps`: antipodal pairs, the part rule), kept when
   the open gripper is free of F, A and the table at the table pose and of A and the table
   along the whole trajectory (:func:`~cpmlang.robot.motion.usable_grasps`).
2. **A base** on the table: the one given, or in turn up to :data:`BASES_TRIED` of a ring
   around the scene from which the best grasps reach the table pose and both key poses
   (:func:`~cpmlang.robot.motion.viable_bases`), until one gives a plan.
3. **The plan** for the first of the best :data:`GRASPS_TRIED` grasps that works: inverse
   kinematics with continuity for the approach, the lift and every waypoint, collision checks
   at each, and collision-free motions (OMPL) to the grasp and, F held, to the trajectory's
   start (:func:`~cpmlang.robot.motion.plan_grasp`).
4. **Physics**: the arm follows the plan under position control and holds F by friction
   (:mod:`cpmlang.robot.physics`).
5. **The score**: F's executed key poses (where the arm really took F) are scored as
   ``cpmlang eval`` scores them (the task's score, and 0 when F touches another object of the
   scene along the path), beside the score of the trajectory as sampled
   (``teleported_score``). A pour's particles see F along the path between its
   executed key poses; the gripper is not an obstacle for them.

Every execution ends as one outcome of :data:`OUTCOMES`, never a traceback: ``executed`` with
its score, or ``no_grasp``, ``unreachable`` (waypoint k), ``collision`` (the arm with A, the
table, F or another object that stays, or F held with A or another object on the way to the
trajectory, at waypoint k; or F pressed on A or another object until it moved in the hand: the
trajectory took F into it), ``no_path``, ``dropped`` or ``slipped``. Waypoints are numbered as
in the trajectory file (k = 0 is the start pose, 19 the end). When no grasp works, the failure
reported is that of the grasp that got farthest along the trajectory.

The same inputs and seed give the same execution (grasp sampling and OMPL are seeded; the
physics is deterministic).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["Execution", "execute_trajectory", "rank_by_execution", "OUTCOMES", "GRASPS_TRIED"]

OUTCOMES = ("executed", "no_grasp", "unreachable", "collision", "no_path", "dropped", "slipped")
GRASPS_TRIED = 24  # grasps planned in full at a base, best first
BASES_TRIED = 3  # viable bases tried in turn until one gives a plan
HOLDS = ("friction", "constraint")


@dataclass
class Execution:
    """How one trajectory went on the arm (module docstring); ``seconds`` per stage, wall clock
    and (``cpu_seconds``) this process's CPU time: on a loaded machine the wall clock grows, the
    CPU time does not."""

    outcome: str
    message: str
    waypoint: int | None = None
    score: float | None = None
    success: bool = False
    teleported_score: float | None = None
    grasp: dict | None = None
    base: list | None = None
    details: dict = field(default_factory=dict)
    seconds: dict = field(default_factory=dict)
    cpu_seconds: dict = field(default_factory=dict)

    @property
    def executable(self) -> bool:
        return self.outcome == "executed"

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        """One line for ``cpmlang execute``."""
        if self.executable:
            verdict = "success" if self.success else "failure"
            return f"executed: score {self.score:.1f} ({verdict}; teleported {self.teleported_score:.1f})"
        return f"{self.outcome}: {self.message}"


class _Clock:
    """Seconds per stage, wall clock and CPU."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self.cpu_seconds: dict[str, float] = {}
        self._start, self._cpu_start = time.perf_counter(), time.process_time()

    def lap(self, name: str) -> dict[str, dict[str, float]]:
        """End stage ``name``: the ``seconds`` and ``cpu_seconds`` of an :class:`Execution` so far."""
        now, cpu = time.perf_counter(), time.process_time()
        self.seconds[name] = round(now - self._start, 3)
        self.cpu_seconds[name] = round(cpu - self._cpu_start, 3)
        self._start, self._cpu_start = now, cpu
        return {"seconds": dict(self.seconds), "cpu_seconds": dict(self.cpu_seconds)}


def execute_trajectory(
    scene,
    poses,
    task=None,
    *,
    base: np.ndarray | None = None,
    seed: int = 0,
    hold: str = "friction",
    video: str | None = None,
) -> Execution:
    """Execute one trajectory with the Panda (module docstring).

    Args:
        scene: the scene (F and A as observed).
        poses: the trajectory's key poses (N, 4, 4), world frame.
        task: a task or its name (default: the one the scene's categories take part in).
        base: the arm's base pose (4, 4) on the table (its z axis up); default: chosen.
        seed: the seed of grasp sampling and motion planning.
        hold: ``friction`` (the fingers hold F) or ``constraint`` (F welded to the hand once
            grasped: a fallback).
        video: a video of the physics run to write (.gif; other formats with imageio).
    """
    from cpmlang.errors import CpmError
    from cpmlang.robot.grasps import grasp_candidates, object_kind
    from cpmlang.robot.motion import KinematicWorld, PlanFailure, plan_grasp, trajectory_path, usable_grasps, viable_bases
    from cpmlang.robot.physics import run_physics
    from cpmlang.sim import TaskSimulator
    from cpmlang.sim.bullet import session
    from cpmlang.tasks import get_task, task_of
    from cpmlang.tasks.scoring import score_on

    if hold not in HOLDS:
        raise CpmError(f"hold: expected one of {', '.join(HOLDS)}, got {hold!r}")
    task = get_task(task if task is not None else task_of(None, scene))
    simulator = TaskSimulator(scene)
    poses = simulator.check_poses(poses)
    clock = _Clock()
    transforms, numbers = trajectory_path(simulator, poses)
    with session() as sim:
        world = KinematicWorld(sim, simulator, base if base is not None else np.eye(4))
        candidates = grasp_candidates(simulator.function, seed)
        grasps, rejected = usable_grasps(world, candidates, transforms, limit=GRASPS_TRIED)
        if not grasps:
            why = ", ".join(f"{count} collide with {what}" for what, count in rejected.items() if count) or "none found"
            message = f"no grasp: of {len(candidates)} candidates on the parts F may be held by, {why}"
            return Execution(
                "no_grasp", message, details={"candidates": len(candidates), "rejected": rejected}, **clock.lap("planning")
            )
        bases = [base] if base is not None else viable_bases(world, scene, poses, grasps)
        failures, plan = [], None
        for tried, candidate in enumerate(bases):
            if tried == BASES_TRIED:
                break
            base = candidate
            world.arm.move_base(base)
            for grasp in grasps[:GRASPS_TRIED]:
                try:
                    plan = plan_grasp(world, grasp, transforms, numbers, seed)
                    break
                except PlanFailure as failure:
                    failures.append(failure)
            if plan is not None:
                break
        if not failures and plan is None:
            message = "no base position around the scene reaches a grasp at the table pose and at every key pose"
            return Execution("unreachable", message, 0, details={"grasps": len(grasps)}, **clock.lap("planning"))
    planned = clock.lap("planning")
    where = {"base": np.round(base, 6).tolist()}
    if plan is None:
        farthest = max(failures, key=lambda f: -1 if f.waypoint is None else f.waypoint)
        return Execution(
            farthest.outcome,
            farthest.message,
            farthest.waypoint,
            **where,
            details={"grasps_tried": len(failures)},
            **planned,
        )
    where["grasp"] = plan.grasp.to_dict()
    try:
        executed_poses, physics = run_physics(simulator, plan, base, object_kind(simulator.function), hold, video)
    except PlanFailure as failure:
        return Execution(failure.outcome, failure.message, failure.waypoint, **where, **clock.lap("physics"))
    clock.lap("physics")
    executed, teleported = score_on(simulator, task, executed_poses), score_on(simulator, task, poses)
    return Execution(
        "executed",
        "the arm executed the trajectory",
        score=executed.score,
        success=executed.success,
        teleported_score=teleported.score,
        **where,
        details={"executed": executed.details, "executed_poses": np.round(executed_poses, 6).tolist(), **physics},
        **clock.lap("scoring"),
    )


def rank_by_execution(scene, samples: np.ndarray, task=None, seed: int = 0) -> tuple[list[int], list[Execution]]:
    """Execute every sample (K, N, 4, 4) on the arm; the order that puts the executable ones
    first (keeping their order otherwise, so the best executable sample leads), and each
    sample's :class:`Execution` in the samples' own order (``cpmlang run --robot``)."""
    executions = [execute_trajectory(scene, poses, task, seed=seed) for poses in samples]
    order = sorted(range(len(samples)), key=lambda k: (not executions[k].executable, k))
    return order, executions


def execution_record(execution: Execution) -> dict:
    """What a trajectory file keeps of an execution (docs/formats.md, Trajectory file)."""
    record = {"robot": "panda", "outcome": execution.outcome, "message": execution.message}
    if execution.waypoint is not None:
        record["waypoint"] = execution.waypoint
    if execution.executable:
        record |= {"score": round(execution.score, 2), "teleported_score": round(execution.teleported_score, 2)}
    return record
