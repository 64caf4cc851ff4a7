"""The simulated Panda: grasps by the part rule, reachable and unreachable trajectories,
deterministic executions, the ``execute`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpmlang.geometry.poses import pose_from


@pytest.fixture(scope="module")
def pour_case():
    from cpmlang.bench.world import reference_poses
    from cpmlang.sim import make_scene
    from cpmlang.tasks import get_task

    scene = make_scene("mug", "bowl", 0)
    return scene, reference_poses(get_task("pour"), scene, 0)


@pytest.fixture(scope="module")
def pour_execution(pour_case):
    from cpmlang.robot import execute_trajectory

    scene, poses = pour_case
    return execute_trajectory(scene, poses, "pour", seed=0)


def test_a_reachable_pour_executes_and_is_scored(pour_case, pour_execution):
    result = pour_execution
    assert result.outcome == "executed", result.summary()
    assert 0.0 <= result.score <= 100.0 and result.teleported_score is not None
    assert result.grasp["part"] in ("handle", "body", "rim")
    # F went where the trajectory asked, as held by the arm (within the slip limit).
    achieved = np.array(result.details["executed_poses"])
    _, poses = pour_case
    from cpmlang.sim import TaskSimulator

    centre = TaskSimulator(pour_case[0]).centre
    for planned, reached in zip(poses, achieved):
        a = planned[:3, :3] @ centre + planned[:3, 3]
        b = reached[:3, :3] @ centre + reached[:3, 3]
        assert np.linalg.norm(a - b) < 0.03


def test_the_same_seed_gives_the_same_execution(pour_case, pour_execution):
    from cpmlang.robot import execute_trajectory

    scene, poses = pour_case
    again = execute_trajectory(scene, poses, "pour", seed=0)
    first, second = pour_execution.to_dict(), again.to_dict()
    first.pop("seconds"), second.pop("seconds"), first.pop("cpu_seconds"), second.pop("cpu_seconds")
    assert first == second
    assert set(again.cpu_seconds) == set(again.seconds) == {"planning", "physics", "scoring"}
    assert 0 < sum(again.cpu_seconds.values())


def test_an_unreachable_trajectory_names_its_waypoint(pour_case):
    from cpmlang.robot import execute_trajectory
    from cpmlang.robot.arm import base_pose_facing

    scene, poses = pour_case
    far = poses.copy()
    far[1] = pose_from(np.eye(3), [1.4, 0.0, 0.3]) @ poses[0]  # the end 1.4 m away, within the travel limit
    base = base_pose_facing(np.array([0.0, -0.55]), scene.anchor.centroid[:2])
    result = execute_trajectory(scene, far, "pour", base=base)
    assert result.outcome == "unreachable", result.summary()
    assert result.waypoint is not None and 0 < result.waypoint <= 19
    assert f"waypoint {result.waypoint}" in result.message


def test_a_tool_is_never_held_by_its_head():
    from cpmlang.robot.grasps import HEAD_CLEARANCE, grasp_candidates
    from cpmlang.sim import TaskSimulator, make_scene

    for category in ("knife", "screwdriver", "fork"):
        model = TaskSimulator(make_scene(category, "mug", 1)).function
        grasps = grasp_candidates(model, seed=0)
        assert grasps, category
        head = np.concatenate([model.parts["head"], model.parts.get("tip", model.parts["head"])])
        for grasp in grasps:
            assert grasp.part == "body"
            nearest = np.min(np.linalg.norm(head[None] - grasp.contacts[:, None], axis=2))
            assert nearest > HEAD_CLEARANCE, (category, nearest)


def test_no_free_grasp_is_an_outcome_not_an_error(pour_case, monkeypatch):
    import cpmlang.robot.grasps as grasps
    from cpmlang.robot import execute_trajectory

    monkeypatch.setitem(grasps.PART_PREFERENCE, "container", {})  # nothing may be held
    scene, poses = pour_case
    result = execute_trajectory(scene, poses, "pour")
    assert result.outcome == "no_grasp" and "of 0 candidates" in result.message


def test_motion_planning_goes_around_an_obstacle_deterministically():
    from cpmlang.robot.planning import CHECK_RESOLUTION, plan_motion

    lower, upper = -np.ones(7) * 2, np.ones(7) * 2
    start, goal = np.zeros(7), np.zeros(7)
    start[0], goal[0] = -1.0, 1.0
    valid = lambda q: not (abs(q[0]) < 0.3 and abs(q[1]) < 0.5)  # noqa: E731 - a wall across the straight line
    path = plan_motion(start, goal, valid, lower, upper, seed=3)
    assert path is not None and np.allclose(path[0], start) and np.allclose(path[-1], goal)
    assert all(valid(q) for q in path)
    assert np.max(np.abs(np.diff(path, axis=0))) <= CHECK_RESOLUTION + 1e-9
    assert np.array_equal(path, plan_motion(start, goal, valid, lower, upper, seed=3))
    assert plan_motion(start, goal, lambda q: abs(q[0]) > 0.3, lower, upper, seed=3) is None  # a wall with no way round


def test_execute_command(pour_case, tmp_path, capsys):
    from cpmlang.cli import main
    from cpmlang.scene import save_scene
    from cpmlang.trajectory import TrajectoryFile, TrajectorySample, save_trajectory

    scene, poses = pour_case
    save_scene(scene, tmp_path / "scene.npz")
    save_trajectory(TrajectoryFile("pour", [TrajectorySample(0, poses, poses)]), tmp_path / "traj.json")
    base = "0.0,-0.55"
    code = main(
        ["execute", "--scene", str(tmp_path / "scene.npz"), "--traj", str(tmp_path / "traj.json"), "--base", base, "--json"]
    )
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["task"] == "pour" and len(report["samples"]) == 1
    assert report["samples"][0]["outcome"] in ("executed", "unreachable", "collision", "no_path", "slipped", "dropped")
    assert main(["execute", "--scene", str(tmp_path / "scene.npz"), "--traj", str(tmp_path / "traj.json"), "--sample", "3"]) == 1
    assert "no sample of rank 3" in capsys.readouterr().err


def test_run_robot_ranks_executable_samples_first_and_the_file_keeps_their_outcomes(pour_case, tmp_path):
    from cpmlang.robot.execution import execution_record, rank_by_execution
    from cpmlang.trajectory import TrajectoryFile, TrajectorySample, load_trajectory, save_trajectory

    scene, poses = pour_case
    far = poses.copy()
    far[1] = pose_from(np.eye(3), [1.4, 0.0, 0.3]) @ poses[0]
    order, executions = rank_by_execution(scene, np.stack([far, poses]), "pour")
    assert order == [1, 0]
    assert executions[0].outcome == "unreachable" and executions[1].executable
    records = [execution_record(executions[k]) for k in order]
    assert records[0]["outcome"] == "executed" and "score" in records[0]
    path = tmp_path / "traj.json"
    samples = [TrajectorySample(rank, p, p, record) for rank, (p, record) in enumerate(zip(np.stack([poses, far]), records))]
    save_trajectory(TrajectoryFile("pour", samples), path)
    again = load_trajectory(path)
    assert [s.execution for s in again.samples] == records


def test_inverse_kinematics_from_afar_falls_back_on_ikpy(monkeypatch):
    from cpmlang.robot.arm import HOME, Panda
    from cpmlang.sim.bullet import session

    with session() as sim:
        arm = Panda(sim, pose_from(np.eye(3), [0.1, -0.2, 0.0]))
        rng = np.random.default_rng(1)
        targets = []
        while len(targets) < 3:
            q = rng.uniform(arm.lower, arm.upper)
            arm.set_joints(q)
            if arm.tool_pose()[2, 3] > 0.05:
                targets.append(arm.tool_pose())
        monkeypatch.setattr(Panda, "solve", lambda self, target, seed: None)  # PyBullet's solver fails: ikpy's alone
        solved = [arm.solve_from_afar(target, [HOME]) for target in targets]
        assert sum(q is not None for q in solved) >= 2
        for q, target in zip(solved, targets):
            if q is not None:
                arm.set_joints(q)
                assert arm.pose_error(target) is None and arm.within_limits(q)


@pytest.mark.slow  # plans and executes a pour beside a wine glass (~50 s)
def test_other_objects_are_obstacles_for_the_arm_and_scored_as_eval_scores():
    from cpmlang.robot import OUTCOMES, execute_trajectory
    from cpmlang.robot.motion import HOME, KinematicWorld
    from cpmlang.sim import TaskSimulator, make_scene
    from cpmlang.sim.bullet import session

    scene = make_scene("mug", "bowl", 0, obstacle="wine_glass")
    simulator = TaskSimulator(scene)
    with session() as sim:
        world = KinematicWorld(sim, simulator, pose_from(np.eye(3), np.array([1.0, 1.0, 0.0])))  # far from the objects
        assert set(world.obstacles) == {"B"}
        assert world.collision(HOME) is None
        world.arm.set_joints(HOME)
        hand = world.arm.tool_pose()
        sim.set_pose(world.obstacles["B"], pose_from(np.eye(3), hand[:3, 3] + np.array([0.0, 0.0, 0.05])))  # on the wrist
        problem = world.collision(HOME)
        assert problem is not None and "collides with B" in problem, problem
    from cpmlang.bench.world import reference_poses
    from cpmlang.tasks import get_task

    result = execute_trajectory(scene, reference_poses(get_task("pour"), scene, 0), "pour", seed=0)
    assert result.outcome in OUTCOMES, result.summary()  # an outcome, never a traceback
    if result.executable:  # scored as eval scores a scene with B: contact with B is looked for
        assert "contact_with" in result.details["executed"]


def test_the_gripper_model_s_fingertips_are_where_bullet_s_fingers_collide():
    """The box fingers of :class:`Gripper` against the Panda's own finger shapes: a plate just
    at the box fingertips is within a millimetre of Bullet's fingers, and one beside the box pad's
    edge as near, so a grasp the model accepts is one the fingers can make."""
    from cpmlang.robot.arm import FINGER_LINKS, Panda
    from cpmlang.robot.grasps import Gripper
    from cpmlang.sim.bullet import session

    with session() as sim:
        arm = Panda(sim, np.eye(4))
        tool = arm.tool_pose()
        opening = 2 * sim.getJointState(arm.body, 9)[0]
        _, (centre, half), _ = Gripper.boxes(opening)
        plate = sim.createMultiBody(0, sim.createCollisionShape(sim.p.GEOM_BOX, halfExtents=[0.1, 0.1, 0.002]))
        sim.changeDynamics(plate, -1, collisionMargin=0.0)

        def gap(local_point, axis):
            world = tool[:3, :3] @ local_point + tool[:3, 3]
            normal = tool[:3, :3] @ axis
            sim.set_pose(plate, pose_from(_frame(normal), world + 0.002 * normal))
            return min(c[8] for link in FINGER_LINKS for c in sim.getClosestPoints(arm.body, plate, 0.05, linkIndexA=link))

        tip = centre + np.array([0.0, 0.0, half[2]])  # the box fingertip (tool z is the approach)
        assert -3e-4 <= gap(tip, np.array([0.0, 0.0, 1.0])) <= 1e-3
        edge = centre + np.array([half[0], 0.0, 0.0])
        assert -3e-4 <= gap(edge, np.array([1.0, 0.0, 0.0])) <= 1e-3


def _frame(normal: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is ``normal``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, normal)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(normal, x), normal])


def test_f_carried_by_the_arm_must_clear_a():
    from cpmlang.robot.arm import HOME, base_pose_facing
    from cpmlang.robot.grasps import Grasp
    from cpmlang.robot.motion import KinematicWorld
    from cpmlang.sim import TaskSimulator, make_scene
    from cpmlang.sim.bullet import session

    scene = make_scene("marker", "cup", 0)
    simulator = TaskSimulator(scene)
    into = pose_from(np.eye(3), scene.anchor.centroid - scene.function.centroid)  # F's centre at A's
    with session() as sim:
        world = KinematicWorld(sim, simulator, base_pose_facing(np.array([0.0, -0.55]), scene.anchor.centroid[:2]))
        world.arm.set_joints(HOME)
        # A grasp that holds F, with the arm at home, where ``into`` puts it: across A's walls.
        held = Grasp(np.linalg.inv(into) @ world.arm.tool_pose(), 0.01, "body", np.zeros((2, 3)))
        assert world.collision(HOME, held) == "F, held, collides with A"
        assert world.collision(HOME, held, avoid_anchor=False) is None
        assert world.collision(HOME, held, on_trajectory=True) is None  # the trajectory's failure, scored


def test_a_trajectory_that_takes_f_into_a_is_a_collision_not_a_slip():
    from cpmlang.bench.world import reference_poses
    from cpmlang.robot import execute_trajectory
    from cpmlang.sim import make_scene
    from cpmlang.tasks import get_task

    scene = make_scene("marker", "cup", 0)
    poses = reference_poses(get_task("safe_place"), scene, 0)
    poses[-1] = pose_from(np.eye(3), [0.035, 0.0, 0.0]) @ poses[-1]  # the end 3.5 cm aside: into the cup's wall
    result = execute_trajectory(scene, poses, "safe_place", seed=0)
    assert result.outcome == "collision", result.summary()
    assert "F, held, pressed on A" in result.message and result.waypoint is not None
    assert f"at waypoint {result.waypoint}:" in result.message
