"""What an analytic constraint costs per run, measured alone (issue 19's time target).

Protocol (fixed before the run):

* scenes: the first 12 pour test scenes of ``cpmlang bench obstacles`` (seeds
  :data:`cpmlang.bench.obstacles.SEED_BASE` + i, a wine glass beside A);
* runs: ``run_skill`` of ``skills/pour.cpm`` (three learned constraints for a mug or pan,
  two otherwise) and of ``skills/pour_past.cpm`` (the same and ``clear(F, B)``) with the
  analytic constraints' defaults (guidance scale, projection steps), 5 samples, seed = the scene's index, the default sampler, one
  torch thread, in one process with nothing else running; each pair run 3 times after a
  warm-up run, the fastest of the 3 kept;
* measures: seconds per run (median over scenes) of each skill, and the median over scenes of
  the per-scene ratio guided / plain; the issue's target is at most 1.5.

Usage: ``python studies/guidance_timing.py``; writes ``results/guidance-timing.{json,md}``.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from cpmlang.bench.obstacles import OBSTACLES, SEED_BASE
from cpmlang.bench.report import protocol_bullets, write_result
from cpmlang.compose.pipeline import load_primitives, run_skill
from cpmlang.lang import load_skill
from cpmlang.paths import skills_dir
from cpmlang.sim import make_scene
from cpmlang.tasks import get_task

SCENES = 12
REPEATS = 3


def _fastest(graph, scene, seed: int, primitives) -> float:
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        run_skill(graph, scene, 5, seed=seed, primitives=primitives)
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    torch.set_num_threads(1)
    task = get_task("pour")
    plain, past = (load_skill(str(skills_dir() / f"{name}.cpm")) for name in ("pour", "pour_past"))
    primitives = load_primitives(["align", "tilt", "facing_up"])
    rows = []
    for index in range(SCENES):
        function = task.function_categories[index % len(task.function_categories)]
        anchor = task.anchor_categories[(index // len(task.function_categories)) % len(task.anchor_categories)]
        scene = make_scene(function, anchor, SEED_BASE + index, obstacle=OBSTACLES["pour"])
        run_skill(past, scene, 5, seed=index, primitives=primitives)  # warm-up
        seconds = {"plain": _fastest(plain, scene, index, primitives), "guided": _fastest(past, scene, index, primitives)}
        rows.append(
            {"index": index, "function": function, "anchor": anchor, **seconds, "ratio": seconds["guided"] / seconds["plain"]}
        )
        print(
            f"scene {index} ({function} -> {anchor}): {seconds['plain']:.3f} s plain, {seconds['guided']:.3f} s guided",
            flush=True,
        )
    summary = {
        "plain_median": float(np.median([r["plain"] for r in rows])),
        "guided_median": float(np.median([r["guided"] for r in rows])),
        "ratio_median": float(np.median([r["ratio"] for r in rows])),
        "ratio_max": float(np.max([r["ratio"] for r in rows])),
    }
    lines = [
        "# What the analytic guidance costs per run",
        "",
        "Protocol (fixed before the run; `studies/guidance_timing.py`):",
        "",
    ]
    lines += protocol_bullets(__doc__, "Protocol (fixed before the run):", "Usage:")
    lines += [
        "",
        "| runs | plain (s, median) | with clear (s, median) | ratio (median over scenes) | ratio (largest) |",
        "|---:|---:|---:|---:|---:|",
        f"| {len(rows)} | {summary['plain_median']:.3f} | {summary['guided_median']:.3f} | {summary['ratio_median']:.2f} | {summary['ratio_max']:.2f} |",
    ]
    write_result(
        "guidance-timing", {"summary": summary, "scenes": rows}, "\n".join(lines), command="python studies/guidance_timing.py"
    )


if __name__ == "__main__":
    main()
