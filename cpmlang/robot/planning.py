"""Collision-free joint-space motions: OMPL's RRT-Connect with PyBullet's collision checks.

:func:`plan_motion` first tries the straight line in joint space (checked every
:data:`CHECK_RESOLUTION` rad); only when it is blocked does it ask OMPL's RRT-Connect (the
``ompl`` package from the package index), whose path is shortcut by OMPL's simplifier and
checked again at the same resolution.

Determinism: OMPL seeds its random generators once per process, and only before the first is
made. Each RRT-Connect query therefore runs in a forked child process that seeds OMPL with the
caller's seed before planning and sends the path back, so the same seed gives the same motion
however many plans the process made before. (The child inherits the PyBullet world by the fork,
so it checks collisions in the same scene.) Where ``fork`` is unavailable the query runs in the
process itself, and only a fresh process repeats a plan exactly.
"""

from __future__ import annotations

import os
import pickle

import numpy as np

__all__ = ["plan_motion", "interpolate_joints", "CHECK_RESOLUTION"]

CHECK_RESOLUTION = 0.02  # rad: the largest joint change between two collision checks
PLAN_TIME = 2.0  # s of RRT-Connect per query
SIMPLIFY_TIME = 0.5  # s of shortcutting


def interpolate_joints(a: np.ndarray, b: np.ndarray, resolution: float = CHECK_RESOLUTION) -> np.ndarray:
    """Configurations (n, 7) from ``a`` to ``b`` (both included), no joint moving more than
    ``resolution`` between consecutive ones."""
    steps = max(1, int(np.ceil(np.max(np.abs(b - a)) / resolution)))
    return a + np.linspace(0.0, 1.0, steps + 1)[:, None] * (b - a)


def _first_invalid(path: np.ndarray, valid) -> int | None:
    for k, q in enumerate(path):
        if not valid(q):
            return k
    return None


def plan_motion(
    start: np.ndarray, goal: np.ndarray, valid, lower: np.ndarray, upper: np.ndarray, seed: int = 0
) -> np.ndarray | None:
    """A collision-free path (n, 7) from ``start`` to ``goal``, densified to
    :data:`CHECK_RESOLUTION`; None when neither the straight line nor RRT-Connect finds one.

    Args:
        valid: ``valid(q) -> bool`` for a configuration (7,); it may move the arm.
        lower, upper: joint limits (7,).
        seed: OMPL's seed for this query (module docstring, "Determinism").
    """
    start, goal = np.asarray(start, np.float64), np.asarray(goal, np.float64)
    if not (valid(start) and valid(goal)):
        return None
    line = interpolate_joints(start, goal)
    if _first_invalid(line, valid) is None:
        return line
    waypoints = _rrt_connect_forked(start, goal, valid, lower, upper, seed)
    if waypoints is None:
        return None
    path = np.concatenate([interpolate_joints(a, b)[:-1] for a, b in zip(waypoints[:-1], waypoints[1:])] + [waypoints[-1:]])
    return path if _first_invalid(path, valid) is None else None


def _rrt_connect(start, goal, valid, lower, upper, seed: int) -> np.ndarray | None:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed) + 1)  # OMPL refuses seed 0
    space = ob.RealVectorStateSpace(len(start))
    bounds = ob.RealVectorBounds(len(start))
    for k, (low, high) in enumerate(zip(lower, upper)):
        bounds.setLow(k, float(low))
        bounds.setHigh(k, float(high))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    dimension = len(start)
    setup.setStateValidityChecker(lambda state: bool(valid(np.array([state[i] for i in range(dimension)]))))
    information = setup.getSpaceInformation()
    extent = float(np.linalg.norm(np.asarray(upper) - np.asarray(lower)))
    information.setStateValidityCheckingResolution(CHECK_RESOLUTION / extent)
    states = []
    for values in (start, goal):
        state = space.allocState()
        for k, value in enumerate(values):
            state[k] = float(value)
        states.append(state)
    setup.setStartAndGoalStates(*states)
    setup.setPlanner(og.RRTConnect(information))
    solved = setup.solve(PLAN_TIME)
    if not (solved and setup.haveExactSolutionPath()):
        return None
    setup.simplifySolution(SIMPLIFY_TIME)
    path = setup.getSolutionPath()
    return np.array([[path.getState(i)[k] for k in range(dimension)] for i in range(path.getStateCount())])


def _rrt_connect_forked(start, goal, valid, lower, upper, seed: int) -> np.ndarray | None:
    """:func:`_rrt_connect` in a forked child (module docstring, "Determinism")."""
    if not hasattr(os, "fork"):
        return _rrt_connect(start, goal, valid, lower, upper, seed)
    read, write = os.pipe()
    child = os.fork()
    if child == 0:  # the child: plan, send, and leave without running the parent's exit handlers
        os.close(read)
        try:
            result = _rrt_connect(start, goal, valid, lower, upper, seed)
            payload = pickle.dumps(("ok", result))
        except BaseException as error:  # noqa: BLE001 - reported to the parent, which raises it
            payload = pickle.dumps(("error", f"{type(error).__name__}: {error}"))
        with os.fdopen(write, "wb") as pipe:
            pipe.write(payload)
        os._exit(0)
    os.close(write)
    with os.fdopen(read, "rb") as pipe:
        payload = pipe.read()
    os.waitpid(child, 0)
    if not payload:
        raise RuntimeError("the motion planner's child process died without an answer")
    status, result = pickle.loads(payload)
    if status == "error":
        raise RuntimeError(f"motion planning failed: {result}")
    return result
