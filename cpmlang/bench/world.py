"""``cpmlang bench world``: what the simulated world costs.

Measures ms per generated object (per category), ms per scene (with and without generating
its objects), s per pour trial (the default physics, and the reference physics of
:class:`cpmlang.tasks.pour.PourPhysics` on the same trajectories, with the scores' difference)
and ms per placement trial (good trajectories, :func:`reference_poses`, so the physics runs its
full course), and writes
``results/world.json`` and ``results/world.md`` with the command and the commit.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

# (function, anchor) pairs timed for each task: the objects with the most collision pieces
# (pot, wine glass, pan) are among them, and pour's narrow anchors (mug, cup), so the numbers
# are not the easy cases.
POUR_PAIRS = [("mug", "bowl"), ("wine_glass", "pot"), ("pan", "pot"), ("bowl", "mug"), ("mug", "cup"), ("wine_glass", "mug")]
PLACE_PAIRS = [("knife", "mug"), ("scissors", "cup"), ("fork", "cup"), ("flashlight", "mug")]
PAIRS = {"pour": POUR_PAIRS, "safe_place": PLACE_PAIRS}


def reference_poses(task, scene, seed: int) -> np.ndarray:
    """A good trajectory for the timing trials, so that the physics runs its full course: the
    pre-v2 experts, whose draws nearly always succeed (pour: from the seed's side, tilt 95-135
    degrees, aiming A's middle; safe_place: a lean of up to 12 degrees, any yaw, centred)."""
    rng = np.random.default_rng(seed)
    if task.name == "pour":
        return task.expert_poses(scene, side_angle=float(rng.uniform(0, 2 * np.pi)), tilt=float(np.radians(rng.uniform(95, 135))))
    lean, direction, yaw = np.radians(rng.uniform(0, 12)), rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)
    return task.expert_poses(scene, lean=float(lean), lean_direction=float(direction), yaw=float(yaw))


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
    from cpmlang.tasks.pour import Pour, PourPhysics

    generation = benchmark_generation(object_seeds)
    scene_s, render_s = [], []
    # pour: the default physics in a fresh simulator (its particles settle in the trial) and in
    # one that has settled them before (a benchmark's later samples of a scene), and the
    # reference physics (module cpmlang.tasks.pour, "Speed"), on the same trajectories.
    trial_s: dict[str, list[float]] = {"pour": [], "pour_settled": [], "pour_reference": [], "safe_place": []}
    trial_scores: dict[str, list[float]] = {key: [] for key in trial_s}
    make_scene("mug", "bowl", 10_000)  # warm-up: imports, first connection
    reference_pour = Pour(PourPhysics.reference())
    for name, pairs in PAIRS.items():
        task = get_task(name)
        for function, anchor in pairs:
            for seed in range(seeds):
                seconds, scene = _timed(make_scene, function, anchor, seed)
                scene_s.append(seconds)
                # Again with the two objects already generated (memoised): rendering alone.
                render_s.append(_timed(make_scene, function, anchor, seed)[0])
                poses = reference_poses(task, scene, seed)
                simulator = TaskSimulator(scene)
                runs = [(name, task, simulator)]
                if name == "pour":
                    runs += [("pour_settled", task, simulator), ("pour_reference", reference_pour, TaskSimulator(scene))]
                for key, scorer, sim in runs:
                    seconds, result = _timed(scorer.score, sim, poses)
                    trial_s[key].append(seconds)
                    trial_scores[key].append(result.score)
    pour_s, place_s = trial_s["pour"], trial_s["safe_place"]
    difference = np.abs(np.subtract(trial_scores["pour"], trial_scores["pour_reference"]))
    physics = PourPhysics()
    data = {
        "ms_per_object": {k: round(v, 2) for k, v in generation.items()},
        "ms_per_scene": round(1000 * float(np.mean(scene_s)), 1),
        "ms_per_scene_render": round(1000 * float(np.mean(render_s)), 1),
        "s_per_pour_trial": round(float(np.median(pour_s)), 3),
        "s_per_pour_trial_max": round(float(np.max(pour_s)), 3),
        "s_per_pour_trial_settled": round(float(np.median(trial_s["pour_settled"])), 3),
        "s_per_pour_trial_reference": round(float(np.median(trial_s["pour_reference"])), 3),
        "ms_per_place_trial": round(1000 * float(np.median(place_s)), 1),
        "ms_per_place_trial_max": round(1000 * float(np.max(place_s)), 1),
        "reference_pour_mean_score": round(float(np.mean(trial_scores["pour"])), 1),
        "reference_pour_mean_score_reference_physics": round(float(np.mean(trial_scores["pour_reference"])), 1),
        "pour_score_difference_max": round(float(difference.max()), 1),
        "pour_score_difference_mean": round(float(difference.mean()), 2),
        "reference_place_mean_score": round(float(np.mean(trial_scores["safe_place"])), 1),
        "pour_scores": {key: [round(v, 1) for v in trial_scores[key]] for key in ("pour", "pour_reference")},
        "pour_physics": physics.__dict__,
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
        f"| pour trial ({physics.particles} particles, PyBullet; particles settle in the trial) | {data['s_per_pour_trial']} s (max {data['s_per_pour_trial_max']} s) |",
        f"| pour trial, particles settled before (a scene's later samples) | {data['s_per_pour_trial_settled']} s |",
        f"| pour trial, reference physics (20 solver iterations, full settle and hold in every trial) | {data['s_per_pour_trial_reference']} s |",
        f"| safe_place trial (kinematic sweep) | {data['ms_per_place_trial']} ms (max {data['ms_per_place_trial_max']} ms) |",
        "",
        "Times are medians over the trials, on one process. Reference trajectories (the pre-v2 experts: pour "
        "tilting 95-135 degrees aimed at A's middle, safe_place leaning up to 12 degrees, centred) scored "
        f"{data['reference_pour_mean_score']} (pour) and {data['reference_place_mean_score']} (safe_place) on average; "
        f"pour with the reference physics {data['reference_pour_mean_score_reference_physics']}, the same trajectories "
        f"differing by {data['pour_score_difference_mean']} points on average and {data['pour_score_difference_max']} at most.",
        "",
        "| category | ms per object |",
        "|---|---|",
        *[f"| {k} | {v} |" for k, v in data["ms_per_object"].items()],
    ]
    write_result("world", data, "\n".join(lines), out_dir, command="cpmlang bench world")
    return data
