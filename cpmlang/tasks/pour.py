"""Pouring from a container F into a container A (paper, section 4; skills/pour.cpm).

Objects: F is a mug, pan, bowl or wine glass; A is a bowl or pot (wide openings) or a mug or
cup (openings as narrow as F's or narrower), drawn uniformly, so that about half of the cases
pour into an opening no wider than F's (``cpmlang bench data`` reports the share).

Expert (:meth:`Pour.draw_params`, :func:`cpmlang.sim.reference_poses.good_pour_poses`): it
samples the task, not the answer. From any side of A, F tilts by 60-150 degrees, its lowest
point 0.5-8 cm above A's top, aiming anywhere in A's opening (a point drawn uniformly in the
disk of A's rim radius) with a point of its own rim from the centre to 70% of the way to the
lip; F starts upright, up to 12 cm beside where it ends and up to 5 cm higher. Tilt speed is
not the expert's: a trajectory is two key poses, and the score executes every path at the same
speeds. Most draws spill: only the successes are kept.

Score (docs/formats.md, Task scores), in this order:

1. F's axis at the start pose more than :data:`START_TILT_LIMIT` from vertical: F would have
   spilled before the pour began; score 0 (``start_upright`` false).
2. Interpenetration of F and A (any part of F, its handle included) anywhere along the path:
   score 0.
3. Otherwise F is filled from its floor up with up to :data:`NUM_PARTICLES` spheres of radius
   :data:`PARTICLE_RADIUS` (:class:`PourPhysics` can ask for more and smaller ones), never above
   :data:`FILL_LIMIT` of its depth (a brim-full mug spills on the way); they settle in F
   standing upright, once per scene, and ``fill`` is the share of F's depth they reach. F is driven along the path by a velocity servo and
   held at the end until every particle has come to rest or has been decided (on the table
   outside A, or deep in A), at most 1.5 s (:data:`HOLD_S`). Score = percentage of particles inside
   A's cavity (within its radius at their height, above its floor, at most :data:`ABOVE_RIM`
   above its rim) and not still in F's; ``spilled`` counts those neither in A nor in F.

Success: score >= 70 and no interpenetration. A pour's motion lasts at most
:data:`MAX_MOTION_S` simulated seconds (beyond that F moves faster than
:data:`TRANSLATION_SPEED`; module :mod:`cpmlang.sim.trials`, "Bounded work").

Speed (:class:`PourPhysics`): the default settings settle the particles once per scene, stop
holding once every particle is at rest or decided, and take particles that fell onto the table
outside A out of the world. ``PourPhysics.reference()`` does none of this (every trial settles
its own particles and holds for the full time); ``cpmlang bench world`` scores the reference
trajectories both ways in one run and reports the difference.

Length (~375 lines, over the project's ~300): the task and the particle physics of its score
(filling, settling, the servo, deciding particles); the physics serves this score alone, and
the constants it is tuned by sit beside the rule they implement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.tasks.base import Task

NUM_PARTICLES = 60
PARTICLE_RADIUS = 0.005
PARTICLE_MASS = 0.001
ABOVE_RIM = 0.01  # a particle heaped this far above A's rim still counts as inside
FILL_LIMIT = 0.6  # particles fill F at most this share of its cavity's depth
START_TILT_LIMIT = np.radians(20.0)  # F's axis at the start pose, from vertical

TIMESTEP = 1 / 240
SETTLE_S = 0.3  # particles settle in F, held upright
TRANSLATION_SPEED = 0.25  # m/s of F's centroid along the path
ROTATION_SPEED = np.pi / 2  # rad/s
MIN_MOTION_S = 0.5
HOLD_S = (0.1, 1.5)  # at the end pose: at least, at most (stops earlier once all are decided)
REST_SPEED = 0.02  # m/s: below this a particle is at rest
DECIDE_EVERY = 12  # steps between checks for decided particles
SOLVER_ITERATIONS = 5  # of Bullet's sequential-impulse solver (its default is 50)

CHECK_STEP = 0.005  # m per collision check along a pour (its path is mostly rotation)
CHECK_ANGLE = np.radians(2.0)
MAX_MOTION_S = 40.0  # simulated seconds of a pour's motion: 10 m at TRANSLATION_SPEED
_WAYPOINT_CHUNK = 1024  # the servo's targets are made this many at a time


@dataclass(frozen=True)
class PourPhysics:
    """How a pour trial spends its simulation (module docstring, "Speed").

    ``restitution`` makes particles bounce (0: they do not, the default). It was tried as a way
    to make a wide anchor refuse a pour from high (``studies/world_gate_levers.py``): at 0.3 and
    0.5 no reference moved by more than a point on validation scenes, so it stays 0.
    """

    particles: int = NUM_PARTICLES
    particle_radius: float = PARTICLE_RADIUS
    solver_iterations: int = SOLVER_ITERATIONS
    settle_once: bool = True  # settle the particles once per scene (else in every trial)
    early_stop: bool = True  # stop holding once every particle is at rest or decided
    remove_spilled: bool = True  # take particles on the table outside A out of the world
    min_hold_s: float = HOLD_S[0]
    restitution: float = 0.0  # of every contact of a particle (with F, A, the table or another)

    @classmethod
    def reference(cls, **changes) -> PourPhysics:
        """The slow settings the fast ones are measured against: Bullet's 20 solver iterations
        (the settings before world v2), every trial settling its own particles and holding
        for the full 1.5 s)."""
        fields = dict(solver_iterations=20, settle_once=False, early_stop=False, remove_spilled=False, min_hold_s=HOLD_S[1])
        return cls(**{**fields, **changes})


class Pour(Task):
    name = "pour"
    description = "pour the particles in F into A"
    skill = "pour.cpm"
    function_categories = ("mug", "pan", "bowl", "wine_glass")
    anchor_categories = ("bowl", "pot", "mug", "cup")

    def __init__(self, physics: PourPhysics | None = None):
        self.physics = physics or PourPhysics()

    def draw_params(self, rng: np.random.Generator) -> dict[str, float]:
        # The aim point: uniform in the disk of A's opening (radial towards F's side, lateral).
        reach, bearing = np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        return {
            "side_angle": float(rng.uniform(0, 2 * np.pi)),
            "tilt": float(np.radians(rng.uniform(60, 150))),
            "clearance": float(rng.uniform(0.005, 0.08)),
            "offset": float(reach * np.cos(bearing)),
            "lateral": float(reach * np.sin(bearing)),
            "aim": float(rng.uniform(0, 0.7)),
            "start_shift": float(rng.uniform(0, 0.12)),
            "start_bearing": float(rng.uniform(-np.pi / 2, np.pi / 2)),
            "start_rise": float(rng.uniform(0, 0.05)),
        }

    def expert_poses(self, scene, keyposes: int = 2, **params: float) -> np.ndarray:
        from cpmlang.sim.reference_poses import good_pour_poses

        return good_pour_poses(scene, keyposes=keyposes, **params)

    def summary(self, details: dict) -> str:
        if not details.get("start_upright", True):
            return f"(F starts tilted {details['start_tilt_deg']:.0f} degrees: spilled before the pour)"
        if details.get("interpenetration"):
            return super().summary(details)
        return f"({details['transferred']}/{details['particles']} particles into A, {details['spilled']} spilled)"

    def score(self, simulator, poses):
        from cpmlang.sim.bullet import session
        from cpmlang.sim.trials import RADIAL_SLACK, SUCCESS_SCORE, TrialResult

        poses = simulator.check_poses(poses)
        if simulator.anchor.cavity is None:
            raise CpmError("pour needs an anchor object with a cavity (a container)")
        if simulator.function.cavity is None:
            raise CpmError("pour needs a function object with a cavity (a container)")
        axis = simulator.function.cavity.moved(poses[0]).pose[:3, 2]
        tilt = float(np.arccos(np.clip(axis[2], -1.0, 1.0)))
        if tilt > START_TILT_LIMIT:
            details = {"start_upright": False, "start_tilt_deg": float(np.degrees(tilt)), "interpenetration": False}
            return TrialResult(0.0, False, details)
        with session() as sim:
            anchor, function = simulator.bodies(sim, function_mass=2.0)
            contact = simulator.first_contact(sim, anchor, function, poses, CHECK_STEP, CHECK_ANGLE)
            if contact is not None:
                return TrialResult(
                    0.0, False, {"interpenetration": True, "contact_fraction": float(contact), "start_upright": True}
                )
            settled = _settled_particles(simulator, self.physics, sim if not self.physics.settle_once else None)
            positions, held = _simulate(simulator, self.physics, sim, anchor, function, poses, settled)
        left = simulator.function.cavity.moved(poses[-1]).contains(positions, radial_margin=RADIAL_SLACK)
        # A particle still in F does not count even where F itself sits inside A's cavity.
        inside = simulator.anchor.cavity.contains(positions, radial_margin=RADIAL_SLACK, above_rim=ABOVE_RIM) & ~left
        score = 100.0 * inside.mean()
        details = {
            "interpenetration": False,
            "start_upright": True,
            "particles": len(inside),
            "transferred": int(inside.sum()),
            "left_in_function": int(left.sum()),
            "spilled": int((~inside & ~left).sum()),
            "fill": _fill(simulator, self.physics, settled),
            "hold_s": float(held),
        }
        return TrialResult(score, score >= SUCCESS_SCORE, details)


TASK = Pour()


def opening_is_narrow(anchor, function) -> bool:
    """Whether A's opening is no wider than F's: A's inner rim radius (the generator's
    ``info["inner_radius_top"]``) at most F's. ``anchor`` and ``function`` are generated
    objects or their :class:`~cpmlang.sim.bodies.ObjectModel`; world v2 draws about half of
    its pour candidates narrow (``cpmlang bench data``), and the gates report both strata."""
    return float(anchor.info["inner_radius_top"]) <= float(function.info["inner_radius_top"])


def _particle_starts(simulator, physics: PourPhysics) -> np.ndarray:
    """Up to ``physics.particles`` centres filling F's cavity from the floor up, no higher than
    :data:`FILL_LIMIT` of its depth (F as in the scene)."""
    cavity = simulator.function.cavity
    r = physics.particle_radius
    spacing = 2 * r + 0.001
    centres = []
    z = cavity.floor_height + r + 0.001
    layer = 0
    top = cavity.floor_height + FILL_LIMIT * (cavity.rim_height - cavity.floor_height)
    while len(centres) < physics.particles and z <= top - r:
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
    return cavity.world(np.array(centres[: physics.particles]))


def _new_world(sim, physics: PourPhysics):
    """Gravity, the time step and the solver of every pour simulation."""
    sim.setGravity(0, 0, -9.81)
    sim.setTimeStep(TIMESTEP)
    sim.setPhysicsEngineParameter(numSolverIterations=physics.solver_iterations)


def _add_particles(sim, physics: PourPhysics, positions: np.ndarray, collides_with: int) -> list[int]:
    p = sim.p
    shape = sim.createCollisionShape(p.GEOM_SPHERE, radius=physics.particle_radius)
    mass = PARTICLE_MASS * (physics.particle_radius / PARTICLE_RADIUS) ** 3
    bodies = []
    for position in positions:
        body = sim.createMultiBody(mass, shape, basePosition=np.asarray(position).tolist())
        sim.changeDynamics(body, -1, lateralFriction=0.3, rollingFriction=1e-4, restitution=np.sqrt(physics.restitution))
        sim.setCollisionFilterGroupMask(body, -1, _PARTICLES, collides_with)
        bodies.append(body)
    return bodies


# Collision groups: F touches only the particles, so A and the table cannot disturb the servo
# (F-A contact was already ruled out along the whole path).
_PARTICLES, _FUNCTION, _ANCHOR, _TABLE, _EVERYTHING = 1, 2, 4, 8, 15


def _settled_particles(simulator, physics: PourPhysics, sim=None) -> np.ndarray:
    """The particles (n, 3) settled in F standing as in the scene (F's scene frame).

    With ``physics.settle_once`` they are simulated once per scene in a world of their own and
    kept on the simulator (``simulator.cache``); otherwise in ``sim``, the trial's own world.
    """
    from cpmlang.sim.bullet import session

    key = ("pour_settled", physics.particles, physics.particle_radius, physics.solver_iterations)
    if physics.settle_once and key in simulator.cache:
        return simulator.cache[key]

    def settle(world) -> np.ndarray:
        _new_world(world, physics)
        function = simulator.function_body(world, 0.0, simulator.body_pose(np.eye(4)))
        world.setCollisionFilterGroupMask(function, -1, _FUNCTION, _PARTICLES)
        particles = _add_particles(world, physics, _particle_starts(simulator, physics), _FUNCTION | _PARTICLES)
        for _ in range(int(SETTLE_S / TIMESTEP)):
            world.stepSimulation()
        positions = np.array([world.getBasePositionAndOrientation(b)[0] for b in particles])
        world.removeBody(function)
        for body in particles:
            world.removeBody(body)
        return positions

    if sim is not None:
        return settle(sim)
    with session() as own:
        settled = settle(own)
    simulator.cache[key] = settled
    return settled


def _fill(simulator, physics: PourPhysics, settled: np.ndarray) -> float:
    """Height of the settled particles' top in F's cavity, as a share of its depth."""
    cavity = simulator.function.cavity
    z = cavity.local(settled)[:, 2].max() + physics.particle_radius
    return float(np.clip((z - cavity.floor_height) / (cavity.rim_height - cavity.floor_height), 0.0, 1.0))


def _motion_fractions(body_poses: list[np.ndarray]) -> np.ndarray:
    """The path fractions of the motion's physics steps (after the start): each segment between
    key poses takes as long as its travel at TRANSLATION_SPEED or its turn at ROTATION_SPEED
    needs, the whole motion within [MIN_MOTION_S, MAX_MOTION_S]."""
    from scipy.spatial.transform import Rotation

    from cpmlang.sim.trials import segment_fractions

    pairs = list(zip(body_poses[:-1], body_poses[1:]))
    needs = np.array(
        [
            max(
                np.linalg.norm(b[:3, 3] - a[:3, 3]) / TRANSLATION_SPEED,
                Rotation.from_matrix(b[:3, :3] @ a[:3, :3].T).magnitude() / ROTATION_SPEED,
            )
            for a, b in pairs
        ]
    )
    duration = min(max(needs.sum(), MIN_MOTION_S), MAX_MOTION_S)
    motion_steps = int(np.ceil(duration / TIMESTEP))
    shares = needs / needs.sum() if needs.sum() > 0 else np.full(len(pairs), 1 / len(pairs))
    return segment_fractions(np.maximum(1, np.round(motion_steps * shares)).astype(int))[1:]


def _simulate(simulator, physics: PourPhysics, sim, anchor, function, poses, settled) -> tuple[np.ndarray, float]:
    """Run the physics; returns the particles' final positions (n, 3) and the hold time."""
    from cpmlang.geometry.poses import transform_points

    p = sim.p
    _new_world(sim, physics)
    table = sim.createMultiBody(0, sim.createCollisionShape(p.GEOM_PLANE))
    for body, group in [(function, _FUNCTION), (anchor, _ANCHOR), (table, _TABLE)]:
        sim.setCollisionFilterGroupMask(body, -1, group, _PARTICLES)
    sim.changeDynamics(table, -1, lateralFriction=0.5, restitution=0.0)
    if physics.restitution:  # Bullet multiplies the two bodies' restitutions
        for body in (function, anchor, table):
            sim.changeDynamics(body, -1, restitution=float(np.sqrt(physics.restitution)))
    start_pose, end_pose = simulator.body_pose(poses[0]), simulator.body_pose(poses[-1])
    sim.set_pose(function, start_pose)
    particles = _add_particles(sim, physics, transform_points(poses[0], settled), _EVERYTHING)
    final = np.full((len(particles), 3), np.nan)  # positions of particles taken out of the world
    active = list(range(len(particles)))
    judge = _Judge(simulator, physics.particle_radius)

    def step(count: int, holding: bool) -> bool:
        """One physics step; every DECIDE_EVERY-th, take out spilled particles, and while
        ``holding`` tell whether every remaining particle is at rest or decided."""
        sim.stepSimulation()
        if count % DECIDE_EVERY:
            return False
        ids = [particles[i] for i in active]
        states = [sim.getBasePositionAndOrientation(b)[0] for b in ids]
        positions = np.array(states)
        if physics.remove_spilled:
            spilled = judge.on_table(positions)
            for k in np.flatnonzero(spilled)[::-1]:
                index = active.pop(int(k))
                final[index] = positions[k]
                sim.removeBody(particles[index])
            positions = positions[~spilled]
            ids = [particles[i] for i in active]
        if not (holding and physics.early_stop):
            return False
        speeds = np.array([np.linalg.norm(sim.getBaseVelocity(b)[0]) for b in ids]) if ids else np.zeros(0)
        return bool(np.all((speeds < REST_SPEED) | judge.deep_in_anchor(positions)))

    fractions = _motion_fractions([simulator.body_pose(pose) for pose in poses])
    count = 0
    for first in range(0, len(fractions), _WAYPOINT_CHUNK):  # a bounded number of targets in memory
        for waypoint in simulator.waypoints(poses, fractions[first : first + _WAYPOINT_CHUNK]):
            _servo(sim, function, simulator.body_pose(waypoint))
            count += 1
            step(count, holding=False)
    held = 0
    min_hold, max_hold = int(round(physics.min_hold_s / TIMESTEP)), int(round(HOLD_S[1] / TIMESTEP))
    while held < max_hold:
        _servo(sim, function, end_pose)
        held += 1
        count += 1
        if step(count, holding=True) and held >= min_hold:
            break
    for index in active:
        final[index] = sim.getBasePositionAndOrientation(particles[index])[0]
    return final, held * TIMESTEP


class _Judge:
    """Which particles are decided: on the table outside A (spilled for good), or deep in A."""

    def __init__(self, simulator, particle_radius: float):
        self.radius = particle_radius
        self.cavity = simulator.anchor.cavity
        vertices = simulator.anchor.vertices
        self.footprint_centre = vertices[:, :2].mean(axis=0)
        self.footprint_radius = float(np.linalg.norm(vertices[:, :2] - self.footprint_centre, axis=1).max())
        self.table = float(vertices[:, 2].min())

    def on_table(self, positions: np.ndarray) -> np.ndarray:
        if not len(positions):
            return np.zeros(0, bool)
        low = positions[:, 2] < self.table + 3 * self.radius
        away = np.linalg.norm(positions[:, :2] - self.footprint_centre, axis=1) > self.footprint_radius + 2 * self.radius
        return low & away

    def deep_in_anchor(self, positions: np.ndarray) -> np.ndarray:
        """Inside A's cavity at least two particle diameters below its rim."""
        if not len(positions):
            return np.zeros(0, bool)
        local = self.cavity.local(positions)
        below = local[:, 2] <= self.cavity.rim_height - 4 * self.radius
        return below & self.cavity.contains(positions)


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
