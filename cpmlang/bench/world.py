"""``cpmlang bench world``: what the simulated world costs.

Measures ms per generated object (per category), ms per scene (with and without generating
its objects), s per pour trial and
ms per placement trial (the task's expert poses, :meth:`cpmlang.tasks.Task.expert_poses`, so
the physics runs its full course), and writes
``results/world.json`` and ``results/world.md`` with the command and the commit.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

# (function, anchor) pairs timed for each task: the objects with the most collision pieces
# (pot, wine glass, pan) are among them, so the numbers are not the easy cases.
POUR_PAIRS = [("mug", "bowl"), ("wine_glass", "pot"), ("pan", "pot"), ("bowl", "mug")]
PLACE_PAIRS = [("knife", "mug"), ("scissors", "cup"), ("fork", "cup"), ("flashlight", "mug")]
PAIRS = {"pour": POUR_PAIRS, "safe_place": PLACE_PAIRS}  # each trial: the task's expert poses for the seed


def _timed(function, *args, **kwargs) -> tuple[float, object]:
    start = time.perf_counter()
    result = function(*args, **kwargs)
    return time.perf_counter() - start, result


def run_world_benchmark(out_dir: str | Path = "results", seeds: int = 3, object_seeds: int = 10) -> dict:
    """Time the world's pieces; write ``<out_dir>/world.json`` and ``world.md``; return the data.

    Args:
        out_dir: results folder.
        seeds: scene seeds per (function, anchor) pair for the scene and trial timings.
        object_seeds: objects per category for the generation timing.
    """
    from cpmlang.bench.report import write_result
    from cpmlang.objects.timing import benchmark_generation
    from cpmlang.sim import TaskSimulator, make_scene
    from cpmlang.tasks import get_task

    generation = benchmark_generation(object_seeds)
    scene_s, render_s = [], []
    trial_s: dict[str, list[float]] = {task: [] for task in PAIRS}
    trial_scores: dict[str, list[float]] = {task: [] for task in PAIRS}
    make_scene("mug", "bowl", 10_000)  # warm-up: imports, first connection
    for name, pairs in PAIRS.items():
        task = get_task(name)
        for function, anchor in pairs:
            for seed in range(seeds):
                seconds, scene = _timed(make_scene, function, anchor, seed)
                scene_s.append(seconds)
                # Again with the two objects already generated (memoised): rendering alone.
                render_s.append(_timed(make_scene, function, anchor, seed)[0])
                simulator = TaskSimulator(scene)
                poses = task.expert_poses(scene, **task.draw_params(np.random.default_rng(seed)))
                seconds, result = _timed(task.score, simulator, poses)
                trial_s[name].append(seconds)
                trial_scores[name].append(result.score)
    pour_s, place_s = trial_s["pour"], trial_s["safe_place"]
    pour_scores, place_scores = trial_scores["pour"], trial_scores["safe_place"]
    data = {
        "ms_per_object": {k: round(v, 2) for k, v in generation.items()},
        "ms_per_scene": round(1000 * float(np.mean(scene_s)), 1),
        "ms_per_scene_render": round(1000 * float(np.mean(render_s)), 1),
        "s_per_pour_trial": round(float(np.mean(pour_s)), 3),
        "s_per_pour_trial_max": round(float(np.max(pour_s)), 3),
        "ms_per_place_trial": round(1000 * float(np.mean(place_s)), 1),
        "ms_per_place_trial_max": round(1000 * float(np.max(place_s)), 1),
        "reference_pour_mean_score": round(float(np.mean(pour_scores)), 1),
        "reference_place_mean_score": round(float(np.mean(place_scores)), 1),
        "trials": {"scenes": len(render_s), "pour": len(pour_s), "safe_place": len(place_s)},
        "pairs": {"pour": POUR_PAIRS, "safe_place": PLACE_PAIRS},
    }
    lines = [
        "# World timings",
        "",
        "| what | time |",
        "|---|---|",
        f"| scene (make_scene: generate A and F, render, label) | {data['ms_per_scene']} ms |",
        f"| scene render alone (3 cameras at 320x240, labels, objects already generated) | {data['ms_per_scene_render']} ms |",
        f"| pour trial (60 particles, PyBullet) | {data['s_per_pour_trial']} s (max {data['s_per_pour_trial_max']} s) |",
        f"| safe_place trial (kinematic sweep) | {data['ms_per_place_trial']} ms (max {data['ms_per_place_trial_max']} ms) |",
        "",
        f"Hand-computed reference trajectories scored {data['reference_pour_mean_score']} (pour) and "
        f"{data['reference_place_mean_score']} (safe_place) on average over these trials.",
        "",
        "| category | ms per object |",
        "|---|---|",
        *[f"| {k} | {v} |" for k, v in data["ms_per_object"].items()],
    ]
    write_result("world", data, "\n".join(lines), out_dir, command="cpmlang bench world")
    return data
