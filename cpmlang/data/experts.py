"""Expert demonstrations: start and end poses computed from the two objects' part geometry.

As in the paper (section 4, appendix "Dataset Details") the experts are procedural: they read
the objects' aligned part geometry (the generators' ``info``) and draw the action's parameters
from the task's natural spread. Every candidate is then simulated and scored (docs/formats.md, Task scores)
and only successes are kept (:mod:`cpmlang.data.generate`).

* pour: from any side of A (azimuth uniform in [0, 2 pi)), tilt in [95, 135] degrees, F's rim
  a little above and beside A's rim, the handle (where F has one) kept on top while tilting.
* safe_place: head down into A, a lean of up to 12 degrees in a random direction, any yaw, the
  tip ending near A's bottom.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpmlang.objects.catalog import anchor_categories, function_categories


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
    functions = function_categories(task)
    anchors = anchor_categories(task)
    rng = np.random.default_rng([base_seed, index, 7919])
    function_category = functions[index % len(functions)]
    anchor_category = anchors[int(rng.integers(len(anchors)))]
    if task == "pour":
        params = {"side_angle": float(rng.uniform(0, 2 * np.pi)), "tilt": float(np.radians(rng.uniform(95, 135)))}
    elif task == "safe_place":
        params = {
            "lean": float(np.radians(rng.uniform(0, 12))),
            "lean_direction": float(rng.uniform(0, 2 * np.pi)),
            "yaw": float(rng.uniform(0, 2 * np.pi)),
        }
    else:
        raise ValueError(f"unknown task {task!r}")
    scene_seed = int(rng.integers(2**31 - 1))
    return Case(task, index, function_category, anchor_category, scene_seed, params)


def expert_poses(case: Case, scene) -> np.ndarray:
    """The expert's world-frame key poses (2, 4, 4) for ``case`` in its scene."""
    from cpmlang.sim import reference_poses

    if case.task == "pour":
        return reference_poses.good_pour_poses(scene, **case.params)
    return reference_poses.good_place_poses(scene, **case.params)
