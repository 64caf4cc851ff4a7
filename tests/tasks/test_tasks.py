"""The task registry: names, roles, the skill each task runs, and a new task added as one module."""

from __future__ import annotations

import dataclasses
import json
import textwrap

import numpy as np
import pytest

import cpmlang.tasks as tasks
from cpmlang.cli import main
from cpmlang.data.experts import expert_poses, plan_case
from cpmlang.errors import CpmError
from cpmlang.geometry.poses import is_rigid
from cpmlang.lang import select_constraints
from cpmlang.objects.catalog import CATEGORIES
from cpmlang.sim import make_scene
from cpmlang.tasks import all_tasks, get_task, load_task_skill, roles, score_trajectory, task_names, task_of


def test_the_shipped_tasks_and_a_clear_error_for_an_unknown_one():
    assert task_names() == ("pour", "safe_place")
    assert get_task("pour") is get_task(get_task("pour"))
    with pytest.raises(CpmError, match="unknown task 'pur': did you mean 'pour'"):
        get_task("pur")
    with pytest.raises(CpmError, match="tasks: pour, safe_place"):
        get_task("juggle")


def test_roles_come_from_the_tasks():
    assert roles("mug") == (("pour",), ("pour", "safe_place"))
    assert roles("bowl") == (("pour",), ("pour",))
    assert roles("pot") == ((), ("pour",))
    assert roles("knife") == (("safe_place",), ())


@pytest.mark.parametrize("task", all_tasks(), ids=lambda t: t.name)
def test_each_task_is_complete(task):
    """Its categories exist and have every part its skill requires; the draw is deterministic
    and its expert turns it into two rigid key poses."""
    graph = load_task_skill(task)
    for f in task.function_categories:
        for a in task.anchor_categories:
            select_constraints(graph, CATEGORIES[f].parts, CATEGORIES[a].parts)  # raises if a required part is missing
    params = task.draw_params(np.random.default_rng(3))
    assert params == task.draw_params(np.random.default_rng(3))
    assert all(isinstance(v, float) for v in params.values())
    scene = make_scene(task.function_categories[0], task.anchor_categories[0], 0)
    poses = task.expert_poses(scene, **params)
    assert poses.shape == (2, 4, 4) and is_rigid(poses).all()
    assert task.default_cases >= 1 and task.description and task.skill.endswith(".cpm")
    # with the middle waypoint: the same start and end, one more rigid pose between them
    three = task.expert_poses(scene, keyposes=3, **params)
    assert three.shape == (3, 4, 4) and is_rigid(three).all()
    np.testing.assert_allclose(three[[0, 2], :3, :3], poses[:, :3, :3], atol=1e-12)
    with pytest.raises(CpmError, match="2 or 3 key poses"):
        task.expert_poses(scene, keyposes=4, **params)


def test_task_of_a_skill_or_a_scene(pour_scene, place_scene):
    assert task_of("pour", place_scene) == "pour"  # the skill's name wins
    assert task_of("careful_pour", pour_scene) == "pour"  # the scene's categories: mug into bowl
    assert task_of(None, place_scene) == "safe_place"
    bowl_and_pot = make_scene("bowl", "pot", 0)
    ambiguous = dataclasses.replace(
        bowl_and_pot, anchor=dataclasses.replace(bowl_and_pot.anchor, category="pan")
    )  # no task has both
    with pytest.raises(CpmError, match="--task pour or --task safe_place"):
        task_of("my_skill", ambiguous)


# A task that is not shipped, written as a user would: one module. It reuses safe_place's skill.
HOVER = textwrap.dedent(
    """
    import numpy as np

    from cpmlang.tasks.base import Task


    class Hover(Task):
        name = "hover"
        description = "hold F above A's opening"
        skill = "safe_place.cpm"
        function_categories = ("knife", "fork")
        anchor_categories = ("cup",)
        default_cases = 3

        def draw_params(self, rng):
            return {"height": float(rng.uniform(0.05, 0.1))}

        def expert_poses(self, scene, height=0.08):
            # Straight up, then across until F's centroid is over A's, its lowest point `height` above A.
            lift = scene.anchor.points[:, 2].max() + height - scene.function.points[:, 2].min()
            start, end = np.eye(4), np.eye(4)
            start[2, 3] = end[2, 3] = lift
            end[:2, 3] = scene.anchor.centroid[:2] - scene.function.centroid[:2]
            return np.stack([start, end])

        def score(self, simulator, poses):
            from cpmlang.geometry.poses import transform_points
            from cpmlang.sim.bullet import session
            from cpmlang.sim.trials import TrialResult

            poses = simulator.check_poses(poses)
            with session() as sim:
                anchor, function = simulator.bodies(sim, function_mass=0.0)
                if simulator.first_contact(sim, anchor, function, poses, 0.005, np.radians(2.0)) is not None:
                    return TrialResult(0.0, False, {"interpenetration": True})
            centre = transform_points(poses[1], simulator.centre[None])[0]
            above = bool(np.linalg.norm(centre[:2] - simulator.scene.anchor.centroid[:2]) < 0.02)
            return TrialResult(100.0 * above, above, {"interpenetration": False, "above": above})


    TASK = Hover()
    """
)


@pytest.fixture
def hover_task(tmp_path, monkeypatch):
    """The package's task modules plus one more folder holding hover.py (what a new module in
    cpmlang/tasks/ would be), with the registry rebuilt and restored afterwards."""
    folder = tmp_path / "more_tasks"
    folder.mkdir()
    (folder / "hover.py").write_text(HOVER)
    monkeypatch.setattr(tasks, "__path__", [*tasks.__path__, str(folder)])
    monkeypatch.setattr(tasks, "_TASKS", None)
    yield get_task("hover")
    monkeypatch.setattr(tasks, "_TASKS", None)


@pytest.mark.slow  # end to end; CI runs it, `-m "not slow"` skips it
def test_a_new_task_is_one_module(hover_task, tmp_path, capsys):
    assert task_names() == ("hover", "pour", "safe_place")
    assert roles("cup") == ((), ("hover", "pour", "safe_place"))
    case = plan_case("hover", 4)
    assert case.function_category in ("knife", "fork") and case.anchor_category == "cup" and set(case.params) == {"height"}
    scene = make_scene(case.function_category, case.anchor_category, case.scene_seed)
    good = score_trajectory(scene, "hover", expert_poses(case, scene))
    assert good.success and good.score == 100.0
    with pytest.raises(CpmError, match="demonstrates 2 key poses only"):  # written before key poses beyond two
        expert_poses(case, scene, keyposes=3)
    still = score_trajectory(scene, "hover", np.stack([np.eye(4), np.eye(4)]))  # F stays where it lies
    assert not still.success

    assert main(["tasks", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert listed["hover"]["anchor_categories"] == ["cup"]
    out = tmp_path / "data"
    assert main(["data", "generate", "--task", "hover", "--num", "2", "--workers", "1", "--out", str(out), "--no-examples"]) == 0
    manifest = json.loads((out / "hover" / "manifest.json").read_text())
    assert manifest["task"] == "hover"


def test_a_task_module_without_a_task_is_a_clear_error(tmp_path, monkeypatch):
    folder = tmp_path / "broken"
    folder.mkdir()
    (folder / "lift.py").write_text("TASK = 'lift'\n")
    monkeypatch.setattr(tasks, "__path__", [*tasks.__path__, str(folder)])
    monkeypatch.setattr(tasks, "_TASKS", None)
    with pytest.raises(CpmError, match=r"cpmlang/tasks/lift.py: expected `TASK = SomeTask\(\)`"):
        task_names()
    monkeypatch.setattr(tasks, "_TASKS", None)
