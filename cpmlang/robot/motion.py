"""The kinematic plan of an execution: usable grasps, a base, and the arm's joint path.

Everything here happens in a kinematic PyBullet world (:class:`KinematicWorld`: the table, A,
F moved by hand, the arm), before any physics:

* :func:`usable_grasps`: the candidates (:func:`~cpmlang.robot.grasps.grasp_candidates`) whose
  open gripper is free of F, A and the table at the table pose, and of A and the table at
  every waypoint of the trajectory;
* :func:`viable_bases`: the bases on a ring around the scene (:data:`BASE_DISTANCES` x
  :data:`BASE_BEARINGS`, clear of both objects) from which one of the best grasps reaches the
  table pose and both key poses, in the ring's order;
* :func:`plan_grasp`: for one grasp, inverse kinematics for the approach (from
  :data:`PREGRASP` back along it), the lift (:data:`LIFT` up) and every waypoint, each solution
  continuing the last, with joint limits, self-collision and the arm against A, the table and F
  checked at each; then the collision-free motions home -> pre-grasp and, with F held (F clear
  of A, the table and the other objects), lift -> the trajectory's start
  (:func:`~cpmlang.robot.planning.plan_motion`). A failure is a :class:`PlanFailure` naming its
  outcome and, on the trajectory, its waypoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpmlang.geometry.poses import pose_from, transform_points
from cpmlang.robot.arm import FINGER_LINKS, HAND_LINK, HOME, MAX_JOINT_STEP, Panda, base_pose_facing
from cpmlang.robot.grasps import Grasp, Gripper
from cpmlang.robot.planning import plan_motion

__all__ = ["KinematicWorld", "MotionPlan", "PlanFailure", "usable_grasps", "viable_bases", "plan_grasp", "trajectory_path"]

PATH_STEP = 0.01  # m of F's centroid between checked waypoints
PATH_ANGLE = np.radians(4.0)
FILE_WAYPOINTS = 20  # waypoints of a trajectory file (cpmlang run): failures are numbered on them
PREGRASP = 0.10  # m back along the approach
LIFT = 0.08  # m F is lifted off the table before the motion to the start
BASE_DISTANCES = (0.55, 0.45, 0.65)  # m from the scene's centre
BASE_BEARINGS = 12
BASE_CLEARANCE = 0.12  # m between the base's axis and either object's observed points
QUICK_SAMPLES = 1500  # F's surface samples of the quick gripper test
QUICK_CHUNK = 128  # grasps tested together
GRASPS_PER_BASE = 6  # grasps tried at the key poses when choosing a base
# The arm starts an inverse kinematics search far from its last solution from these: home, and
# home with the waist turned either way.
HOME_SEEDS = [HOME, HOME + np.array([0.6, 0, 0, 0, 0, 0, 0]), HOME - np.array([0.6, 0, 0, 0, 0, 0, 0])]


class PlanFailure(Exception):
    """Why a grasp cannot be executed: an outcome of :data:`cpmlang.robot.OUTCOMES`, a message,
    and the trajectory file's waypoint where it happened (None before the trajectory)."""

    def __init__(self, outcome: str, message: str, waypoint: int | None = None):
        super().__init__(message)
        self.outcome, self.message, self.waypoint = outcome, message, waypoint


@dataclass
class MotionPlan:
    """The arm's joint path for one grasp, in segments (each (n, 7))."""

    grasp: Grasp
    approach: np.ndarray  # home -> pre-grasp -> grasp
    lift: np.ndarray  # grasp -> lifted
    transfer: np.ndarray  # lifted -> the trajectory's start, F held
    trajectory: np.ndarray  # the trajectory's waypoints
    waypoint_numbers: np.ndarray  # (len(trajectory),) the file waypoint each is nearest


def _translation(offset) -> np.ndarray:
    return pose_from(np.eye(3), np.asarray(offset, np.float64))


def trajectory_path(simulator, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Waypoint transforms (n, 4, 4) of the trajectory through key poses ``poses`` (N, 4, 4),
    :data:`PATH_STEP` / :data:`PATH_ANGLE` apart, and the trajectory file waypoint (of
    :data:`FILE_WAYPOINTS` for two key poses, 19 more per further one) each is nearest (n,)."""
    from cpmlang.sim.trials import path_fractions

    fractions = path_fractions(poses, simulator.centre, PATH_STEP, PATH_ANGLE)
    last = (FILE_WAYPOINTS - 1) * (len(poses) - 1)
    return simulator.waypoints(poses, fractions), np.rint(fractions * last).astype(int)


class KinematicWorld:
    """The table, A, the other objects that stay (the scene's extras, by role), F (placed by
    hand) and the arm, in the session ``sim``, for checks."""

    def __init__(self, sim, simulator, base_pose: np.ndarray):
        self.sim, self.simulator = sim, simulator
        self.table = sim.createMultiBody(0, sim.createCollisionShape(sim.p.GEOM_PLANE))
        self.anchor, self.function = simulator.bodies(sim, function_mass=0.0)
        self.obstacles = simulator.extra_bodies(sim)
        self.place_function(np.eye(4))
        self.arm = Panda(sim, base_pose)

    def place_function(self, transform: np.ndarray) -> None:
        """Put F where the trajectory transform ``transform`` takes it."""
        self.sim.set_pose(self.function, self.simulator.body_pose(transform))

    def collision(
        self,
        q: np.ndarray,
        holding: Grasp | None = None,
        fingers_may_touch_f: bool = False,
        on_trajectory: bool = False,
        avoid_anchor: bool = True,
    ) -> str | None:
        """What the arm at ``q`` collides with, in words, or None. When ``holding``, F moves
        with the hand (and may touch the hand and fingers that hold it) and must not touch A
        (unless not ``avoid_anchor``) or the other objects, except ``on_trajectory``: F touching
        one along the sampled trajectory is the trajectory's failure, scored as ``cpmlang eval``
        scores it, not the arm's."""
        arm = self.arm
        arm.set_joints(q)
        pair = arm.self_collision()
        if pair is not None:
            return f"the arm collides with itself ({arm.link_name(pair[0])} and {arm.link_name(pair[1])})"
        link = arm.touches(self.anchor)
        if link is not None:
            return f"the arm ({arm.link_name(link)}) collides with A"
        for role, body in self.obstacles.items():
            link = arm.touches(body)
            if link is not None:
                return f"the arm ({arm.link_name(link)}) collides with {role}"
        link = arm.touches(self.table, links=range(1, 11))  # the base and first link stand on it
        if link is not None:
            return f"the arm ({arm.link_name(link)}) collides with the table"
        if holding is not None:
            self.place_function(arm.tool_pose() @ np.linalg.inv(holding.pose))
            if self.sim.interpenetrate(self.function, self.table):
                return "F, held, collides with the table"
            if not on_trajectory:
                if avoid_anchor and self.sim.interpenetrate(self.function, self.anchor):
                    return "F, held, collides with A"
                for role, body in self.obstacles.items():
                    if self.sim.interpenetrate(self.function, body):
                        return f"F, held, collides with {role}"
            link = arm.touches(self.function, links=range(-1, HAND_LINK))
            if link is not None:
                return f"the arm ({arm.link_name(link)}) collides with the F it holds"
            return None
        self.place_function(np.eye(4))
        allowed = set(FINGER_LINKS) if fingers_may_touch_f else set()
        link = arm.touches(self.function, links=[k for k in arm.links if k not in allowed])
        return None if link is None else f"the arm ({arm.link_name(link)}) collides with F"


def usable_grasps(
    world: KinematicWorld, grasps: list[Grasp], transforms: np.ndarray, limit: int | None = None
) -> tuple[list[Grasp], dict[str, int]]:
    """The first ``limit`` (default all) of ``grasps`` whose gripper is free at the table pose
    and along the path, in their order, and how many were rejected on the way, for what."""
    sim = world.sim
    stays = "A or the table" if not world.obstacles else f"A, {', '.join(world.obstacles)} or the table"
    at_table, along = f"{stays} at the table pose", f"{stays} along the trajectory"
    rejected = {"F at the table pose": 0, at_table: 0, along: 0}
    others = [world.anchor, *world.obstacles.values()]
    usable, grippers = [], {}
    world.place_function(np.eye(4))
    order = [0, len(transforms) - 1, *range(1, len(transforms) - 1)]  # the key poses first: cheap rejections
    function = world.simulator.function
    samples = np.concatenate([function.vertices, *function.parts.values()])
    samples = samples[np.random.default_rng(0).permutation(len(samples))[:QUICK_SAMPLES]]
    for first in range(0, len(grasps), QUICK_CHUNK):
        chunk = grasps[first : first + QUICK_CHUNK]
        # Quick tests (F's surface samples, the table's height) before PyBullet's exact ones.
        enclosing = Gripper.enclosing(np.array([g.pose for g in chunk]), np.array([g.opening for g in chunk]), samples)
        for grasp, encloses_f in zip(chunk, enclosing):
            key = round(grasp.opening, 3)
            if key not in grippers:
                grippers[key] = Gripper(sim, grasp.opening)
            gripper = grippers[key]
            if encloses_f or gripper.touches(grasp.pose, world.function):
                rejected["F at the table pose"] += 1
            elif Gripper.lowest(grasp.pose, grasp.opening) < -1e-3 or any(gripper.touches(grasp.pose, b) for b in others):
                rejected[at_table] += 1
            elif _blocked_along(gripper, grasp, [transforms[i] for i in order], others):
                rejected[along] += 1
            else:
                usable.append(grasp)
        if limit is not None and len(usable) >= limit:
            usable = usable[:limit]
            break
    for gripper in grippers.values():
        sim.removeBody(gripper.body)
    return usable, rejected


def _blocked_along(gripper: Gripper, grasp: Grasp, transforms: list[np.ndarray], bodies: list[int]) -> bool:
    """Whether the gripper meets the table or one of ``bodies`` (A and the other objects that
    stay) at any of the trajectory's ``transforms``."""
    along = [grasp.at(t) for t in transforms]
    return any(Gripper.lowest(p, grasp.opening) < -1e-3 for p in along) or any(
        gripper.touches(p, body) for p in along for body in bodies
    )


def _base_candidates(scene, poses: np.ndarray) -> list[np.ndarray]:
    points = np.concatenate([scene.anchor.points, scene.function.points, transform_points(poses[-1], scene.function.points)])
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    footprint = np.concatenate([scene.anchor.points, scene.function.points])[:, :2]
    bases = []
    for distance in BASE_DISTANCES:
        for k in range(BASE_BEARINGS):
            bearing = 2 * np.pi * k / BASE_BEARINGS
            position = centre[:2] + distance * np.array([np.cos(bearing), np.sin(bearing)])
            if np.min(np.linalg.norm(footprint - position, axis=1)) >= BASE_CLEARANCE:
                bases.append(base_pose_facing(position, centre[:2]))
    return bases


def _reaches(arm: Panda, target: np.ndarray) -> bool:
    return arm.solve_from_afar(target, HOME_SEEDS) is not None


def viable_bases(world: KinematicWorld, scene, poses: np.ndarray, grasps: list[Grasp]):
    """The base poses of the ring (module docstring), in order, from which one of the first
    :data:`GRASPS_PER_BASE` grasps reaches the table pose and every key pose; each is yielded
    with the arm moved there."""
    for base in _base_candidates(scene, poses):
        world.arm.move_base(base)
        for grasp in grasps[:GRASPS_PER_BASE]:
            if all(_reaches(world.arm, target) for target in (grasp.pose, *(grasp.at(pose) for pose in poses))):
                yield base
                break


def _chain(
    world: KinematicWorld, tool_poses: list[np.ndarray], seed: np.ndarray, holding: Grasp | None, where, **checks
) -> np.ndarray:
    """Joint solutions (n, 7) for consecutive tool poses, each continuing the last; a
    :class:`PlanFailure` at the first that has none, flips, or collides. ``where(k)`` names
    pose k for the message and returns its file waypoint (or None)."""
    arm = world.arm
    solutions, previous = [], seed
    for k, target in enumerate(tool_poses):
        # The first pose may be far from the seed (the trajectory's start after the lift).
        q = arm.solve(target, previous) if k else arm.solve_from_afar(target, [previous, *HOME_SEEDS])
        name, waypoint = where(k)
        if q is None:
            raise PlanFailure("unreachable", f"{name}: no inverse kinematics solution within the joint limits", waypoint)
        if k and np.max(np.abs(q - previous)) > MAX_JOINT_STEP:
            raise PlanFailure("unreachable", f"{name}: the arm would have to flip its joints between waypoints", waypoint)
        problem = world.collision(q, holding, **checks)
        if problem is not None:
            raise PlanFailure("collision", f"{name}: {problem}", waypoint)
        solutions.append(q)
        previous = q
    return np.array(solutions)


def plan_grasp(world: KinematicWorld, grasp: Grasp, transforms: np.ndarray, numbers: np.ndarray, seed: int) -> MotionPlan:
    """The joint path that executes the trajectory ``transforms`` holding F by ``grasp``, from
    the arm's base where it stands now (module docstring); a :class:`PlanFailure` if none."""
    arm = world.arm
    q_grasp = arm.solve_from_afar(grasp.pose, HOME_SEEDS)
    if q_grasp is None:
        raise PlanFailure("unreachable", "the grasp on F at the table is out of the arm's reach")
    fractions = np.linspace(0.0, 1.0, 6)
    axis = grasp.pose[:3, 2]
    # From the grasp back to the pre-grasp, so that the approach ends exactly at the grasp's
    # solution; the fingers may touch the F they are about to close on.
    backwards = [_translation(-PREGRASP * f * axis) @ grasp.pose for f in fractions]
    approach = _chain(world, backwards, q_grasp, None, lambda k: ("approaching the grasp", None), fingers_may_touch_f=True)[::-1]
    lifted = [_translation([0, 0, LIFT * f]) @ grasp.pose for f in fractions]
    lift = _chain(world, lifted, q_grasp, grasp, lambda k: ("lifting F", None))
    trajectory = _chain(
        world,
        [grasp.at(t) for t in transforms],
        lift[-1],
        grasp,
        lambda k: (f"at waypoint {numbers[k]}", int(numbers[k])),
        on_trajectory=True,
    )
    to_pregrasp = plan_motion(HOME, approach[0], lambda q: world.collision(q) is None, arm.lower, arm.upper, seed)
    if to_pregrasp is None:
        raise PlanFailure("no_path", "no collision-free motion from the arm's home to the pre-grasp")
    # F carried to the trajectory's start goes around A, unless the start itself has F in A
    # (the trajectory's failure, which the score sees): then no motion could end there.
    world.place_function(transforms[0])
    avoid = not world.sim.interpenetrate(world.function, world.anchor)

    def free(q: np.ndarray) -> bool:
        return world.collision(q, grasp, avoid_anchor=avoid) is None

    transfer = plan_motion(lift[-1], trajectory[0], free, arm.lower, arm.upper, seed)
    if transfer is None:
        raise PlanFailure("no_path", "no collision-free motion, F held, from the lift to the trajectory's start")
    return MotionPlan(grasp, np.concatenate([to_pregrasp, approach[1:]]), lift, transfer, trajectory, numbers)
