"""What a task is: its objects, its expert, its score (:class:`Task`).

A task is a kind of manipulation that cpmlang can demonstrate, learn and score: pouring from F
into A, placing a tool F safely into a holder A. Everything the rest of cpmlang asks of a task is
here, so that the data generator, the simulator's scoring, ``cpmlang eval``, the benchmarks and
the CLI's choices look a task up by name (:func:`cpmlang.tasks.get_task`) instead of branching
on it:

* which object categories play F and A (:attr:`Task.function_categories`,
  :attr:`Task.anchor_categories`; the catalogue, :mod:`cpmlang.objects.catalog`, only says what
  parts a category has);
* its skill file (:attr:`Task.skill`, under ``skills/``), the composition the task is learnt and
  run with;
* the expert that demonstrates it: the spread of its action parameters
  (:meth:`Task.draw_params`) and the key poses they give in a scene (:meth:`Task.expert_poses`);
* its score, a trial in PyBullet (:meth:`Task.score`, with :class:`~cpmlang.sim.trials.TaskSimulator`);
* how ``cpmlang eval`` sums up one trial (:meth:`Task.summary`);
* how many test cases a benchmark cell gets when a benchmark's protocol names no number for it
  (:attr:`Task.default_cases`).

A new task is one module in this package that defines ``TASK = MyTask()`` (discovered by name,
:mod:`cpmlang.tasks`), plus its skill file ``skills/<skill>``; README, "Adding a task".
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # for annotations only: a task module imports the simulator where it scores
    from cpmlang.scene import Scene
    from cpmlang.sim.trials import TaskSimulator, TrialResult

__all__ = ["Task"]


class Task(ABC):
    """One task. Subclasses set the class attributes and implement the three methods."""

    name: str  # the task's name: `--task NAME`, the data folder DIR/NAME, the benchmarks' columns
    description: str  # one line, for `cpmlang tasks` and the docs
    skill: str  # its skill's file name under skills/, e.g. "pour.cpm"
    function_categories: tuple[str, ...]  # categories that play the moving object F
    anchor_categories: tuple[str, ...]  # categories that play the static anchor A
    default_cases: int = 10  # test cases of a benchmark cell whose protocol sets no number for this task

    @abstractmethod
    def draw_params(self, rng: np.random.Generator) -> dict[str, float]:
        """The expert's action parameters for one candidate demonstration, drawn from the
        task's natural spread (plain floats, stored with the demonstration)."""

    @abstractmethod
    def expert_poses(self, scene: Scene, keyposes: int = 2, **params: float) -> np.ndarray:
        """The expert's world-frame key poses (``keyposes``, 4, 4) in ``scene`` for ``params``
        (:meth:`draw_params`'s keys; every parameter has a default); with 3, the expert's
        middle waypoint between start and end (its module says which)."""

    @abstractmethod
    def score(self, simulator: TaskSimulator, poses) -> TrialResult:
        """Simulate one trajectory (key poses (N, 4, 4), world frame) in ``simulator``'s scene
        and score it (0-100, success, details); poses are checked first
        (:meth:`~cpmlang.sim.trials.TaskSimulator.check_poses`)."""

    def summary(self, details: dict) -> str:
        """A trial's details in a few words, for ``cpmlang eval`` (override for more)."""
        return "(F and A interpenetrate)" if details.get("interpenetration") else ""

    def plays(self, category: str) -> tuple[bool, bool]:
        """Whether ``category`` can be F, and whether it can be A, in this task."""
        return category in self.function_categories, category in self.anchor_categories

    def __repr__(self) -> str:
        return f"<task {self.name}>"
