"""Bounded work when scoring (docs/formats.md, Task scores, "Limits"): far key poses are refused
before any simulation, the collision checks are capped, and the caps leave real trajectories alone."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from cpmlang.cli import main
from cpmlang.errors import CpmError
from cpmlang.scene import save_scene
from cpmlang.sim import TaskSimulator, bullet, trials
from cpmlang.sim.reference_poses import good_place_poses, good_pour_poses
from cpmlang.tasks import get_task, pour, safe_place
from cpmlang.trajectory import TrajectoryFile, TrajectorySample, save_trajectory


@pytest.fixture(scope="module")
def place_sim(place_scene):
    return TaskSimulator(place_scene)


def _moved(poses: np.ndarray, metres: float) -> np.ndarray:
    far = poses.copy()
    far[1, 0, 3] += metres
    return far


def test_the_default_limit_follows_the_scene(place_scene, place_sim):
    extent = trials._extent(place_scene)
    assert 0.05 < extent < 0.4  # a table-top scene ...
    assert place_sim.max_travel == trials.max_travel_of(place_scene) == max(2.0, 5 * extent) == 2.0  # ... gets 2 m


@pytest.mark.parametrize("metres", [100.0, 1e6, 1e9, 1e300])
def test_far_key_poses_are_refused_before_any_simulation(place_sim, place_scene, metres, monkeypatch):
    monkeypatch.setattr(bullet, "session", lambda: pytest.fail("simulated a refused trajectory"))
    with pytest.raises(CpmError, match=r"the end key pose moves F's centroid .* m; the limit is 2 m") as error:
        get_task("safe_place").score(place_sim, _moved(good_place_poses(place_scene), metres))
    assert "max_travel" in str(error.value) and "--max-travel" in str(error.value)


def test_an_explicit_limit_and_bad_limits(place_scene):
    poses = _moved(good_place_poses(place_scene), 3.0)
    with pytest.raises(CpmError, match="limit is 2.5 m .as set"):
        TaskSimulator(place_scene, max_travel=2.5).check_poses(poses)
    TaskSimulator(place_scene, max_travel=10.0).check_poses(poses)
    for bad in (0.0, -1.0, float("nan"), float("inf"), "far"):
        with pytest.raises(CpmError, match="max_travel"):
            TaskSimulator(place_scene, max_travel=bad)


def test_the_collision_checks_are_capped(place_scene):
    start, end = _moved(good_place_poses(place_scene), 1e6)
    centre = place_scene.function.centroid
    fractions = trials.path_fractions(np.stack([start, end]), centre, safe_place.SWEEP_STEP, safe_place.SWEEP_ANGLE)
    assert len(fractions) == trials.MAX_COLLISION_CHECKS + 1 and fractions[0] == 0 and fractions[-1] == 1
    # a path within the default limit keeps its 2 mm steps: 4 m (start and end 2 m either side) is 2000
    start, end = np.eye(4), np.eye(4)
    start[0, 3], end[0, 3] = -2.0, 2.0
    assert len(trials.path_fractions(np.stack([start, end]), centre, safe_place.SWEEP_STEP, safe_place.SWEEP_ANGLE)) == 2001
    # through a middle key pose: every segment keeps its steps and the middle is one of them
    middle = np.eye(4)
    middle[1, 3] = 2.0
    fractions = trials.path_fractions(np.stack([start, middle, end]), centre, safe_place.SWEEP_STEP, safe_place.SWEEP_ANGLE)
    assert 0.5 in fractions and np.all(np.diff(fractions) > 0) and fractions[-1] == 1
    assert len(fractions) == 1 + 2 * int(np.ceil(np.hypot(2, 2) / safe_place.SWEEP_STEP))


@pytest.mark.slow  # over 2 s; CI runs it, `-m "not slow"` skips it
def test_an_overridden_far_trajectory_is_scored_with_bounded_work(place_scene, pour_scene, monkeypatch):
    """Counted, not timed: the collision checks of a path and the physics steps of a pour are capped."""
    counts = {"stepSimulation": 0, "interpenetrate": 0}
    real_session = bullet.session

    @contextlib.contextmanager
    def counting_session():
        with real_session() as sim:
            for name in counts:
                method = getattr(sim, name)

                def counted(*args, _name=name, _method=method, **kwargs):
                    counts[_name] += 1
                    return _method(*args, **kwargs)

                setattr(sim, name, counted)
            yield sim

    monkeypatch.setattr(bullet, "session", counting_session)
    result = get_task("safe_place").score(TaskSimulator(place_scene, max_travel=1e7), _moved(good_place_poses(place_scene), 1e6))
    assert result.score == 0 and not result.success  # the head ends a thousand km from the cup
    bisection = 6
    assert counts["interpenetrate"] <= 1 + trials.MAX_COLLISION_CHECKS + 1 + bisection
    counts["interpenetrate"] = 0
    poses = good_pour_poses(pour_scene, side_angle=2.0, tilt=np.radians(120))
    result = get_task("pour").score(TaskSimulator(pour_scene, max_travel=1e4), _moved(poses, 1e3))
    assert result.score == 0 and result.details["transferred"] == 0
    assert counts["interpenetrate"] <= trials.MAX_COLLISION_CHECKS + 1 + bisection
    most_steps = (pour.SETTLE_S + pour.MAX_MOTION_S + pour.HOLD_S[1]) / pour.TIMESTEP + 2  # motion capped at 40 s
    assert 0.9 * pour.MAX_MOTION_S / pour.TIMESTEP < counts["stepSimulation"] <= most_steps


def _trajectory(tmp_path, scene, poses_list) -> str:
    samples = [TrajectorySample(k, p, p.copy()) for k, p in enumerate(poses_list)]
    path = tmp_path / "traj.json"
    save_trajectory(TrajectoryFile("safe_place", samples), path)
    return str(path)


def test_eval_refuses_a_far_sample_before_scoring_any(tmp_path, place_scene, capfd):
    save_scene(place_scene, tmp_path / "scene.npz")
    good = good_place_poses(place_scene)
    traj = _trajectory(tmp_path, place_scene, [good, _moved(good, 1e6)])
    args = ["eval", "--scene", str(tmp_path / "scene.npz"), "--traj", traj]
    assert main(args) == 1
    captured = capfd.readouterr()
    assert "rank 0" not in captured.out  # nothing was simulated, not even the good sample
    assert f"{traj}: samples[1]: the end key pose moves F's centroid 1e+06 m" in captured.err
    assert "--max-travel" in captured.err and "Traceback" not in captured.err
    assert main(args + ["--max-travel", "2e6"]) == 0
    out = capfd.readouterr().out
    assert "rank 0: score 100.0  success" in out and "rank 1: score   0.0  failure" in out


@pytest.mark.parametrize("value", ["0", "-3", "nan", "inf", "far"])
def test_eval_max_travel_must_be_positive_metres(tmp_path, value, capfd):
    with pytest.raises(SystemExit) as exit_:
        main(["eval", "--scene", "s.npz", "--traj", "t.json", "--max-travel", value])
    assert exit_.value.code == 2 and "positive number of metres" in capfd.readouterr().err
