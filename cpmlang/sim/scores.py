"""Task scores (docs/formats.md, Task scores; paper appendix "Evaluation Details"), simulated in PyBullet.

Both tasks move F along the trajectory given by the two key poses ``(start, end)`` (docs/formats.md,
Conventions: ``x_target = T @ x_scene``), interpolated by :func:`cpmlang.geometry.interpolate`
about F's observed centroid. Collision geometry is exact (the generator's convex pieces or a
cached V-HACD decomposition) with margin 0; interpenetration is a penetration deeper than
:data:`~cpmlang.sim.bullet.PENETRATION_TOLERANCE`.

* **pour**: interpenetration of F and A anywhere along the path scores 0. Otherwise
  :data:`NUM_PARTICLES` spheres of radius :data:`PARTICLE_RADIUS` are spawned in F's cavity at
  the start pose and settle while F is held; F is then driven along the path by a velocity
  servo and held at the end until the particles come to rest. Score = percentage of particles
  inside A's cavity (within its radius at their height, above its floor, at most
  :data:`ABOVE_RIM` above its rim) and not still in F's: a particle that rolled under a flared
  lip is outside, and a small F lowered into a big A has poured nothing.
* **safe_place**: interpenetration at the start pose scores 0. F is swept kinematically from
  start towards end in steps of at most 2 mm / 1 degree until it first penetrates A (the contact
  point is refined by bisection). If at that executed pose F's tip (at least
  :data:`TIP_INSIDE_FRACTION` of its surface) is not in A's cavity, or less than
  :data:`HEAD_INSIDE_FRACTION` of its head is, the orientation is wrong and the score is 0;
  otherwise score = percentage of the path executed.

Success: score >= 70 and no interpenetration (and, for safe_place, the head inside).

Bounded work (docs/formats.md, Task scores, "Limits"). The work of a trial grows with F's
travel, so before any simulation each key pose is checked: the distance it moves F's observed
centroid must be at most the scene's travel limit, ``max(MAX_TRAVEL_FLOOR,
MAX_TRAVEL_PER_EXTENT x extent)`` where ``extent`` is the diagonal of the axis-aligned box around
both objects' observed points (:func:`max_travel_of`); a pose beyond it (a typo'd 1e6 m) is a
:class:`~cpmlang.errors.CpmError`. ``TaskSimulator(scene, max_travel=METRES)`` (``cpmlang eval
--max-travel METRES``) sets another limit. Whatever the limit, a path gets at most
:data:`MAX_COLLISION_CHECKS` collision checks (beyond that the checks are spread evenly, farther
apart than the steps above) and a pour's motion lasts at most :data:`MAX_MOTION_S` simulated
seconds (F then moves faster than :data:`TRANSLATION_SPEED`); within the default limit of a
table-top scene neither cap is reached, so such scores are unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from cpmlang.errors import CpmError
from cpmlang.geometry.se3 import interpolate
from cpmlang.scene import Scene
from cpmlang.sim.bodies import ObjectModel, object_model, transform_points
from cpmlang.sim.bullet import Compound, session

__all__ = [
    "TrialResult",
    "TaskSimulator",
    "score_trajectory",
    "score_trajectories",
    "task_of",
    "max_travel_of",
    "TASKS",
    "SUCCESS_SCORE",
    "MAX_TRAVEL_FLOOR",
    "MAX_TRAVEL_PER_EXTENT",
    "MAX_COLLISION_CHECKS",
]

TASKS = ("pour", "safe_place")
SUCCESS_SCORE = 70.0

NUM_PARTICLES = 60
PARTICLE_RADIUS = 0.006
PARTICLE_MASS = 0.001
ABOVE_RIM = 0.01  # a particle heaped this far above A's rim still counts as inside
RADIAL_SLACK = 0.002  # the info frustum is conservative; allow round-off at the wall

# "Head inside A" (the orientation is right): the tip in A's cavity and at least half of the
# head; a knife's blade may be longer than a mug is deep and stick out over the rim.
TIP_INSIDE_FRACTION = 0.9  # of the tip's surface samples
HEAD_INSIDE_FRACTION = 0.5  # of the head's surface samples
HEAD_ABOVE_RIM = 0.01  # head samples this far above the rim (a blade's heel) still count
HEAD_BELOW_FLOOR = 0.003  # a tip resting on the floor may dip into it by the tolerance

TIMESTEP = 1 / 240
SETTLE_S = 0.3  # particles settle in F, held at the start pose
TRANSLATION_SPEED = 0.25  # m/s of F's centroid along the path
ROTATION_SPEED = np.pi / 2  # rad/s
MIN_MOTION_S = 0.5
HOLD_S = (0.5, 1.5)  # at the end pose: at least, at most (stops earlier once all rest)
REST_SPEED = 0.02  # m/s: below this every particle is at rest
SOLVER_ITERATIONS = 20  # Bullet's 50 costs 1.5x the time and changes no score we measured

SWEEP_STEP = 0.002  # m of F's centroid per collision check along a placement
SWEEP_ANGLE = np.radians(1.0)
POUR_CHECK_STEP = 0.005  # m per collision check along a pour (its path is mostly rotation)
POUR_CHECK_ANGLE = np.radians(2.0)

# Limits on a trial's work (module docstring, "Bounded work").
MAX_TRAVEL_FLOOR = 2.0  # m: the default travel limit is never below this ...
MAX_TRAVEL_PER_EXTENT = 5.0  # ... nor below this multiple of the scene's extent
# Collision checks per path. The default limit of a table-top scene (extent < 0.4 m) is 2 m, so
# a path between two key poses is at most 4 m: 2000 checks of 2 mm; rotation needs at most 180.
MAX_COLLISION_CHECKS = 4096
MAX_MOTION_S = 40.0  # simulated seconds of a pour's motion: 10 m at TRANSLATION_SPEED
_WAYPOINT_CHUNK = 1024  # a pour's servo targets are made this many at a time


@dataclass
class TrialResult:
    """One simulated trial: score in [0, 100], success, and what happened."""

    score: float
    success: bool
    details: dict = field(default_factory=dict)

    def __post_init__(self):
        # Plain Python types, so that results go straight into JSON.
        self.score, self.success = float(self.score), bool(self.success)


def _check_poses(poses) -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape != (2, 4, 4) or not np.isfinite(poses).all():
        raise CpmError(f"a trajectory is 2 key poses (2, 4, 4) with finite values, got shape {poses.shape}")
    return poses


def max_travel_of(scene: Scene) -> float:
    """The default travel limit (m) of ``scene``: ``max(MAX_TRAVEL_FLOOR, MAX_TRAVEL_PER_EXTENT x
    extent)``, ``extent`` the diagonal of the axis-aligned box around both objects' observed points."""
    return max(MAX_TRAVEL_FLOOR, MAX_TRAVEL_PER_EXTENT * _extent(scene))


def _extent(scene: Scene) -> float:
    """Diagonal (m) of the axis-aligned box around both objects' observed points."""
    points = np.concatenate([scene.anchor.points, scene.function.points]).astype(np.float64)
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def _path_fractions(start: np.ndarray, end: np.ndarray, centre: np.ndarray, step: float, angle_step: float) -> np.ndarray:
    """Fractions in [0, 1] so that no step moves the centre more than ``step`` or turns more
    than ``angle_step``, with at most :data:`MAX_COLLISION_CHECKS` steps."""
    travel = np.linalg.norm(transform_points(end, centre[None])[0] - transform_points(start, centre[None])[0])
    angle = Rotation.from_matrix(end[:3, :3] @ start[:3, :3].T).magnitude()
    steps = max(travel / step, angle / angle_step, 1)
    count = int(np.ceil(steps)) if steps <= MAX_COLLISION_CHECKS else MAX_COLLISION_CHECKS
    return np.linspace(0.0, 1.0, count + 1)


def _rotation_vector(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation by less than pi (the servo's one-step corrections)."""
    vee = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))
    return 0.5 * vee if angle < 1e-6 else vee * (angle / (2 * np.sin(angle)))


def _translation(offset: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = offset
    return pose


class TaskSimulator:
    """Scores trajectories of F in one scene; the object models are built once.

    Each trial runs in a fresh PyBullet connection, so a score depends only on the scene and
    the poses, never on earlier trials.

    Args:
        scene: the scene.
        max_travel: the farthest (m) a key pose may move F's observed centroid; default
            :func:`max_travel_of` the scene (``max(2 m, 5 x its extent)``). Poses beyond it are
            refused before any simulation (module docstring, "Bounded work").
    """

    def __init__(self, scene: Scene, max_travel: float | None = None):
        if max_travel is not None:
            try:
                limit = float(max_travel)
            except (TypeError, ValueError):
                limit = float("nan")
            if not (np.isfinite(limit) and limit > 0):
                raise CpmError(f"max_travel: expected a positive number of metres, got {max_travel!r}")
        self.scene = scene
        self.max_travel = limit if max_travel is not None else max_travel_of(scene)
        self._default_travel = max_travel is None
        self.anchor: ObjectModel = object_model(scene.anchor, "anchor")
        self.function: ObjectModel = object_model(scene.function, "function")
        # F's body frame sits at its observed centroid, the point the trajectory turns about.
        self.centre = scene.function.centroid
        self._anchor_shape = Compound(self.anchor.pieces)
        self._function_shape = Compound([p - self.centre for p in self.function.pieces])

    def check_poses(self, poses) -> np.ndarray:
        """Key poses (2, 4, 4) float64, checked: finite, and neither moves F's observed centroid
        farther than :attr:`max_travel`; a :class:`CpmError` saying which and by how much."""
        poses = _check_poses(poses)
        centre = self.centre[None]
        with np.errstate(over="ignore", invalid="ignore"):
            for name, pose in zip(("start", "end"), poses):
                moved = float(np.linalg.norm(transform_points(pose, centre)[0] - self.centre))
                if not moved <= self.max_travel:
                    rule = (
                        f"max({MAX_TRAVEL_FLOOR:g} m, {MAX_TRAVEL_PER_EXTENT:g} x the scene's extent {_extent(self.scene):.3g} m)"
                        if self._default_travel
                        else "as set"
                    )
                    raise CpmError(
                        f"the {name} key pose moves F's centroid {moved:.4g} m; the limit is {self.max_travel:.4g} m "
                        f"({rule}; docs/formats.md, Task scores): check the trajectory's units, or allow more "
                        f"with max_travel=METRES (cpmlang eval --max-travel METRES)"
                    )
        return poses

    def score(self, task: str, poses) -> TrialResult:
        if task == "pour":
            return self.pour(poses)
        if task == "safe_place":
            return self.safe_place(poses)
        raise CpmError(f"unknown task '{task}' (tasks: {', '.join(TASKS)})")

    # -- shared ---------------------------------------------------------------------------------

    def _bodies(self, sim, function_mass: float) -> tuple[int, int]:
        anchor = sim.convex_body(self._anchor_shape)
        function = sim.convex_body(self._function_shape, mass=function_mass)
        return anchor, function

    def _body_pose(self, transform: np.ndarray) -> np.ndarray:
        """Pose of F's body for the trajectory transform ``transform``."""
        return transform @ _translation(self.centre)

    def _waypoints(self, poses: np.ndarray, fractions: np.ndarray) -> np.ndarray:
        return interpolate(poses[0], poses[1], fractions, center=self.centre)

    def _first_contact(self, sim, anchor: int, function: int, poses: np.ndarray, step: float, angle: float):
        """The last collision-free fraction before F first interpenetrates A (refined by
        bisection to 1/64 of a step), or None if it never does."""
        fractions = _path_fractions(poses[0], poses[1], self.centre, step, angle)
        for previous, fraction, waypoint in zip(np.r_[0.0, fractions[:-1]], fractions, self._waypoints(poses, fractions)):
            sim.set_pose(function, self._body_pose(waypoint))
            if sim.interpenetrate(anchor, function):
                low, high = float(previous), float(fraction)
                for _ in range(6):  # ~1/64 of a step
                    middle = 0.5 * (low + high)
                    sim.set_pose(function, self._body_pose(self._waypoints(poses, np.array([middle]))[0]))
                    low, high = (low, middle) if sim.interpenetrate(anchor, function) else (middle, high)
                return low if fraction > 0 else 0.0
        return None

    # -- pour -----------------------------------------------------------------------------------

    def _particle_starts(self, start: np.ndarray) -> np.ndarray:
        """Up to NUM_PARTICLES centres filling F's cavity from the floor up (world, at ``start``)."""
        cavity = self.function.cavity
        if cavity is None:
            raise CpmError("pour needs a function object with a cavity (a container)")
        r = PARTICLE_RADIUS
        spacing = 2 * r + 0.001
        centres = []
        z = cavity.floor_height + r + 0.001
        layer = 0
        while len(centres) < NUM_PARTICLES and z <= cavity.rim_height - r:
            reach = float(cavity.radius_at(z)) - r - 0.001
            shift = 0.5 * spacing * (layer % 2)  # alternate layers sit in the gaps below
            ticks = np.arange(-reach - spacing, reach + spacing, spacing)
            for x in ticks + shift:
                for y in ticks + shift:
                    if x * x + y * y <= reach * reach:
                        centres.append((x, y, z))
            z += spacing * 0.9
            layer += 1
        if not centres:
            raise CpmError("the function object's cavity is too small to hold a particle")
        local = np.array(centres[:NUM_PARTICLES])
        return transform_points(start, cavity.world(local))

    def pour(self, poses) -> TrialResult:
        poses = self.check_poses(poses)
        if self.anchor.cavity is None:
            raise CpmError("pour needs an anchor object with a cavity (a container)")
        particles_at = self._particle_starts(poses[0])
        with session() as sim:
            anchor, function = self._bodies(sim, function_mass=2.0)
            contact = self._first_contact(sim, anchor, function, poses, POUR_CHECK_STEP, POUR_CHECK_ANGLE)
            if contact is not None:
                return TrialResult(0.0, False, {"interpenetration": True, "contact_fraction": float(contact)})
            positions, held = self._simulate_pour(sim, anchor, function, poses, particles_at)
        left = self.function.cavity.moved(poses[1]).contains(positions, radial_margin=RADIAL_SLACK)
        # A particle still in F does not count even where F itself sits inside A's cavity.
        inside = self.anchor.cavity.contains(positions, radial_margin=RADIAL_SLACK, above_rim=ABOVE_RIM) & ~left
        score = 100.0 * inside.mean()
        details = {
            "interpenetration": False,
            "particles": len(inside),
            "transferred": int(inside.sum()),
            "left_in_function": int(left.sum()),
            "hold_s": float(held),
        }
        return TrialResult(score, score >= SUCCESS_SCORE, details)

    def _simulate_pour(self, sim, anchor, function, poses, particles_at) -> tuple[np.ndarray, float]:
        """Run the physics; returns the particles' final positions (n, 3) and the hold time."""
        p = sim.p
        sim.setGravity(0, 0, -9.81)
        sim.setTimeStep(TIMESTEP)
        sim.setPhysicsEngineParameter(numSolverIterations=SOLVER_ITERATIONS)
        table = sim.createMultiBody(0, sim.createCollisionShape(p.GEOM_PLANE))
        # Collision groups: F touches only the particles, so A and the table cannot disturb the
        # servo (F-A contact was already ruled out along the whole path).
        particle_group, everything = 1, 15
        for body, group in [(function, 2), (anchor, 4), (table, 8)]:
            sim.setCollisionFilterGroupMask(body, -1, group, particle_group)
        sim.changeDynamics(table, -1, lateralFriction=0.5, restitution=0.0)
        shape = sim.createCollisionShape(p.GEOM_SPHERE, radius=PARTICLE_RADIUS)
        particles = []
        for position in particles_at:
            body = sim.createMultiBody(PARTICLE_MASS, shape, basePosition=position.tolist())
            sim.changeDynamics(body, -1, lateralFriction=0.3, rollingFriction=1e-4, restitution=0.0)
            sim.setCollisionFilterGroupMask(body, -1, particle_group, everything)
            particles.append(body)

        start_pose, end_pose = self._body_pose(poses[0]), self._body_pose(poses[1])
        sim.set_pose(function, start_pose)
        travel = np.linalg.norm(end_pose[:3, 3] - start_pose[:3, 3])
        angle = Rotation.from_matrix(end_pose[:3, :3] @ start_pose[:3, :3].T).magnitude()
        duration = min(max(travel / TRANSLATION_SPEED, angle / ROTATION_SPEED, MIN_MOTION_S), MAX_MOTION_S)
        motion_steps = int(np.ceil(duration / TIMESTEP))
        for _ in range(int(SETTLE_S / TIMESTEP)):
            self._servo(sim, function, start_pose)
            sim.stepSimulation()
        fractions = np.linspace(0, 1, motion_steps + 1)[1:]
        for first in range(0, len(fractions), _WAYPOINT_CHUNK):  # a bounded number of targets in memory
            for waypoint in self._waypoints(poses, fractions[first : first + _WAYPOINT_CHUNK]):
                self._servo(sim, function, self._body_pose(waypoint))
                sim.stepSimulation()
        held = 0
        min_hold, max_hold = (int(s / TIMESTEP) for s in HOLD_S)
        while held < max_hold:
            self._servo(sim, function, end_pose)
            sim.stepSimulation()
            held += 1
            if held >= min_hold and held % 12 == 0:
                speeds = [np.linalg.norm(sim.getBaseVelocity(b)[0]) for b in particles]
                if max(speeds) < REST_SPEED:
                    break
        positions = np.array([sim.getBasePositionAndOrientation(b)[0] for b in particles])
        return positions, held * TIMESTEP

    @staticmethod
    def _servo(sim, body: int, target: np.ndarray) -> None:
        """Set the body's velocity so that one step lands it on ``target`` (gravity included)."""
        pose = sim.get_pose(body)
        linear = (target[:3, 3] - pose[:3, 3]) / TIMESTEP + np.array([0, 0, 9.81 * TIMESTEP])
        angular = _rotation_vector(target[:3, :3] @ pose[:3, :3].T) / TIMESTEP
        sim.resetBaseVelocity(body, linear.tolist(), angular.tolist())

    # -- safe_place -----------------------------------------------------------------------------

    def safe_place(self, poses) -> TrialResult:
        poses = self.check_poses(poses)
        cavity = self.anchor.cavity
        if cavity is None:
            raise CpmError("safe_place needs an anchor object with a cavity (a container)")
        head = self.function.parts.get("head")
        if head is None or len(head) == 0:
            raise CpmError("safe_place needs the function object's 'head' part")
        with session() as sim:
            anchor, function = self._bodies(sim, function_mass=0.0)
            sim.set_pose(function, self._body_pose(poses[0]))
            if sim.interpenetrate(anchor, function):
                return TrialResult(0.0, False, {"interpenetration": True, "executed": 0.0, "head_inside": False})
            contact = self._first_contact(sim, anchor, function, poses, SWEEP_STEP, SWEEP_ANGLE)
        executed = 1.0 if contact is None else contact
        final = self._waypoints(poses, np.array([executed]))[0]

        def inside(points: np.ndarray) -> float:
            return float(
                cavity.contains(
                    transform_points(final, points),
                    radial_margin=RADIAL_SLACK,
                    above_rim=HEAD_ABOVE_RIM,
                    below_floor=HEAD_BELOW_FLOOR,
                ).mean()
            )

        head_fraction = inside(head)
        tip = self.function.parts.get("tip")
        tip_fraction = inside(tip) if tip is not None and len(tip) else head_fraction
        head_inside = tip_fraction >= TIP_INSIDE_FRACTION and head_fraction >= HEAD_INSIDE_FRACTION
        score = 100.0 * executed if head_inside else 0.0
        details = {
            "interpenetration": False,
            "executed": float(executed),
            "head_inside": head_inside,
            "head_inside_fraction": head_fraction,
            "tip_inside_fraction": tip_fraction,
        }
        return TrialResult(score, head_inside and score >= SUCCESS_SCORE, details)


def score_trajectory(scene: Scene, task: str, poses, max_travel: float | None = None) -> TrialResult:
    """Simulate one trajectory (key poses (2, 4, 4), world frame) of ``task`` and score it
    (``max_travel`` as in :class:`TaskSimulator`)."""
    return TaskSimulator(scene, max_travel=max_travel).score(task, poses)


def score_trajectories(scene: Scene, task: str, poses, max_travel: float | None = None) -> list[TrialResult]:
    """Score K trajectories (K, 2, 4, 4) in one scene, building the object models once; every
    trajectory's poses are checked before the first is simulated."""
    simulator = TaskSimulator(scene, max_travel=max_travel)
    checked = [simulator.check_poses(p) for p in np.asarray(poses, dtype=np.float64).reshape(-1, 2, 4, 4)]
    return [simulator.score(task, p) for p in checked]


def task_of(skill: str | None, scene: Scene) -> str:
    """The task whose score judges a skill's trajectories: the skill's name if it is a task, else
    the one task the scene's categories take part in (F as function object, A as anchor).

    Raises:
        CpmError: neither tells, naming the skill and categories; pass the task explicitly.
    """
    from cpmlang.objects.catalog import CATEGORIES

    if skill in TASKS:
        return skill
    f, a = CATEGORIES.get(scene.function.category or ""), CATEGORIES.get(scene.anchor.category or "")
    candidates = [t for t in TASKS if f and a and t in f.function_in and t in a.anchor_in]
    if len(candidates) == 1:
        return candidates[0]
    raise CpmError(
        f"cannot tell the task of skill '{skill}' in a scene of F={scene.function.category} and "
        f"A={scene.anchor.category}: pass the task (--task pour or --task safe_place)"
    )
