"""Issue 15: which change to the pour world makes a wide anchor refuse an average pose?

World v2 fails its gates (``results/gates.md``): an average pose (F upside down above A's
centroid) empties into pots and most bowls. This study measures candidate changes of the pour
score's physics on *validation* scenes (fresh candidates of the data generator's plan with a base
seed no dataset uses), never on the benchmark's test cases.

Protocol (fixed before the run):

* **scenes**: candidates ``plan_case("pour", i, VAL_SEED)`` for ``i < --scenes`` (the data
  generator's draw of categories and seeds; the expert's parameters of the plan are ignored);
* **references**, with ``data/pour``'s demonstrations in the current world: for a scene with F
  of category c, the demonstrations whose F is not c (as a novel-category split trains):
  the average pose (:func:`cpmlang.baselines.average_pose.mean_pose` of their object-frame
  start and end poses) and ``--replay`` of them drawn at random (seed = scene index);
* **expert**: ``--expert`` fresh draws of :meth:`Pour.draw_params` per scene (seed = scene
  index), each scored, for the success rate the data generator would see;
* **variants** (``VARIANTS``): the score's physics, one change at a time;
* **measures**: per variant and anchor group (wide: bowl, pot; narrow: mug, cup), the mean
  score of the average pose and of replay and the expert's success rate (score >= 70), with
  95% bootstrap intervals over scenes.

Usage::

    python studies/world_gate_levers.py --scenes 40 --workers 2 --out results   # results/world-gate-levers.*
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np

VAL_SEED = 9151
WIDE = ("bowl", "pot")
VARIANTS = {
    "v2": {},
    "restitution-0.3": {"restitution": 0.3},
    "restitution-0.5": {"restitution": 0.5},
}


def _references(data_dir: str) -> dict:
    """Object-frame poses (n, 2, 4, 4) and F categories of every pour demonstration."""
    from cpmlang.baselines.data import object_frame_poses
    from cpmlang.data.generate import load_demonstrations

    poses, categories = [], []
    for demo in load_demonstrations(data_dir, "pour"):
        scene = demo.to_scene()
        poses.append(object_frame_poses(demo.poses, scene.anchor.centroid, scene.function.centroid))
        categories.append(demo.function_category)
    return {"poses": np.stack(poses), "categories": np.array(categories)}


def _score_scene(job: tuple) -> dict:
    index, trajectories, names = job
    from cpmlang.data.experts import plan_case
    from cpmlang.sim import make_scene
    from cpmlang.sim.trials import TaskSimulator
    from cpmlang.tasks.pour import Pour, PourPhysics
    from cpmlang.tasks.scoring import score_on

    case = plan_case("pour", index, VAL_SEED)
    scene = make_scene(case.function_category, case.anchor_category, case.scene_seed)
    out = {"index": index, "function": case.function_category, "anchor": case.anchor_category, "scores": {}}
    for variant, changes in VARIANTS.items():
        task = Pour(replace(PourPhysics(), **changes))
        simulator = TaskSimulator(scene)
        scores = {name: [] for name in set(names)}
        for name, poses in zip(names, trajectories):
            if name == "expert":
                poses = task.expert_poses(scene, **poses)
            else:
                poses = _to_world(poses, scene)
            scores[name].append(score_on(simulator, task, poses).score)
        out["scores"][variant] = scores
    return out


def _to_world(poses, scene):
    from cpmlang.baselines.data import object_frame_to_world

    return object_frame_to_world(poses, scene.anchor.centroid, scene.function.centroid)


def main(argv=None) -> int:
    from cpmlang.baselines.average_pose import mean_pose
    from cpmlang.bench.intervals import bootstrap_interval
    from cpmlang.bench.report import write_result
    from cpmlang.data.experts import plan_case
    from cpmlang.parallel import make_executor
    from cpmlang.tasks.pour import Pour

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data")
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--replay", type=int, default=3)
    parser.add_argument("--expert", type=int, default=3)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)

    references = _references(args.data)
    jobs = []
    for index in range(args.scenes):
        case = plan_case("pour", index, VAL_SEED)
        others = references["poses"][references["categories"] != case.function_category]
        rng = np.random.default_rng(index)
        average = np.stack([mean_pose(others[:, 0]), mean_pose(others[:, 1])])
        replays = others[rng.choice(len(others), args.replay, replace=False)]
        experts = [Pour().draw_params(rng) for _ in range(args.expert)]
        trajectories = [average, *replays, *experts]
        names = ["average_pose"] + ["replay"] * args.replay + ["expert"] * args.expert
        jobs.append((index, trajectories, names))
    results = list(make_executor("local", args.workers).map_unordered(_score_scene, jobs))
    results.sort(key=lambda r: r["index"])

    table = {}
    for variant in VARIANTS:
        for group in ("wide", "narrow", "all"):
            mine = [r for r in results if group == "all" or (r["anchor"] in WIDE) == (group == "wide")]
            if not mine:
                continue
            row = {"scenes": len(mine)}
            for key, values in (
                ("average_pose", [r["scores"][variant]["average_pose"][0] for r in mine]),
                ("replay", [np.mean(r["scores"][variant]["replay"]) for r in mine]),
                ("expert_success", [100.0 * np.mean(np.array(r["scores"][variant]["expert"]) >= 70) for r in mine]),
            ):
                row[key] = float(np.mean(values))
                row[f"{key}_ci"] = bootstrap_interval(np.asarray(values, float))
            table.setdefault(variant, {})[group] = row

    def cell(row, key):
        low, high = row[f"{key}_ci"]
        return f"{row[key]:.1f} [{low:.1f}, {high:.1f}]"

    lines = [
        "# World levers: what makes a wide pour anchor refuse the average pose (validation scenes)",
        "",
        (__doc__ or "").split("Protocol (fixed before the run):")[1].split("Usage::")[0].strip(),
        "",
        "| variant | anchors | scenes | average pose | replay | expert success % |",
        "|---|---|---:|---|---|---|",
    ]
    for variant, groups in table.items():
        for group, row in groups.items():
            lines.append(
                f"| {variant} | {group} | {row['scenes']} | {cell(row, 'average_pose')} | {cell(row, 'replay')} "
                f"| {cell(row, 'expert_success')} |"
            )
    command = "python studies/world_gate_levers.py " + " ".join(argv if argv is not None else sys.argv[1:])
    write_result(
        "world-gate-levers", {"variants": VARIANTS, "table": table, "scenes": results}, "\n".join(lines), args.out, command
    )
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
