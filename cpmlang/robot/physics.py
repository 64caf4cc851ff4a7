"""The physics of an execution: the arm follows its joint path and holds F.

:func:`run_physics` builds a dynamic world (the table, A static, F a dynamic body of
:data:`MASS` kg at its observed pose, the Panda at its base) and drives the arm's joints by
position control (gain :data:`POSITION_GAIN`) along the plan's segments, no joint faster than
:data:`JOINT_SPEED`. F is held where it was observed until the fingers start to close (a
scene's placement is not exactly Bullet's rest; a round handle would roll away). At the grasp
the arm first settles (:data:`SETTLED`), then the fingers (coupled, as the Panda's are) close
with :data:`~cpmlang.robot.arm.FINGER_FORCE` each, centre F, and hold it by friction
(:data:`FRICTION`, with :data:`PAD_TORSION` of torsional friction); ``hold="constraint"`` is the
stated fallback that welds F to the hand once closed. On the robot benchmark's development
scenes neither more torsional friction nor softer finger contacts changed how often F slipped.

While it runs it watches for what ends an execution early: the gripper closing on nothing
(``dropped``), F moving in the hand by more than :data:`SLIP_DISTANCE` or turning more than
:data:`SLIP_ANGLE` (``slipped``: smaller drift is kept and shows in F's executed poses and so in
the score), and the arm touching A (``collision``). F moved that far in the hand while it
touches A or another object that stays, or did within :data:`PRESS_WINDOW`, is a ``collision``
too: the trajectory took F into that object and the arm pushed it through the fingers. On the
robot benchmark's development scenes that was 9 of the 16 samples that had "slipped", each a
sampled path or end pose that put F 2-27 mm into A. It returns F's executed key poses: where F
really was when the arm reached the trajectory's start and end.

A video (``video=``) is rendered by PyBullet's TinyRenderer every :data:`VIDEO_EVERY` steps,
A and F drawn from their meshes, and written whatever the outcome: a GIF with Pillow, or any
format imageio writes when it is installed.
"""

from __future__ import annotations

import numpy as np

from cpmlang.geometry.poses import quaternion_xyzw, rotation_angle
from cpmlang.robot.arm import ARM_JOINTS, FINGER_FORCE, FINGER_JOINTS, FINGER_LINKS, GRASP_LINK, HAND_LINK, Panda
from cpmlang.robot.motion import FILE_WAYPOINTS, MotionPlan, PlanFailure
from cpmlang.robot.planning import CHECK_RESOLUTION, interpolate_joints

__all__ = ["run_physics", "MASS"]

MASS = {"container": 0.3, "tool": 0.1}  # kg of F, by kind
FRICTION = 1.0  # between the fingers and F
# Torsional friction (m) of a finger pad, the torque it resists per newton of grip: a point
# contact would let F pivot about the closing axis.
PAD_TORSION = 0.05
JOINT_SPEED = 1.0  # rad/s of the fastest joint
ARM_FORCES = [87.0] * 4 + [12.0] * 3  # N m: the Panda's joint torque limits
POSITION_GAIN = 0.5  # of PyBullet's position servo (its default 0.1 lags a loaded arm by ~5 mm)
TIMESTEP = 1 / 240
CLOSE_S = 0.4  # s the fingers take to close and settle
SETTLE_S = 1.0  # s at most the arm is given to settle on the grasp before the fingers close
SETTLED = 0.002  # rad from the grasp's joint angles
# F lost from the grasp (smaller drift shows in F's executed poses, so in the score).
SLIP_DISTANCE = 0.03  # m
SLIP_ANGLE = np.radians(20.0)
ARM_PENETRATION = 1e-3  # m: deeper contact of the arm with A is a collision
PRESS_WINDOW = 0.5  # s: F lost from the hand this soon after touching A was pushed out by A
VIDEO_EVERY = 12  # physics steps between video frames: 20 frames per simulated second
VIDEO_SIZE = (320, 240)


def _densify(path: np.ndarray) -> np.ndarray:
    if len(path) < 2:
        return path
    return np.concatenate([interpolate_joints(a, b)[:-1] for a, b in zip(path[:-1], path[1:])] + [path[-1:]])


class _Run:
    """One physics run of a plan (module docstring)."""

    def __init__(self, sim, simulator, plan: MotionPlan, base: np.ndarray, kind: str, video: str | None):
        self.sim, self.plan = sim, plan
        sim.setGravity(0, 0, -9.81)
        sim.setTimeStep(TIMESTEP)
        table = sim.createMultiBody(0, sim.createCollisionShape(sim.p.GEOM_PLANE))
        sim.changeDynamics(table, -1, lateralFriction=0.5)
        self.anchor, self.function = simulator.bodies(sim, function_mass=MASS[kind])
        self.extras = simulator.extra_bodies(sim)  # the other objects that stay: static, in the arm's and F's way
        self.observed = simulator.body_pose(np.eye(4))
        sim.set_pose(self.function, self.observed)
        # Bullet multiplies the two bodies' coefficients: F's are 1, so the fingers' are the pair's.
        sim.changeDynamics(self.function, -1, lateralFriction=1.0, spinningFriction=1.0, frictionAnchor=True)
        # F stays where it was observed until the fingers start to close on it: a scene's
        # placement is not exactly Bullet's resting pose, and a round handle would roll away
        # before the grasp (the plan checked that nothing but the fingers touches F before it).
        position, orientation = self.observed[:3, 3].tolist(), quaternion_xyzw(self.observed[:3, :3])
        self.resting = sim.createConstraint(
            self.function, -1, -1, -1, sim.p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], position, [0, 0, 0, 1], orientation
        )
        self.arm = Panda(sim, base)
        # The Panda's fingers are coupled (one motor and a rack): without the coupling an object
        # squeezed between them is pushed to one side as the arm moves.
        body = self.arm.body
        gear = sim.createConstraint(
            body, FINGER_JOINTS[0], body, FINGER_JOINTS[1], sim.p.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0]
        )
        sim.changeConstraint(gear, gearRatio=-1, erp=0.1, maxForce=50)
        for link in (*FINGER_LINKS, HAND_LINK):
            sim.changeDynamics(body, link, lateralFriction=FRICTION, spinningFriction=PAD_TORSION, frictionAnchor=True)
        self.recorder = _Recorder(sim, simulator, self.function) if video else None
        self.steps = 0
        self.in_hand = None
        self.drift = [0.0, 0.0]  # the most F moved (m) and turned (rad) in the hand
        self.obstacles = {self.anchor: "A", **{body: role for role, body in self.extras.items()}}
        self.pressed: tuple[int, str] | None = None  # (physics step, what) F last touched

    def step(self, count: int = 1) -> None:
        for _ in range(count):
            self.sim.stepSimulation()
            self.steps += 1
            if self.recorder is not None and self.steps % VIDEO_EVERY == 0:
                self.recorder.frame()

    def drive(self, q: np.ndarray, fingers: float | None) -> None:
        sim, body = self.sim, self.arm.body
        sim.setJointMotorControlArray(
            body,
            list(ARM_JOINTS),
            sim.p.POSITION_CONTROL,
            targetPositions=list(map(float, q)),
            forces=ARM_FORCES,
            positionGains=[POSITION_GAIN] * len(ARM_JOINTS),
        )
        if fingers is not None:
            targets, forces = [fingers / 2] * 2, [FINGER_FORCE] * 2
            sim.setJointMotorControlArray(
                body, list(FINGER_JOINTS), sim.p.POSITION_CONTROL, targetPositions=targets, forces=forces
            )

    def follow(self, path: np.ndarray, fingers: float | None, watch=None) -> None:
        """Drive the arm through ``path`` (n, 7); ``watch(fraction)`` after each target."""
        dense = _densify(path)
        steps = max(1, int(np.ceil(CHECK_RESOLUTION / JOINT_SPEED / TIMESTEP)))
        for k, q in enumerate(dense):
            self.drive(q, fingers)
            self.step(steps)
            if watch is not None:
                watch(k / max(1, len(dense) - 1))

    def settle(self, q: np.ndarray, fingers: float | None) -> None:
        """Hold the target ``q`` until the joints are within :data:`SETTLED` of it (position
        control lags under gravity), at most :data:`SETTLE_S`."""
        for _ in range(int(SETTLE_S / TIMESTEP / 4)):
            if np.max(np.abs(self.arm.joints() - q)) < SETTLED:
                return
            self.drive(q, fingers)
            self.step(4)

    def close(self) -> None:
        self.settle(self.plan.approach[-1], self.plan.grasp.opening)
        # F is free once the fingers start to close: the first pad to touch pushes it towards
        # the other, as coupled fingers centre what they grasp.
        self.sim.removeConstraint(self.resting)
        self.drive(self.plan.approach[-1], 0.0)
        self.step(int(CLOSE_S / TIMESTEP))
        if sum(self.sim.getJointState(self.arm.body, j)[0] for j in FINGER_JOINTS) < 1e-3:
            raise PlanFailure("dropped", "the gripper closed on nothing")
        self.in_hand = np.linalg.inv(self.arm.tool_pose()) @ self.sim.get_pose(self.function)

    def weld(self) -> None:
        relative = self.in_hand
        self.sim.createConstraint(
            self.arm.body, GRASP_LINK, self.function, -1, self.sim.p.JOINT_FIXED, [0, 0, 0],
            relative[:3, 3].tolist(), [0, 0, 0], quaternion_xyzw(relative[:3, :3]), [0, 0, 0, 1],
        )  # fmt: skip

    def check(self, where: str, waypoint: int | None = None) -> None:
        """Slip of F in the hand, and contact of the arm with A (module docstring)."""
        now = np.linalg.inv(self.arm.tool_pose()) @ self.sim.get_pose(self.function)
        moved = float(np.linalg.norm(now[:3, 3] - self.in_hand[:3, 3]))
        turned = float(rotation_angle(now[:3, :3], self.in_hand[:3, :3]))
        self.drift = [max(self.drift[0], moved), max(self.drift[1], turned)]
        for body, what in self.obstacles.items():
            if self.sim.getContactPoints(self.function, body):
                self.pressed = (self.steps, what)
        if moved > SLIP_DISTANCE or turned > SLIP_ANGLE:
            lost = f"F moved {100 * moved:.1f} cm and turned {np.degrees(turned):.0f} degrees in the hand"
            if self.pressed is not None and (self.steps - self.pressed[0]) * TIMESTEP <= PRESS_WINDOW:
                raise PlanFailure("collision", f"{where}: F, held, pressed on {self.pressed[1]}: {lost}", waypoint)
            raise PlanFailure("slipped", f"{where}: {lost}", waypoint)
        for contact in self.sim.getContactPoints(self.arm.body, self.anchor):
            if contact[8] < -ARM_PENETRATION:
                raise PlanFailure("collision", f"{where}: the arm ({self.arm.link_name(contact[3])}) collides with A", waypoint)

    def executed_pose(self) -> np.ndarray:
        """F's trajectory transform now (docs/formats.md, Poses)."""
        return self.sim.get_pose(self.function) @ np.linalg.inv(self.observed)

    def run(self, hold: str) -> tuple[np.ndarray, dict]:
        plan = self.plan
        self.arm.set_joints(plan.approach[0], plan.grasp.opening)
        self.follow(plan.approach, plan.grasp.opening)
        self.close()
        if hold == "constraint":
            self.weld()
        self.follow(plan.lift, 0.0, lambda f: self.check("lifting F"))
        self.follow(plan.transfer, 0.0, lambda f: self.check("moving to the start"))
        start = self.executed_pose()
        numbers = plan.waypoint_numbers
        # A middle key pose k is file waypoint k * (FILE_WAYPOINTS - 1): F's pose is taken there.
        per_segment = FILE_WAYPOINTS - 1
        middles = {k * per_segment: None for k in range(1, int(round(numbers[-1] / per_segment)))}

        def along(fraction: float) -> None:
            waypoint = int(numbers[int(round(fraction * (len(numbers) - 1)))])
            self.check(f"at waypoint {waypoint}", waypoint)
            for number, pose in middles.items():
                if pose is None and waypoint >= number:
                    middles[number] = self.executed_pose()

        self.follow(plan.trajectory, 0.0, along)
        details = {
            "physics_steps": self.steps,
            "hold": hold,
            "slip_cm": round(100 * self.drift[0], 2),
            "slip_deg": round(float(np.degrees(self.drift[1])), 1),
        }
        return np.stack([start, *middles.values(), self.executed_pose()]), details


def run_physics(simulator, plan: MotionPlan, base: np.ndarray, kind: str, hold: str, video: str | None = None):
    """Execute ``plan`` in physics (module docstring): F's executed key poses (N, 4, 4) and a
    dict of what happened; a :class:`~cpmlang.robot.motion.PlanFailure` if it ended early.
    The video, when asked for, is written whatever the outcome."""
    from cpmlang.sim.bullet import session

    with session() as sim:
        run = _Run(sim, simulator, plan, base, kind, video)
        try:
            poses, details = run.run(hold)
            return poses, {**details, "video_frames": len(run.recorder.frames) if run.recorder else 0}
        finally:
            if run.recorder is not None:
                write_video(run.recorder.frames, video)


class _Recorder:
    """Frames of the run from a fixed camera looking at the objects."""

    def __init__(self, sim, simulator, function: int):
        self.sim, self.function, self.frames = sim, function, []
        _mesh_visual(sim, simulator.anchor.vertices, simulator.anchor.faces, [0.8, 0.5, 0.3, 1])
        for extra in simulator.extras.values():
            _mesh_visual(sim, extra.vertices, extra.faces, [0.6, 0.6, 0.6, 1])
        self.visual = _mesh_visual(
            sim, simulator.function.vertices - simulator.centre, simulator.function.faces, [0.3, 0.5, 0.9, 1]
        )
        centre = np.concatenate([simulator.anchor.vertices, simulator.function.vertices]).mean(axis=0)
        eye = centre + np.array([0.45, -0.55, 0.4])
        self.view = sim.computeViewMatrix(
            cameraEyePosition=eye.tolist(), cameraTargetPosition=centre.tolist(), cameraUpVector=[0, 0, 1]
        )
        self.projection = sim.computeProjectionMatrixFOV(fov=50, aspect=VIDEO_SIZE[0] / VIDEO_SIZE[1], nearVal=0.05, farVal=5.0)

    def frame(self) -> None:
        self.sim.set_pose(self.visual, self.sim.get_pose(self.function))
        width, height = VIDEO_SIZE
        image = self.sim.getCameraImage(width, height, self.view, self.projection, renderer=self.sim.p.ER_TINY_RENDERER)[2]
        self.frames.append(np.reshape(np.asarray(image, np.uint8), (height, width, 4))[:, :, :3])


def _mesh_visual(sim, vertices: np.ndarray, faces: np.ndarray, colour) -> int:
    """A body that is only seen (no collision shape), drawn from a mesh."""
    shape = sim.createVisualShape(
        sim.p.GEOM_MESH,
        vertices=np.asarray(vertices, float).tolist(),
        indices=np.asarray(faces, int).ravel().tolist(),
        rgbaColor=colour,
    )
    return sim.createMultiBody(0, baseVisualShapeIndex=shape)


def write_video(frames: list[np.ndarray], path: str) -> None:
    """Write frames (h, w, 3) uint8 as a video: GIF with Pillow, other formats with imageio."""
    from pathlib import Path

    from cpmlang.errors import CpmError

    target = Path(path)
    if not frames:
        raise CpmError(f"{path}: no video frames were recorded")
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(f".{target.name}.part{target.suffix}")
    if target.suffix.lower() == ".gif":
        from PIL import Image

        images = [Image.fromarray(frame) for frame in frames]
        milliseconds = int(1000 * VIDEO_EVERY * TIMESTEP)
        images[0].save(temporary, format="GIF", save_all=True, append_images=images[1:], duration=milliseconds, loop=0)
    else:
        try:
            import imageio.v3 as imageio
        except ImportError:
            raise CpmError(
                f"{path}: a {target.suffix} video needs imageio (pip install 'imageio[ffmpeg]'); a .gif needs nothing more"
            ) from None
        imageio.imwrite(temporary, np.stack(frames), fps=round(1 / (VIDEO_EVERY * TIMESTEP)))
    temporary.replace(target)
