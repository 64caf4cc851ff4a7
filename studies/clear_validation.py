"""How ``clear`` should act, chosen on validation scenes only (issue 19).

Protocol (fixed before the run):

* scenes: the first ``--scenes`` (20) pour *validation* scenes of ``cpmlang bench obstacles``
  (seeds :data:`cpmlang.bench.obstacles.VALIDATION_SEED_BASE` + i, a wine glass beside A); no
  test scene is used;
* runs: ``skills/pour.cpm`` (plain) and ``skills/pour_past.cpm`` in each variant of
  :data:`VARIANTS` (guidance scale while sampling, projection steps after it, points of F in
  the energy), 5 samples, seed = the scene's index, the default sampler;
* measures: the share of samples whose F touches B (``cpmlang eval``'s contact check), the mean
  score counting a touch as 0, and the success rate, over the 100 samples.

Usage: ``python studies/clear_validation.py [--scenes N]``; writes
``results/clear-validation.{json,md}``.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from cpmlang.bench.obstacles import OBSTACLES, VALIDATION_SEED_BASE
from cpmlang.bench.report import protocol_bullets, write_result
from cpmlang.compose import analytic
from cpmlang.compose.pipeline import run_skill
from cpmlang.lang import load_skill
from cpmlang.paths import skills_dir
from cpmlang.sim import make_scene
from cpmlang.tasks import get_task, score_trajectories

# name: (skill, guidance scale, projection steps, points of F)
VARIANTS = {
    "plain": ("pour", 0.0, 0, 256),
    "guidance 1, no projection, 64 points": ("pour_past", 1.0, 0, 64),
    "guidance 1, 8 projection steps, 64 points": ("pour_past", 1.0, 8, 64),
    "8 projection steps alone, 64 points": ("pour_past", 0.0, 8, 64),
    "8 projection steps alone, 256 points": ("pour_past", 0.0, 8, 256),
    "16 projection steps alone, 256 points": ("pour_past", 0.0, 16, 256),
    "guidance 1, 16 projection steps, 256 points": ("pour_past", 1.0, 16, 256),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    task = get_task("pour")
    rows = {}
    for name, (skill, scale, steps, points) in VARIANTS.items():
        analytic.FUNCTION_POINTS = points  # read when a run builds its guidance
        graph = load_skill(str(skills_dir() / f"{skill}.cpm"))
        touches, scores, successes = [], [], []
        for index in range(args.scenes):
            function = task.function_categories[index % len(task.function_categories)]
            anchor = task.anchor_categories[(index // len(task.function_categories)) % len(task.anchor_categories)]
            scene = make_scene(function, anchor, VALIDATION_SEED_BASE + index, obstacle=OBSTACLES["pour"])
            result = run_skill(graph, scene, 5, seed=index, guidance_scale=scale, projection_steps=steps)
            for trial in score_trajectories(scene, task, result.poses):
                touches.append(trial.details.get("contact_with") is not None)
                scores.append(trial.score)
                successes.append(trial.success)
        rows[name] = {
            "skill": skill,
            "guidance_scale": scale,
            "projection_steps": steps,
            "function_points": points,
            "samples": len(scores),
            "touches": float(np.mean(touches)),
            "mean_score": float(np.mean(scores)),
            "success": float(np.mean(successes)),
        }
        print(f"{name}: {rows[name]}", flush=True)
    lines = [
        "# How `clear` acts: guidance, projection, points (validation scenes only)",
        "",
        "Protocol (fixed before the run):",
        "",
    ]
    lines += protocol_bullets(__doc__, "Protocol (fixed before the run):", "Usage:")
    lines += ["", "| variant | samples | touch B | mean score (touch = 0) | success |", "|---|---:|---:|---:|---:|"]
    for name, row in rows.items():
        lines.append(
            f"| {name} | {row['samples']} | {100 * row['touches']:.0f}% | {row['mean_score']:.1f} | {100 * row['success']:.0f}% |"
        )
    write_result(
        "clear-validation",
        {"scenes": args.scenes, "variants": rows},
        "\n".join(lines),
        None,
        command="python studies/clear_validation.py",
    )


if __name__ == "__main__":
    main()
