"""Trials of F moving in a scene, simulated in PyBullet: the machinery every task's score uses.

A task (:mod:`cpmlang.tasks`) scores a trajectory, its key poses ``(start, ..., end)``
(docs/formats.md, Conventions: ``x_target = T @ x_scene``), by running a trial in a
:class:`TaskSimulator`: F is moved along the path through them interpolated by
:func:`cpmlang.geometry.keypose_path` about F's observed centroid, with exact collision geometry
(the generator's convex pieces or a cached V-HACD decomposition) and margin 0; interpenetration
is a penetration deeper than :data:`~cpmlang.sim.bullet.PENETRATION_TOLERANCE`. The simulator
offers what a score needs: both objects as PyBullet bodies (:meth:`TaskSimulator.bodies`), F's
body pose for a trajectory transform, the waypoints of a path, and the first contact along it.
Each task's own physics and rule (pour's particles, safe_place's sweep) live in its task module.

Success: score >= :data:`SUCCESS_SCORE` and no interpenetration (a task may add conditions).

Bounded work (docs/formats.md, Task scores, "Limits"). The work of a trial grows with F's
travel, so before any simulation each key pose is checked: the distance it moves F's observed
centroid must be at most the scene's travel limit, ``max(MAX_TRAVEL_FLOOR,
MAX_TRAVEL_PER_EXTENT x extent)`` where ``extent`` is the diagonal of the axis-aligned box around
both objects' observed points (:func:`max_travel_of`); a pose beyond it (a typo'd 1e6 m) is a
:class:`~cpmlang.errors.CpmError`. ``TaskSimulator(scene, max_travel=METRES)`` (``cpmlang eval
--max-travel METRES``) sets another limit. Whatever the limit, a path gets at most
:data:`MAX_COLLISION_CHECKS` collision checks (beyond that the checks are spread evenly, farther
apart than a task asks for); within the default limit of a table-top scene the cap is not
reached, so such scores are unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from cpmlang.errors import CpmError
from cpmlang.geometry.poses import pose_from
from cpmlang.geometry.se3 import keypose_path
from cpmlang.scene import Scene
from cpmlang.sim.bodies import ObjectModel, object_model, transform_points
from cpmlang.sim.bullet import Compound

__all__ = [
    "TrialResult",
    "TaskSimulator",
    "max_travel_of",
    "path_fractions",
    "segment_fractions",
    "SUCCESS_SCORE",
    "RADIAL_SLACK",
    "MAX_TRAVEL_FLOOR",
    "MAX_TRAVEL_PER_EXTENT",
    "MAX_COLLISION_CHECKS",
]

SUCCESS_SCORE = 70.0
RADIAL_SLACK = 0.002  # a cavity's info frustum is conservative; allow round-off at the wall

# Limits on a trial's work (module docstring, "Bounded work").
MAX_TRAVEL_FLOOR = 2.0  # m: the default travel limit is never below this ...
MAX_TRAVEL_PER_EXTENT = 5.0  # ... nor below this multiple of the scene's extent
# Collision checks per path. The default limit of a table-top scene (extent < 0.4 m) is 2 m, so
# a path between two key poses is at most 4 m: 2000 checks of 2 mm; rotation needs at most 180.
MAX_COLLISION_CHECKS = 4096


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
    if poses.ndim != 3 or len(poses) < 2 or poses.shape[1:] != (4, 4) or not np.isfinite(poses).all():
        raise CpmError(f"a trajectory is N >= 2 key poses (N, 4, 4) with finite values, got shape {poses.shape}")
    return poses


def keypose_names(num_keyposes: int) -> list[str]:
    """What the messages call each key pose: ``start``, ``middle 1`` ..., ``end``."""
    middles = [f"middle {k}" if num_keyposes > 3 else "middle" for k in range(1, num_keyposes - 1)]
    return ["start", *middles, "end"]


def max_travel_of(scene: Scene) -> float:
    """The default travel limit (m) of ``scene``: ``max(MAX_TRAVEL_FLOOR, MAX_TRAVEL_PER_EXTENT x
    extent)``, ``extent`` the diagonal of the axis-aligned box around both objects' observed points."""
    return max(MAX_TRAVEL_FLOOR, MAX_TRAVEL_PER_EXTENT * _extent(scene))


def _extent(scene: Scene) -> float:
    """Diagonal (m) of the axis-aligned box around both objects' observed points."""
    points = np.concatenate([scene.anchor.points, scene.function.points]).astype(np.float64)
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def path_fractions(poses: np.ndarray, centre: np.ndarray, step: float, angle_step: float) -> np.ndarray:
    """Fractions in [0, 1] of the path through key poses ``poses`` (N, 4, 4) so that no step
    moves the centre more than ``step`` or turns more than ``angle_step``, with at most
    :data:`MAX_COLLISION_CHECKS` steps in all; every key pose is one of them."""
    poses = np.asarray(poses, dtype=np.float64)
    centres = np.stack([transform_points(pose, centre[None])[0] for pose in poses])
    travel = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    angle = np.array([Rotation.from_matrix(b[:3, :3] @ a[:3, :3].T).magnitude() for a, b in zip(poses[:-1], poses[1:])])
    steps = np.maximum.reduce([travel / step, angle / angle_step, np.ones(len(travel))])
    if steps.sum() <= MAX_COLLISION_CHECKS:
        counts = np.ceil(steps).astype(int)
    else:  # spread the capped checks over the segments by their share of the work
        counts = np.maximum(1, np.floor(MAX_COLLISION_CHECKS * steps / steps.sum())).astype(int)
    return segment_fractions(counts)


def segment_fractions(counts) -> np.ndarray:
    """Fractions in [0, 1] of a path of ``len(counts)`` equal segments (the key poses' shares,
    :func:`cpmlang.geometry.path_segments`), ``counts[k]`` even steps along segment k: 0, then
    every step's end, so each key pose is one of them."""
    segments = len(counts)
    pieces = [np.linspace(k / segments, (k + 1) / segments, int(count) + 1)[int(k > 0) :] for k, count in enumerate(counts)]
    return np.concatenate(pieces)


class TaskSimulator:
    """The trials of F in one scene, for any task's score; the object models are built once.

    A task scores with it (:meth:`cpmlang.tasks.Task.score`, or :func:`cpmlang.tasks.score_trajectories`
    for many trajectories of one scene).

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
        # Other objects that stay (scene.extras): obstacles F must not touch.
        self.extras: dict[str, ObjectModel] = {role: object_model(obs, f"extra_{role}") for role, obs in scene.extras.items()}
        self._extra_shapes = {role: Compound(model.pieces) for role, model in self.extras.items()}
        # What a task may compute once per scene and reuse in every trial (e.g. pour's settled
        # particles); a trial's result must not depend on which trials ran before it.
        self.cache: dict = {}

    def check_poses(self, poses) -> np.ndarray:
        """Key poses (N, 4, 4) float64, checked: finite, and none moves F's observed centroid
        farther than :attr:`max_travel`; a :class:`CpmError` saying which and by how much."""
        poses = _check_poses(poses)
        centre = self.centre[None]
        with np.errstate(over="ignore", invalid="ignore"):
            for name, pose in zip(keypose_names(len(poses)), poses):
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

    def bodies(self, sim, function_mass: float) -> tuple[int, int]:
        """A and F as bodies of the PyBullet session ``sim`` (A static, F of ``function_mass``
        kg, 0 for kinematic); returns their ids (anchor, function)."""
        anchor = sim.convex_body(self._anchor_shape)
        return anchor, self.function_body(sim, function_mass)

    def extra_bodies(self, sim) -> dict[str, int]:
        """The other objects that stay (scene.extras) as static bodies of ``sim``, by role."""
        return {role: sim.convex_body(shape) for role, shape in self._extra_shapes.items()}

    def function_body(self, sim, mass: float, pose: np.ndarray | None = None) -> int:
        """F alone as a body of ``sim`` (``mass`` kg, 0 for static) at the body pose ``pose``."""
        return sim.convex_body(self._function_shape, mass=mass, pose=pose)

    def body_pose(self, transform: np.ndarray) -> np.ndarray:
        """Pose of F's body for the trajectory transform ``transform``."""
        return transform @ pose_from(np.eye(3), self.centre)

    def waypoints(self, poses: np.ndarray, fractions: np.ndarray) -> np.ndarray:
        """Trajectory transforms (len(fractions), 4, 4) at ``fractions`` of the path through
        the key poses ``poses`` (N, 4, 4), turning about F's observed centroid."""
        return keypose_path(poses, fractions, center=self.centre)

    def extra_contact(self, poses: np.ndarray, step: float = 0.005, angle: float = np.radians(2.0)):
        """``(role, fraction)`` of the first other object (scene.extras, in their order) that F
        interpenetrates along the path of ``poses``, with the last free fraction before it;
        None when F touches none (or the scene has none)."""
        if not self.extras:
            return None
        from cpmlang.sim.bullet import session

        with session() as sim:
            function = self.function_body(sim, 0.0)
            for role, body in self.extra_bodies(sim).items():
                fraction = self.first_contact(sim, body, function, poses, step, angle)
                if fraction is not None:
                    return role, fraction
        return None

    def first_contact(self, sim, anchor: int, function: int, poses: np.ndarray, step: float, angle: float):
        """The last collision-free fraction of the path before F first interpenetrates A, checked
        every ``step`` m of F's centroid or ``angle`` rad (at most :data:`MAX_COLLISION_CHECKS`
        checks) and refined by bisection to 1/64 of a step; None if it never does."""
        fractions = path_fractions(poses, self.centre, step, angle)
        for previous, fraction, waypoint in zip(np.r_[0.0, fractions[:-1]], fractions, self.waypoints(poses, fractions)):
            sim.set_pose(function, self.body_pose(waypoint))
            if sim.interpenetrate(anchor, function):
                low, high = float(previous), float(fraction)
                for _ in range(6):  # ~1/64 of a step
                    middle = 0.5 * (low + high)
                    sim.set_pose(function, self.body_pose(self.waypoints(poses, np.array([middle]))[0]))
                    low, high = (low, middle) if sim.interpenetrate(anchor, function) else (middle, high)
                return low if fraction > 0 else 0.0
        return None
