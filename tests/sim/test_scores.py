"""Task physics and scores (docs/formats.md, Task scores) on real generated objects, with hand-computed
trajectories: good ones score high, and each failure mode the paper names scores 0."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpmlang.errors import CpmError
from cpmlang.sim import TaskSimulator, make_scene
from cpmlang.sim.reference_poses import good_place_poses, good_pour_poses
from cpmlang.tasks import get_task, score_trajectory

POUR, SAFE_PLACE = get_task("pour"), get_task("safe_place")

IDENTITY = np.stack([np.eye(4), np.eye(4)])


@pytest.fixture(scope="module")
def pour_sim(pour_scene):
    return TaskSimulator(pour_scene)


@pytest.fixture(scope="module")
def place_sim(place_scene):
    return TaskSimulator(place_scene)


def _translated(poses: np.ndarray, offset) -> np.ndarray:
    moved = poses.copy()
    moved[:, :3, 3] += offset
    return moved


def test_good_pour_transfers_the_particles(pour_sim, pour_scene):
    result = POUR.score(pour_sim, good_pour_poses(pour_scene, side_angle=2.0, tilt=np.radians(120)))
    assert result.score >= 80 and result.success is True
    assert result.details["interpenetration"] is False and result.details["particles"] >= 50
    json.dumps(result.details)  # plain Python values, ready for `cpmlang eval --json`


@pytest.mark.parametrize("side,tilt", [(0.0, 95.0), (2.5, 135.0)])
def test_reference_pour_geometry(pour_sim, pour_scene, side, tilt):
    start, end = good_pour_poses(pour_scene, side_angle=side, tilt=np.radians(tilt))
    frame = pour_scene.function.pose  # canonical -> world as observed; canonical z is the axis
    for pose, expected in ((start, 0.0), (end, tilt)):
        axis = (pose @ frame)[:3, 2]
        assert np.degrees(np.arccos(np.clip(axis[2], -1, 1))) == pytest.approx(expected, abs=1e-6)
    # Tilted towards A, F ends on A's side `side`; its handle ends on top.
    centre = (end @ np.append(pour_scene.function.centroid, 1))[:3]
    bearing = np.arctan2(*(centre - pour_scene.anchor.centroid)[1::-1])
    assert np.cos(bearing - side) > 0.5
    handle = pour_sim.function.parts["handle"] @ end[:3, :3].T + end[:3, 3]
    assert handle[:, 2].mean() > centre[2]


def test_upright_function_object_pours_nothing(pour_sim):
    result = POUR.score(pour_sim, IDENTITY)
    assert result.score == 0 and not result.success and not result.details["interpenetration"]


def test_pouring_far_from_the_anchor_scores_0(pour_sim, pour_scene):
    far = good_pour_poses(pour_scene, side_angle=0.5, tilt=np.radians(120))
    assert POUR.score(pour_sim, _translated(far, [0.4, 0.4, 0.0])).score == 0


def test_pouring_through_the_anchor_scores_0(pour_sim, pour_scene):
    end = np.eye(4)
    end[:3, 3] = pour_scene.anchor.centroid - pour_scene.function.centroid  # F's centre into A's
    result = POUR.score(pour_sim, np.stack([np.eye(4), end]))
    assert result.score == 0 and result.details["interpenetration"] is True


@pytest.mark.slow  # over 2 s; CI runs it, `-m "not slow"` skips it
def test_scores_are_deterministic(pour_scene):
    poses = good_pour_poses(pour_scene, side_angle=4.0, tilt=np.radians(105))
    first = score_trajectory(pour_scene, "pour", poses)
    again = score_trajectory(make_scene("mug", "bowl", 0), "pour", poses)
    assert first.score == again.score and first.details == again.details


@pytest.mark.parametrize("lean,yaw", [(0.0, 0.0), (np.radians(10), 2.0)])
def test_head_down_placement_succeeds(place_sim, place_scene, lean, yaw):
    result = SAFE_PLACE.score(place_sim, good_place_poses(place_scene, lean=lean, lean_direction=1.0, yaw=yaw))
    assert result.score >= 80 and result.success and result.details["head_inside"]


def test_placement_through_the_wall_scores_0(place_sim, place_scene):
    poses = good_place_poses(place_scene)
    cavity = place_sim.anchor.cavity
    through = _translated(poses, [float(cavity.radius_at(cavity.rim_height)) + 0.005, 0, 0])  # tip ends in the wall
    result = SAFE_PLACE.score(place_sim, through)
    assert result.score == 0 and not result.success and 0 < result.details["executed"] < 1


def test_head_up_placement_scores_0(place_sim, place_scene):
    poses = good_place_poses(place_scene)
    flip = np.eye(4)
    flip[:3, :3] = np.diag([1.0, -1.0, -1.0])  # half a turn about x, about F's centroid
    centre = np.append(place_scene.function.centroid, 1.0)
    flipped = []
    for pose in poses:
        c = pose @ centre
        turn = flip.copy()
        turn[:3, 3] = c[:3] - flip[:3, :3] @ c[:3]
        flipped.append(turn @ pose)
    flipped = _translated(np.array(flipped), [0, 0, 0.12])  # lifted so it cannot touch A
    result = SAFE_PLACE.score(place_sim, flipped)
    assert result.score == 0 and not result.details["head_inside"]


def test_start_inside_the_anchor_scores_0(place_sim, place_scene):
    poses = good_place_poses(place_scene)
    start_in_wall = np.stack([poses[1], poses[1]])
    start_in_wall[:, :3, 3] += [float(place_sim.anchor.cavity.radius_at(0.05)) + 0.003, 0, 0]
    result = SAFE_PLACE.score(place_sim, start_in_wall)
    assert result.score == 0 and result.details["interpenetration"] is True


def test_bad_input_is_a_user_error(place_sim):
    with pytest.raises(CpmError, match="2 key poses"):
        SAFE_PLACE.score(place_sim, np.eye(4))
    with pytest.raises(CpmError, match="unknown task"):
        score_trajectory(place_sim.scene, "juggle", IDENTITY)


def _tilted_about_centroid(scene, degrees: float) -> np.ndarray:
    """A turn about the world x axis through F's observed centroid."""
    from scipy.spatial.transform import Rotation

    from cpmlang.geometry.poses import pose_from

    turn, c = Rotation.from_euler("x", degrees, degrees=True), scene.function.centroid
    return pose_from(turn.as_matrix(), c - turn.apply(c))


def test_a_start_tilted_past_the_limit_scores_0_before_any_physics(pour_sim, pour_scene):
    from cpmlang.tasks.pour import START_TILT_LIMIT

    poses = good_pour_poses(pour_scene, side_angle=2.0, tilt=np.radians(120))
    limit = np.degrees(START_TILT_LIMIT)
    tilted = poses.copy()
    tilted[0] = poses[0] @ _tilted_about_centroid(pour_scene, limit + 5)
    result = POUR.score(pour_sim, tilted)
    assert result.score == 0 and result.details["start_upright"] is False
    assert result.details["start_tilt_deg"] == pytest.approx(limit + 5, abs=0.5)
    assert "spilled before the pour" in POUR.summary(result.details)
    within = poses.copy()
    within[0] = poses[0] @ _tilted_about_centroid(pour_scene, limit - 10)
    assert POUR.score(pour_sim, within).details["start_upright"] is True


def test_every_particle_is_transferred_left_or_spilled(pour_sim, pour_scene):
    # Aimed a little beyond A's far rim: some particles land inside, some spill.
    poses = good_pour_poses(pour_scene, side_angle=1.0, tilt=np.radians(130), offset=-1.2)
    d = POUR.score(pour_sim, poses).details
    assert d["transferred"] + d["left_in_function"] + d["spilled"] == d["particles"]
    assert d["spilled"] > 0 and 0 < d["fill"] <= 0.6 + 1e-9


def test_a_trial_does_not_depend_on_the_trials_before_it(pour_scene):
    # The particles settle once per scene and are kept on the simulator: a trial run first in
    # a fresh simulator and one run after another trajectory must agree exactly.
    poses = good_pour_poses(pour_scene, side_angle=3.0, tilt=np.radians(110))
    fresh = POUR.score(TaskSimulator(pour_scene), poses)
    used = TaskSimulator(pour_scene)
    POUR.score(used, good_pour_poses(pour_scene, side_angle=0.5, tilt=np.radians(100)))
    assert POUR.score(used, poses).score == fresh.score


@pytest.mark.slow  # the reference physics takes ~2 s a trial
def test_fast_pour_physics_agrees_with_the_reference_on_a_good_pour(pour_scene):
    from cpmlang.tasks.pour import Pour, PourPhysics

    poses = good_pour_poses(pour_scene, side_angle=2.0, tilt=np.radians(120))
    fast = Pour().score(TaskSimulator(pour_scene), poses)
    reference = Pour(PourPhysics.reference()).score(TaskSimulator(pour_scene), poses)
    assert abs(fast.score - reference.score) <= 5
    assert reference.details["hold_s"] == pytest.approx(1.5) and fast.details["hold_s"] < 1.5


def test_the_expert_starts_upright_and_where_its_parameters_say(pour_scene):
    rng = np.random.default_rng(3)
    frame = pour_scene.function.pose
    for _ in range(5):
        params = POUR.draw_params(rng)
        start, end = POUR.expert_poses(pour_scene, **params)
        assert (start @ frame)[2, 2] == pytest.approx(1.0, abs=1e-9)  # upright: the axis is vertical
        tilt = np.degrees(np.arccos(np.clip((end @ frame)[2, 2], -1, 1)))
        assert tilt == pytest.approx(np.degrees(params["tilt"]), abs=1e-6)
        # The start's centroid sits start_shift (horizontally) from above the end's.
        same = dict(params, start_shift=0.0)
        above = POUR.expert_poses(pour_scene, **same)[0]
        c = np.append(pour_scene.function.centroid, 1)
        shift = (start @ c)[:2] - (above @ c)[:2]
        assert np.linalg.norm(shift) == pytest.approx(params["start_shift"], abs=1e-9)


@pytest.mark.slow  # renders a three-object scene (~9 s)
def test_touching_an_obstacle_fails_and_says_where():
    from cpmlang.geometry.poses import pose_from
    from cpmlang.sim import make_scene
    from cpmlang.tasks import score_trajectories

    scene = make_scene("knife", "mug", 4, obstacle="cup")
    assert list(scene.extras) == ["B"] and scene.extras["B"].category == "cup"
    f, b = scene.function.centroid, scene.extras["B"].centroid
    lift = pose_from(np.eye(3), [0.0, 0.0, 0.3])  # straight up, far above everything
    through_b = pose_from(np.eye(3), b - f)  # F's centroid onto B's
    still, touching = score_trajectories(
        scene, "safe_place", np.stack([np.stack([np.eye(4), lift]), np.stack([np.eye(4), through_b])])
    )
    assert still.details["contact_with"] is None
    assert touching.details["contact_with"] == "B" and touching.score == 0 and not touching.success
    assert 0.0 <= touching.details["contact_fraction"] < 1.0 and "task_score" in touching.details
