"""Diagnostic behind READING.md: why CPM scores ~0 on the held-out pan category.

Takes the `cpu` run's `pour/category:pan/cpm` primitives from the cache (never retrains) and
samples 4 of its seed-0 test cases x 5 samples three ways: as benchmarked (DDIM-20, the full
pour skill), with the paper's 200-step DDPM, and without `facing_up` (the shipped
`skills/pour_no_handle.cpm`). Prints the task score, F's end height relative to the
demonstration's, and F's tilt. This is a diagnosis on test cases, not a tuned result: the
tables keep the benchmarked configuration.

Run from the repository root after `cpmlang bench tables --scale cpu`:
    python results/bench/diagnose_pan.py > results/bench/diagnose_pan.txt
"""

import glob

import numpy as np
import torch

from cpmlang.baselines import build_method
from cpmlang.baselines.cpm import load_task_skill, skill_supported
from cpmlang.baselines.data import split_demonstrations
from cpmlang.bench.experiments import draw_cases
from cpmlang.compose.pipeline import run_skill
from cpmlang.lang import load_skill
from cpmlang.paths import skills_dir
from cpmlang.sim import score_trajectories

torch.set_num_threads(1)
folder = sorted(glob.glob("runs/bench/cpu/models/pour__category-pan__cpm-*/artifacts"))[-1]
cpm = build_method("cpm").load(folder)
graph = load_task_skill("pour")
no_handle = load_skill(skills_dir() / "pour_no_handle.cpm")
test = split_demonstrations("data", "pour", "category:pan")["test"]
cases = draw_cases(test, "pour", "category:pan", 0, 4, lambda scene: skill_supported(graph, scene))
print(f"models: {folder}; {len(cases)} test cases x 5 samples")
for name, skill, sampler, steps in [("as benchmarked (DDIM-20, align + tilt + facing_up)", graph, "ddim", 20),
                                    ("DDPM-200, align + tilt + facing_up", graph, "ddpm", None),
                                    ("DDIM-20, align + tilt (facing_up dropped)", no_handle, "ddim", 20)]:
    heights, tilts, scores, penetrating = [], [], [], 0
    for index, (demo, scene) in enumerate(cases):
        poses = run_skill(skill, scene, 5, seed=index, sampler=sampler, steps=steps, primitives=cpm.primitives, rank=False).poses
        centroid = np.append(scene.function.centroid, 1.0)
        heights += [(pose[1] @ centroid)[2] - (demo.poses[1] @ centroid)[2] for pose in poses]
        tilts += [np.degrees(np.arccos(np.clip(pose[1][2, 2], -1.0, 1.0))) for pose in poses]
        results = score_trajectories(scene, "pour", poses)
        scores += [r.score for r in results]
        penetrating += sum(bool(r.details.get("interpenetration")) for r in results)
    demo_tilts = [np.degrees(np.arccos(np.clip(d.poses[1][2, 2], -1.0, 1.0))) for d, _ in cases]
    print(f"{name}: score {np.mean(scores):.1f}; interpenetrating {penetrating}/{len(scores)}; "
          f"F's end height minus the demonstration's {100 * np.mean(heights):+.1f} cm; "
          f"tilt {np.mean(tilts):.0f} deg (demonstrations {np.mean(demo_tilts):.0f})")
