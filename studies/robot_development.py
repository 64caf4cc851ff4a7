"""The robot benchmark's development scenes: how each sample ends on the arm, and why (issue 17).

The arm's settings are chosen on these scenes, never on the benchmark's test scenes
(:data:`cpmlang.bench.robot.DEVELOPMENT_SEED_BASE`). Protocol (fixed before the run):

* cases: the first ``--cases`` development scenes of the task, its function categories in turn
  with its anchor categories in turn, as ``cpmlang bench robot`` draws its test scenes;
* trajectories: the shipped primitives composed as ``cpmlang run`` composes them (the task's
  skill, the default sampler), ``--samples`` per case, seed = the case's index;
* execution: :func:`cpmlang.robot.execute_trajectory` on every sample (base chosen, seed 0,
  fingers holding F by friction);
* per sample, beside its outcome: how deep the *sampled* trajectory puts F into A (the deepest
  penetration of F placed at each waypoint the arm follows, and the first waypoint deeper than
  2 mm), which tells a trajectory that pushes F through the fingers from a grip that fails.

Usage: ``python studies/robot_development.py --task safe_place --cases 18 --samples 3``; writes
``results/robot-development-<task>.{json,md}``. Run it from another checkout's root with
``PYTHONPATH=.`` to measure that commit's arm with the same protocol.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from cpmlang.bench.report import protocol_bullets, write_result

DEEP = 0.002  # m of F in A that counts as the trajectory taking F into A


def _penetration(scene, poses: np.ndarray) -> tuple[float, int | None]:
    """The deepest penetration (m, >= 0) of F in A along the waypoints the arm follows, and the
    first file waypoint deeper than :data:`DEEP`."""
    from cpmlang.robot.motion import trajectory_path
    from cpmlang.sim import TaskSimulator
    from cpmlang.sim.bullet import session

    simulator = TaskSimulator(scene)
    transforms, numbers = trajectory_path(simulator, simulator.check_poses(poses))
    depths = []
    with session() as sim:
        anchor, function = simulator.bodies(sim, function_mass=0.0)
        for transform in transforms:
            sim.set_pose(function, simulator.body_pose(transform))
            depths.append(sim.penetration(function, anchor))
    depths = np.array(depths)
    deep = np.flatnonzero(depths > DEEP)
    return float(depths.max()), (int(numbers[deep[0]]) if len(deep) else None)


def run(task_name: str, cases: int, samples: int) -> dict:
    from cpmlang.bench.robot import DEVELOPMENT_SEED_BASE, _case_scenes
    from cpmlang.compose.pipeline import load_primitives, run_skill
    from cpmlang.robot import execute_trajectory
    from cpmlang.tasks import get_task, load_task_skill

    task, graph = get_task(task_name), load_task_skill(task_name)
    primitives = load_primitives([c.relation for c in graph.constraints])
    rows = []
    for index, function, anchor, scene in _case_scenes(task, cases, DEVELOPMENT_SEED_BASE):
        poses = run_skill(graph, scene, samples, seed=index, primitives=primitives).poses
        for rank, sample in enumerate(poses):
            result = execute_trajectory(scene, sample, task, seed=0)
            depth, first = _penetration(scene, sample)
            rows.append(
                {
                    "case": index,
                    "function": function,
                    "anchor": anchor,
                    "rank": rank,
                    "outcome": result.outcome,
                    "message": result.message,
                    "penetration_mm": round(1000 * depth, 1),
                    "first_deep_waypoint": first,
                }
            )
            print(index, function, anchor, rank, result.outcome, result.message[:70], flush=True)
    per_case = {}
    for row in rows:
        per_case.setdefault(row["case"], []).append(row["outcome"])
    summary = {
        "samples_executed": sum(r["outcome"] == "executed" for r in rows),
        "samples": len(rows),
        "cases_with_an_executed_sample": sum("executed" in v for v in per_case.values()),
        "rank0_executed": sum(v[0] == "executed" for v in per_case.values()),
        "cases": len(per_case),
        "outcomes": dict(Counter(r["outcome"] for r in rows)),
        "deep_trajectories_by_outcome": dict(Counter(r["outcome"] for r in rows if r["first_deep_waypoint"] is not None)),
    }
    return {
        "task": task_name,
        "cases": cases,
        "samples": samples,
        "seed_base": DEVELOPMENT_SEED_BASE,
        "summary": summary,
        "rows": rows,
    }


def markdown(data: dict) -> str:
    s = data["summary"]
    lines = [
        f"# The arm on the robot benchmark's development scenes ({data['task']})",
        "",
        "Protocol (fixed before the run; `studies/robot_development.py`):",
        "",
        *protocol_bullets(__doc__, "Protocol (fixed before the run):", "Usage:"),
        "",
        f"- samples executed: {s['samples_executed']} of {s['samples']}; cases with an executed sample: "
        f"{s['cases_with_an_executed_sample']} of {s['cases']}; rank 0 executed: {s['rank0_executed']} of {s['cases']}",
        f"- outcomes: {', '.join(f'{k} {v}' for k, v in sorted(s['outcomes'].items()))}",
        f"- samples whose sampled trajectory puts F more than {1000 * DEEP:.0f} mm into A, by outcome: "
        + (", ".join(f"{k} {v}" for k, v in sorted(s["deep_trajectories_by_outcome"].items())) or "none"),
        "",
        "| case | F | A | rank | outcome | F in A (mm, deepest) | first waypoint > 2 mm | message |",
        "|---:|---|---|---:|---|---:|---:|---|",
    ]
    for r in data["rows"]:
        first = "" if r["first_deep_waypoint"] is None else r["first_deep_waypoint"]
        lines.append(
            f"| {r['case']} | {r['function']} | {r['anchor']} | {r['rank']} | {r['outcome']} | {r['penetration_mm']} | {first} | {r['message']} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="safe_place")
    parser.add_argument("--cases", type=int, default=18)
    parser.add_argument("--samples", type=int, default=3)
    parser.add_argument("--out", default="results")
    args = parser.parse_args()
    data = run(args.task, args.cases, args.samples)
    command = f"python studies/robot_development.py --task {args.task} --cases {args.cases} --samples {args.samples}"
    write_result(f"robot-development-{args.task}", data, markdown(data), args.out, command=command)


if __name__ == "__main__":
    main()
