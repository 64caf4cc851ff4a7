"""The tasks: pouring and safe placing, looked up by name (:func:`get_task`).

Each task is one module of this package that defines ``TASK``, an instance of
:class:`~cpmlang.tasks.base.Task` (its categories, skill file, expert and score); the modules are
found by name, in alphabetical order, so a new task is one new module plus its skill file
(README, "Adding a task"). The registry is light: a task module imports the simulator only
where it runs a trial, so looking up names and categories (the CLI's choices, ``cpmlang
objects``) loads neither torch nor PyBullet.

* :func:`get_task` (a clear error with a did-you-mean for an unknown name), :func:`task_names`,
  :func:`all_tasks`;
* :func:`roles` of a category (the tasks in which it plays F, and A);
* :func:`task_of` a skill in a scene (what ``cpmlang eval`` scores with);
* :func:`score_trajectory` and :func:`score_trajectories`: simulate and score;
* :func:`load_task_skill` and :func:`skill_supported`: a task's compiled skill, and whether a
  scene has the parts it requires.
"""

from __future__ import annotations

import importlib
import pkgutil

from cpmlang.errors import CpmError, did_you_mean
from cpmlang.tasks.base import Task
from cpmlang.tasks.scoring import score_trajectories, score_trajectory

__all__ = [
    "Task",
    "all_tasks",
    "get_task",
    "load_task_skill",
    "roles",
    "score_trajectories",
    "score_trajectory",
    "skill_supported",
    "task_names",
    "task_of",
]

_NOT_TASKS = {"base", "scoring"}  # modules of this package that define no task
_TASKS: dict[str, Task] | None = None


def _discover() -> dict[str, Task]:
    global _TASKS
    if _TASKS is None:
        found: dict[str, Task] = {}
        for module in sorted(m.name for m in pkgutil.iter_modules(__path__)):
            if module in _NOT_TASKS or module.startswith("_"):
                continue
            task = getattr(importlib.import_module(f"{__name__}.{module}"), "TASK", None)
            if not isinstance(task, Task):
                raise CpmError(f"cpmlang/tasks/{module}.py: expected `TASK = SomeTask()`, an instance of cpmlang.tasks.Task")
            if task.name in found:
                raise CpmError(f"cpmlang/tasks/{module}.py: task '{task.name}' is defined twice")
            found[task.name] = task
        _TASKS = found
    return _TASKS


def all_tasks() -> tuple[Task, ...]:
    """Every task, in name order."""
    return tuple(_discover().values())


def task_names() -> tuple[str, ...]:
    """The tasks' names, in order (``("pour", "safe_place")``)."""
    return tuple(_discover())


def get_task(name: str | Task) -> Task:
    """The task called ``name`` (a :class:`Task` is returned as is).

    Raises:
        CpmError: no task has that name; the message lists them or suggests the closest.
    """
    if isinstance(name, Task):
        return name
    tasks = _discover()
    if name not in tasks:
        raise CpmError(f"unknown task '{name}': {did_you_mean(name, tasks, what='tasks')}")
    return tasks[name]


def roles(category: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The tasks in which ``category`` plays F, and those in which it plays A."""
    tasks = all_tasks()
    return (
        tuple(t.name for t in tasks if category in t.function_categories),
        tuple(t.name for t in tasks if category in t.anchor_categories),
    )


def task_of(skill: str | None, scene) -> str:
    """The task whose score judges a skill's trajectories: the task whose skill file the skill
    comes from (its name is the file's stem), else the one task the scene's categories take part
    in (F as function object, A as anchor).

    Raises:
        CpmError: neither tells, naming the skill and categories; pass the task explicitly.
    """
    tasks = all_tasks()
    for task in tasks:
        if skill is not None and skill in (task.name, task.skill.removesuffix(".cpm")):
            return task.name
    f, a = scene.function.category or "", scene.anchor.category or ""
    candidates = [t.name for t in tasks if f in t.function_categories and a in t.anchor_categories]
    if len(candidates) == 1:
        return candidates[0]
    options = " or ".join(f"--task {t.name}" for t in tasks)
    raise CpmError(
        f"cannot tell the task of skill '{skill}' in a scene of F={scene.function.category} and A={scene.anchor.category}: pass the task ({options})"
    )


def load_task_skill(task: str | Task):
    """The compiled skill of a task (``skills/<task.skill>``), a
    :class:`~cpmlang.lang.CompositionGraph`."""
    from cpmlang.lang import load_skill
    from cpmlang.paths import skills_dir

    return load_skill(skills_dir() / get_task(task).skill)


def skill_supported(graph, scene) -> bool:
    """Whether a scene has every part the skill requires (its optional ones may be missing)."""
    from cpmlang.lang import select_constraints

    try:
        select_constraints(graph, scene.function.part_names, scene.anchor.part_names)
    except CpmError:
        return False
    return True
