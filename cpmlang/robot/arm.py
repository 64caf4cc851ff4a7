"""The Franka Panda of ``pybullet_data``: its joints, inverse kinematics and collision queries.

The arm is loaded into a :class:`~cpmlang.sim.bullet.Session` at a base pose on the table
(``z = 0``). Its tool frame is ``panda_grasptarget`` (:data:`GRASP_LINK`): z is the approach
direction (from the hand towards the fingertips), y the direction the fingers close along, and
its origin sits between the finger pads, about 1 cm above their tips.

Inverse kinematics is PyBullet's damped least squares with null-space control
(``calculateInverseKinematics`` with joint limits and rest poses), iterated from the previous
waypoint's solution and refined until the tool frame is within :data:`IK_POSITION_TOLERANCE`
and :data:`IK_ANGLE_TOLERANCE` of its target (:meth:`Panda.solve`). Starting each waypoint from
the last one and using it as the rest pose keeps consecutive solutions on one branch; a jump of
more than :data:`MAX_JOINT_STEP` between waypoints counts as unreachable (the arm would have to
flip). A pose far from any known solution (:meth:`Panda.solve_from_afar`) falls back on ikpy's
optimiser when PyBullet's fails from every start: measured on 200 reachable targets
(``studies/ik_solvers.py``, ``results/robot-ik.md``), each is best at its own case.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from cpmlang.geometry.poses import pose_from, quaternion_xyzw, rotation_angle

__all__ = ["Panda", "ikpy_chain", "HOME", "MAX_OPENING", "GRASP_LINK", "HAND_LINK", "FINGER_LINKS", "ARM_JOINTS"]

PANDA_URDF = "franka_panda/panda.urdf"
ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
FINGER_LINKS = (9, 10)
HAND_LINK = 8
GRASP_LINK = 11
HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])  # the arm's ready pose
MAX_OPENING = 0.08  # m between the finger pads, fully open
# N per finger closed on an object: the URDF's effort limit. The Panda's own 70 N squeezed light
# tools out of the grip in Bullet's solver (on the robot benchmark's development scenes, 3 of 9
# tools slipped at 70 N and 1 at 20 N).
FINGER_FORCE = 20.0

IK_POSITION_TOLERANCE = 0.003  # m
IK_ANGLE_TOLERANCE = np.radians(2.0)
IK_ROUNDS = 8  # refinements of PyBullet's solution from the pose it reached
MAX_JOINT_STEP = 0.6  # rad: a larger change of any joint between consecutive waypoints is a flip
COLLISION_TOLERANCE = 1e-3  # m of penetration that still counts as touching (margin-0 EPA round-off)


class Panda:
    """One Panda in ``sim`` with its base at ``base_pose`` (4, 4) on the table.

    Args:
        sim: a :class:`~cpmlang.sim.bullet.Session`.
        base_pose: world pose of the arm's base (its z axis up).
    """

    def __init__(self, sim, base_pose: np.ndarray):
        import pybullet_data

        self.sim = sim
        self.base_pose = np.asarray(base_pose, np.float64)
        sim.setAdditionalSearchPath(pybullet_data.getDataPath())
        from cpmlang.sim.bullet import quiet

        with quiet():
            self.body = sim.loadURDF(
                PANDA_URDF,
                basePosition=self.base_pose[:3, 3].tolist(),
                baseOrientation=quaternion_xyzw(self.base_pose[:3, :3]),
                useFixedBase=True,
            )
        # PyBullet places a base by its centre of mass, not by its link frame: the fixed offset
        # between the two, so that :meth:`move_base` can put the link frame where it is asked.
        self._inertial_offset = np.linalg.inv(self.base_pose) @ sim.get_pose(self.body)
        info = [sim.getJointInfo(self.body, j) for j in ARM_JOINTS]
        self.lower = np.array([i[8] for i in info])
        self.upper = np.array([i[9] for i in info])
        self.max_velocity = np.array([i[11] for i in info])
        self.links = tuple(range(-1, sim.getNumJoints(self.body)))
        # Link pairs that may touch without it being a collision: neighbours in the chain, the
        # hand and its fingers, and the last links of the wrist (the Panda's own SRDF allows these).
        adjacent = {(a, a + 1) for a in range(-1, 11)} | {(7, 9), (7, 10), (8, 10), (9, 10), (6, 8), (5, 7), (6, 9), (6, 10)}
        self._self_pairs = [
            (a, b) for a, b in combinations([-1, 0, 1, 2, 3, 4, 5, 6, 8, 9, 10], 2) if (a, b) not in adjacent and b - a > 1
        ]
        self.set_joints(HOME, MAX_OPENING)

    # -- state ----------------------------------------------------------------------------------

    def move_base(self, base_pose: np.ndarray) -> None:
        """Put the arm's base (its link frame) at ``base_pose`` (4, 4)."""
        self.base_pose = np.asarray(base_pose, np.float64)
        self.sim.set_pose(self.body, self.base_pose @ self._inertial_offset)

    def set_joints(self, q: np.ndarray, opening: float | None = None) -> None:
        """Put the arm at joint angles ``q`` (7,) and the fingers ``opening`` m apart (kinematic)."""
        for joint, angle in zip(ARM_JOINTS, q):
            self.sim.resetJointState(self.body, joint, float(angle))
        if opening is not None:
            for joint in FINGER_JOINTS:
                self.sim.resetJointState(self.body, joint, float(opening) / 2)

    def joints(self) -> np.ndarray:
        return np.array([self.sim.getJointState(self.body, j)[0] for j in ARM_JOINTS])

    def tool_pose(self) -> np.ndarray:
        """World pose (4, 4) of the tool frame at the current joint angles."""
        state = self.sim.getLinkState(self.body, GRASP_LINK, computeForwardKinematics=True)
        rotation = np.reshape(self.sim.p.getMatrixFromQuaternion(state[5]), (3, 3))
        return pose_from(rotation, np.array(state[4]))

    def within_limits(self, q: np.ndarray) -> bool:
        return bool(np.all(q >= self.lower - 1e-9) and np.all(q <= self.upper + 1e-9))

    # -- inverse kinematics ---------------------------------------------------------------------

    def solve(self, target: np.ndarray, seed: np.ndarray) -> np.ndarray | None:
        """Joint angles (7,) that put the tool frame at ``target`` (4, 4), starting from and
        resting near ``seed`` (7,); None when no solution within the tolerances and the limits
        is found. Leaves the arm at the solution (or wherever the search ended)."""
        position, orientation = target[:3, 3].tolist(), quaternion_xyzw(target[:3, :3])
        ranges = (self.upper - self.lower).tolist()
        q = np.clip(np.asarray(seed, np.float64), self.lower, self.upper)
        self.set_joints(q)
        for _ in range(IK_ROUNDS):
            solution = self.sim.calculateInverseKinematics(
                self.body,
                GRASP_LINK,
                position,
                orientation,
                lowerLimits=self.lower.tolist(),
                upperLimits=self.upper.tolist(),
                jointRanges=ranges,
                restPoses=np.asarray(seed).tolist(),
                maxNumIterations=50,
                residualThreshold=1e-6,
            )
            q = np.clip(np.array(solution[:7]), self.lower, self.upper)
            self.set_joints(q)
            if self.pose_error(target) is None:
                return q
        return None

    def solve_from_afar(self, target: np.ndarray, seeds) -> np.ndarray | None:
        """Joint angles for a target far from any known solution (a grasp, a trajectory's first
        pose): :meth:`solve` from each of ``seeds`` in turn, then ikpy's optimiser over the same
        URDF from the first seed (results/robot-ik.md: from afar PyBullet's solver succeeds on
        69% of reachable targets with three starts, ikpy's on 98% at five times the cost; near
        the last solution both always succeed and PyBullet's is twelve times faster)."""
        for seed in seeds:
            q = self.solve(target, seed)
            if q is not None:
                return q
        chain, revolute = ikpy_chain()
        initial = np.zeros(len(chain.links))
        initial[revolute] = seeds[0]
        local = np.linalg.inv(self.base_pose) @ target
        solution = chain.inverse_kinematics(local[:3, 3], local[:3, :3], orientation_mode="all", initial_position=initial)
        q = np.asarray(solution)[revolute]
        if not self.within_limits(q):
            return None
        self.set_joints(q)
        return q if self.pose_error(target) is None else None

    def pose_error(self, target: np.ndarray) -> tuple[float, float] | None:
        """(position m, angle rad) by which the tool frame misses ``target``; None within tolerance."""
        reached = self.tool_pose()
        distance = float(np.linalg.norm(reached[:3, 3] - target[:3, 3]))
        angle = float(rotation_angle(reached[:3, :3], target[:3, :3]))
        if distance <= IK_POSITION_TOLERANCE and angle <= IK_ANGLE_TOLERANCE:
            return None
        return distance, angle

    # -- collisions -----------------------------------------------------------------------------

    def touches(self, other: int, links=None, tolerance: float = COLLISION_TOLERANCE) -> int | None:
        """The first of the arm's ``links`` (default all) that penetrates body ``other`` deeper
        than ``tolerance`` at the current state, or None."""
        for link in self.links if links is None else links:
            for contact in self.sim.getClosestPoints(self.body, other, 0.0, linkIndexA=link):
                if contact[8] < -tolerance:
                    return link
        return None

    def self_collision(self) -> tuple[int, int] | None:
        """A pair of non-adjacent links of the arm that penetrate each other, or None."""
        for a, b in self._self_pairs:
            for contact in self.sim.getClosestPoints(self.body, self.body, 0.0, linkIndexA=a, linkIndexB=b):
                if contact[8] < -COLLISION_TOLERANCE:
                    return a, b
        return None

    def link_name(self, link: int) -> str:
        if link == -1:
            return "panda_link0"
        return self.sim.getJointInfo(self.body, link)[12].decode()


_IKPY_CHAIN = None


def ikpy_chain():
    """ikpy's chain of the Panda from its base to the tool frame (built once), and the indices
    of its seven revolute joints among the chain's links."""
    global _IKPY_CHAIN
    if _IKPY_CHAIN is None:
        import warnings

        import pybullet_data
        from ikpy.chain import Chain

        urdf = f"{pybullet_data.getDataPath()}/{PANDA_URDF}"
        elements = ["panda_link0"]  # the branch to the tool frame, not to a finger: links and joints in turn
        for k in range(1, 8):
            elements += [f"panda_joint{k}", f"panda_link{k}"]
        elements += [
            "panda_joint8",
            "panda_link8",
            "panda_hand_joint",
            "panda_hand",
            "panda_grasptarget_hand",
            "panda_grasptarget",
        ]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ikpy warns about the fixed joints of the chain
            links = Chain.from_urdf_file(urdf, base_elements=elements).links
            mask = [link.joint_type == "revolute" for link in links]
            chain = Chain.from_urdf_file(urdf, base_elements=elements, active_links_mask=mask)
        _IKPY_CHAIN = (chain, [i for i, active in enumerate(mask) if active])
    return _IKPY_CHAIN


def base_pose_facing(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """A base pose on the table at ``position`` (x, y) whose x axis points at ``target`` (x, y)."""
    forward = np.array([target[0] - position[0], target[1] - position[1], 0.0])
    forward /= max(np.linalg.norm(forward), 1e-9)
    rotation = np.column_stack([forward, np.cross([0.0, 0.0, 1.0], forward), [0.0, 0.0, 1.0]])
    return pose_from(rotation, np.array([position[0], position[1], 0.0]))
