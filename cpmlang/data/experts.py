"""Expert demonstrations: start and end poses computed from the two objects' part geometry.

As in the paper (section 4, appendix "Dataset Details") the experts are procedural: they read
the objects' aligned part geometry (the generators' ``info``) and draw the action's parameters
from the task's natural spread (each task's expert: :meth:`cpmlang.tasks.Task.draw_params` and
:meth:`~cpmlang.tasks.Task.expert_poses`, described in its module, e.g. :mod:`cpmlang.tasks.pour`).
Every candidate is then simulated and scored (docs/formats.md, Task scores) and only successes
are kept (:mod:`cpmlang.data.generate`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.tasks import get_task


@dataclass(frozen=True)
class Case:
    """One candidate demonstration: which objects, which seeds, which action parameters."""

    task: str
    index: int
    function_category: str
    anchor_category: str
    scene_seed: int
    params: dict


def plan_case(task: str, index: int, base_seed: int = 0) -> Case:
    """The candidate with this index: categories in turn, seeds and parameters from the index.

    Function categories cycle so that every category gets the same number of candidates; the
    anchor and all continuous parameters come from a generator seeded by (base_seed, index),
    so a case never depends on which worker or which run computes it.
    """
    spec = get_task(task)
    functions, anchors = spec.function_categories, spec.anchor_categories
    rng = np.random.default_rng([base_seed, index, 7919])
    function_category = functions[index % len(functions)]
    anchor_category = anchors[int(rng.integers(len(anchors)))]
    params = spec.draw_params(rng)
    scene_seed = int(rng.integers(2**31 - 1))
    return Case(task, index, function_category, anchor_category, scene_seed, params)


def expert_poses(case: Case, scene, keyposes: int = 2) -> np.ndarray:
    """The expert's world-frame key poses (``keyposes``, 4, 4) for ``case`` in its scene."""
    import inspect

    task = get_task(case.task)
    if keyposes == 2:  # a task written before key poses beyond two needs no keyposes argument
        return task.expert_poses(scene, **case.params)
    if "keyposes" not in inspect.signature(task.expert_poses).parameters:
        raise CpmError(f"task '{case.task}': its expert_poses takes no keyposes argument, so it demonstrates 2 key poses only")
    return task.expert_poses(scene, keyposes=keyposes, **case.params)
