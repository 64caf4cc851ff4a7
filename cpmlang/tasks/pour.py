"""Pouring from a container F into a container A (paper, section 4; skills/pour.cpm).

Expert: from any side of A (azimuth uniform in [0, 2 pi)), tilt in [95, 135] degrees, F's rim a
little above and beside A's rim, the handle (where F has one) kept on top while tilting
(:func:`cpmlang.sim.reference_poses.good_pour_poses`).

Score (docs/formats.md, Task scores): interpenetration of F and A anywhere along the path scores
0. Otherwise :data:`NUM_PARTICLES` spheres of radius :data:`PARTICLE_RADIUS` are spawned in F's
cavity at the start pose and settle while F is held; F is then driven along the path by a
velocity servo and held at the end until the particles come to rest. Score = percentage of
particles inside A's cavity (within its radius at their height, above its floor, at most
:data:`ABOVE_RIM` above its rim) and not still in F's: a particle that rolled under a flared lip
is outside, and a small F lowered into a big A has poured nothing. Success: score >= 70 and no
interpenetration. A pour's motion lasts at most :data:`MAX_MOTION_S` simulated seconds (beyond
that F moves faster than :data:`TRANSLATION_SPEED`; module :mod:`cpmlang.sim.trials`, "Bounded
work").
"""

from __future__ import annotations

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.tasks.base import Task

NUM_PARTICLES = 60
PARTICLE_RADIUS = 0.006
PARTICLE_MASS = 0.001
ABOVE_RIM = 0.01  # a particle heaped this far above A's rim still counts as inside

TIMESTEP = 1 / 240
SETTLE_S = 0.3  # particles settle in F, held at the start pose
TRANSLATION_SPEED = 0.25  # m/s of F's centroid along the path
ROTATION_SPEED = np.pi / 2  # rad/s
MIN_MOTION_S = 0.5
HOLD_S = (0.5, 1.5)  # at the end pose: at least, at most (stops earlier once all rest)
REST_SPEED = 0.02  # m/s: below this every particle is at rest
SOLVER_ITERATIONS = 20  # Bullet's 50 costs 1.5x the time and changes no score we measured

CHECK_STEP = 0.005  # m per collision check along a pour (its path is mostly rotation)
CHECK_ANGLE = np.radians(2.0)
MAX_MOTION_S = 40.0  # simulated seconds of a pour's motion: 10 m at TRANSLATION_SPEED
_WAYPOINT_CHUNK = 1024  # the servo's targets are made this many at a time


class Pour(Task):
    name = "pour"
    description = "pour the particles in F into A"
    skill = "pour.cpm"
    function_categories = ("mug", "pan", "bowl", "wine_glass")
    anchor_categories = ("bowl", "pot")

    def draw_params(self, rng: np.random.Generator) -> dict[str, float]:
        return {"side_angle": float(rng.uniform(0, 2 * np.pi)), "tilt": float(np.radians(rng.uniform(95, 135)))}

    def expert_poses(self, scene, **params: float) -> np.ndarray:
        from cpmlang.sim.reference_poses import good_pour_poses

        return good_pour_poses(scene, **params)

    def summary(self, details: dict) -> str:
        if details.get("interpenetration"):
            return super().summary(details)
        return f"({details['transferred']}/{details['particles']} particles into A)"

    def score(self, simulator, poses):
        from cpmlang.sim.bullet import session
        from cpmlang.sim.trials import RADIAL_SLACK, SUCCESS_SCORE, TrialResult

        poses = simulator.check_poses(poses)
        if simulator.anchor.cavity is None:
            raise CpmError("pour needs an anchor object with a cavity (a container)")
        particles_at = _particle_starts(simulator, poses[0])
        with session() as sim:
            anchor, function = simulator.bodies(sim, function_mass=2.0)
            contact = simulator.first_contact(sim, anchor, function, poses, CHECK_STEP, CHECK_ANGLE)
            if contact is not None:
                return TrialResult(0.0, False, {"interpenetration": True, "contact_fraction": float(contact)})
            positions, held = _simulate(simulator, sim, anchor, function, poses, particles_at)
        left = simulator.function.cavity.moved(poses[1]).contains(positions, radial_margin=RADIAL_SLACK)
        # A particle still in F does not count even where F itself sits inside A's cavity.
        inside = simulator.anchor.cavity.contains(positions, radial_margin=RADIAL_SLACK, above_rim=ABOVE_RIM) & ~left
        score = 100.0 * inside.mean()
        details = {
            "interpenetration": False,
            "particles": len(inside),
            "transferred": int(inside.sum()),
            "left_in_function": int(left.sum()),
            "hold_s": float(held),
        }
        return TrialResult(score, score >= SUCCESS_SCORE, details)


TASK = Pour()


def _particle_starts(simulator, start: np.ndarray) -> np.ndarray:
    """Up to NUM_PARTICLES centres filling F's cavity from the floor up (world, at ``start``)."""
    from cpmlang.geometry.poses import transform_points

    cavity = simulator.function.cavity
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


def _simulate(simulator, sim, anchor, function, poses, particles_at) -> tuple[np.ndarray, float]:
    """Run the physics; returns the particles' final positions (n, 3) and the hold time."""
    from scipy.spatial.transform import Rotation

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

    start_pose, end_pose = simulator.body_pose(poses[0]), simulator.body_pose(poses[1])
    sim.set_pose(function, start_pose)
    travel = np.linalg.norm(end_pose[:3, 3] - start_pose[:3, 3])
    angle = Rotation.from_matrix(end_pose[:3, :3] @ start_pose[:3, :3].T).magnitude()
    duration = min(max(travel / TRANSLATION_SPEED, angle / ROTATION_SPEED, MIN_MOTION_S), MAX_MOTION_S)
    motion_steps = int(np.ceil(duration / TIMESTEP))
    for _ in range(int(SETTLE_S / TIMESTEP)):
        _servo(sim, function, start_pose)
        sim.stepSimulation()
    fractions = np.linspace(0, 1, motion_steps + 1)[1:]
    for first in range(0, len(fractions), _WAYPOINT_CHUNK):  # a bounded number of targets in memory
        for waypoint in simulator.waypoints(poses, fractions[first : first + _WAYPOINT_CHUNK]):
            _servo(sim, function, simulator.body_pose(waypoint))
            sim.stepSimulation()
    held = 0
    min_hold, max_hold = (int(s / TIMESTEP) for s in HOLD_S)
    while held < max_hold:
        _servo(sim, function, end_pose)
        sim.stepSimulation()
        held += 1
        if held >= min_hold and held % 12 == 0:
            speeds = [np.linalg.norm(sim.getBaseVelocity(b)[0]) for b in particles]
            if max(speeds) < REST_SPEED:
                break
    positions = np.array([sim.getBasePositionAndOrientation(b)[0] for b in particles])
    return positions, held * TIMESTEP


def _servo(sim, body: int, target: np.ndarray) -> None:
    """Set the body's velocity so that one step lands it on ``target`` (gravity included)."""
    pose = sim.get_pose(body)
    linear = (target[:3, 3] - pose[:3, 3]) / TIMESTEP + np.array([0, 0, 9.81 * TIMESTEP])
    angular = _rotation_vector(target[:3, :3] @ pose[:3, :3].T) / TIMESTEP
    sim.resetBaseVelocity(body, linear.tolist(), angular.tolist())


def _rotation_vector(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation by less than pi (the servo's one-step corrections).

    Its own arccos formula, not :func:`cpmlang.geometry.poses.rotation_angle`'s stable one: the
    servo's velocities, and with them every committed pour score, stay bit-for-bit as measured.
    """
    vee = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))
    return 0.5 * vee if angle < 1e-6 else vee * (angle / (2 * np.sin(angle)))
