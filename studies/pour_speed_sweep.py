"""Where a pour trial's time goes, and what the cheap ways to cut it cost in score (issue 15, item 4).

Protocol (fixed before the run):

* trajectories: ``cpmlang bench world``'s reference trajectories (the pre-v2 experts, which
  nearly always succeed, so the physics runs its full course) on its six pour pairs
  (:data:`cpmlang.bench.world.POUR_PAIRS`), scene seeds 0-2: 18 trials;
* settings: the default physics (:class:`cpmlang.tasks.pour.PourPhysics`), the reference
  physics, and one change at a time to the default: a time step of 1/120 s instead of 1/240,
  twice the rotation speed of the servo, Bullet's cone friction off, and 150 particles (with
  the reference physics at 150 particles as their reference);
* measures: seconds per trial (median, one process, the scene's particles already settled),
  the mean score, and each trajectory's score against the reference physics at the same
  particle count (mean and largest absolute difference, and how many differ by more than 2
  points, the issue's bound).

Usage: ``python studies/pour_speed_sweep.py``; writes ``results/pour-speed-sweep.{json,md}``.
"""

from __future__ import annotations

import time

import numpy as np

import cpmlang.tasks.pour as pour
from cpmlang.bench.report import protocol_bullets, write_result
from cpmlang.bench.world import POUR_PAIRS, reference_poses
from cpmlang.sim import TaskSimulator, make_scene
from cpmlang.tasks.pour import Pour, PourPhysics

SEEDS = 3
# (label, reference physics?, PourPhysics changes, module constants, cone friction)
SETTINGS = [
    ("reference, 60 particles", True, {}, {}, True),
    ("default, 60 particles", False, {}, {}, True),
    ("default, time step 1/120 s", False, {}, {"TIMESTEP": 1 / 120}, True),
    ("default, rotation twice as fast", False, {}, {"ROTATION_SPEED": np.pi}, True),
    ("default, cone friction off", False, {}, {}, False),
    ("reference, 150 particles", True, {"particles": 150}, {}, True),
    ("default, 150 particles", False, {"particles": 150}, {}, True),
]


def _cases():
    return [
        (f"{f} -> {a} #{seed}", scene, reference_poses(pour.TASK, scene, seed))
        for f, a in POUR_PAIRS
        for seed in range(SEEDS)
        for scene in [make_scene(f, a, seed)]
    ]


def main() -> None:
    cases = _cases()
    defaults = {name: getattr(pour, name) for name in ("TIMESTEP", "ROTATION_SPEED")}
    new_world = pour._new_world
    results = {}
    for label, reference, changes, constants, cone in SETTINGS:
        for name, value in {**defaults, **constants}.items():
            setattr(pour, name, value)

        def world(sim, physics, cone=cone):
            new_world(sim, physics)
            sim.setPhysicsEngineParameter(enableConeFriction=int(cone))

        pour._new_world = world
        task = Pour(PourPhysics.reference(**changes) if reference else PourPhysics(**changes))
        rows = []
        for name, scene, poses in cases:
            simulator = TaskSimulator(scene)
            task.score(simulator, poses)  # settles the scene's particles (default physics)
            start = time.perf_counter()
            result = task.score(simulator, poses)
            rows.append({"case": name, "seconds": time.perf_counter() - start, "score": result.score})
        results[label] = rows
        print(label, f"{np.median([r['seconds'] for r in rows]):.3f} s", flush=True)
    pour._new_world = new_world
    for name, value in defaults.items():
        setattr(pour, name, value)
    summary = {}
    for label, rows in results.items():
        basis = results["reference, 150 particles" if "150" in label else "reference, 60 particles"]
        differences = np.array([r["score"] - b["score"] for r, b in zip(rows, basis)])
        summary[label] = {
            "seconds_median": float(np.median([r["seconds"] for r in rows])),
            "mean_score": float(np.mean([r["score"] for r in rows])),
            "mean_abs_difference": float(np.abs(differences).mean()),
            "largest_abs_difference": float(np.abs(differences).max()),
            "beyond_2_points": int((np.abs(differences) > 2).sum()),
        }
    lines = [
        "# Pour trials: time and score under cheaper physics",
        "",
        "Protocol (fixed before the run; `studies/pour_speed_sweep.py`):",
        "",
    ]
    lines += protocol_bullets(__doc__, "Protocol (fixed before the run):", "Usage:")
    lines += [
        "",
        "| setting | s per trial (median) | mean score | vs its reference: mean abs difference | largest | trials beyond 2 points |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for label, s in summary.items():
        lines.append(
            f"| {label} | {s['seconds_median']:.3f} | {s['mean_score']:.1f} | {s['mean_abs_difference']:.1f} | "
            f"{s['largest_abs_difference']:.1f} | {s['beyond_2_points']} of {len(cases)} |"
        )
    write_result(
        "pour-speed-sweep",
        {"summary": summary, "trials": results},
        "\n".join(lines),
        command="python studies/pour_speed_sweep.py",
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
