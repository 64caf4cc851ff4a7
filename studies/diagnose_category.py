"""Diagnostic behind READING.md: why CPM fails on a held-out pour category (pan, wine_glass).

Takes the `cpu` run's `pour/category:<name>/cpm` primitives from the cache (never retrains) and
samples 4 of its seed-0 test cases x 5 samples several ways: as benchmarked (DDIM-20, the full
pour skill), with the paper's 200-step DDPM, without `facing_up` (the shipped
`skills/pour_no_handle.cpm`; only where F has a handle), and each of `align` and `tilt` alone.
Prints the task score, how many samples interpenetrate A, F's end height and where F's rim
centroid ends relative to the demonstration's, and F's tilt. This is a diagnosis on test
cases, not a tuned result: the tables keep the benchmarked configuration.

Run from the repository root after `cpmlang bench tables --scale cpu`:
    python studies/diagnose_category.py pan > results/bench/diagnose_pan.txt
    python studies/diagnose_category.py wine_glass > results/bench/diagnose_wine_glass.txt
"""

import glob
import sys

import numpy as np
import torch

from cpmlang.baselines import build_method
from cpmlang.baselines.data import split_demonstrations
from cpmlang.bench.jobs import draw_cases
from cpmlang.compose.pipeline import run_skill
from cpmlang.lang import load_skill
from cpmlang.paths import skills_dir
from cpmlang.tasks import load_task_skill, score_trajectories, skill_supported

category = sys.argv[1] if len(sys.argv) > 1 else "pan"
torch.set_num_threads(1)
folder = sorted(glob.glob(f"runs/bench/cpu/models/pour__category-{category}__cpm-*/artifacts"))[-1]
cpm = build_method("cpm").load(folder)
graph = load_task_skill("pour")
no_handle = load_skill(skills_dir() / "pour_no_handle.cpm")
alone = {r: graph.reweighted({o: 0.0 for o in graph.relations if o != r}) for r in ("align", "tilt")}
test = split_demonstrations("data", "pour", f"category:{category}")["test"]
cases = draw_cases(test, "pour", f"category:{category}", 0, 4, lambda scene: skill_supported(graph, scene))
has_handle = all("handle" in scene.function.part_names for _, scene in cases)
print(f"models: {folder}; {len(cases)} test cases x 5 samples")
configurations = [
    ("as benchmarked (DDIM-20, the pour skill)", graph, "ddim", 20),
    ("DDPM-200, the pour skill", graph, "ddpm", None),
]
if has_handle:
    configurations.append(("DDIM-20, align + tilt (facing_up dropped)", no_handle, "ddim", 20))
configurations += [(f"DDIM-20, {r} alone", skill, "ddim", 20) for r, skill in alone.items()]
for name, skill, sampler, steps in configurations:
    heights, rims, tilts, scores, penetrating = [], [], [], [], 0
    for index, (demo, scene) in enumerate(cases):
        poses = run_skill(skill, scene, 5, seed=index, sampler=sampler, steps=steps, primitives=cpm.primitives, rank=False).poses
        centroid = np.append(scene.function.centroid, 1.0)
        rim = np.append(scene.function.part_points("rim").mean(axis=0), 1.0)
        heights += [(pose[1] @ centroid)[2] - (demo.poses[1] @ centroid)[2] for pose in poses]
        rims += [np.linalg.norm((pose[1] @ rim)[:3] - (demo.poses[1] @ rim)[:3]) for pose in poses]
        tilts += [np.degrees(np.arccos(np.clip(pose[1][2, 2], -1.0, 1.0))) for pose in poses]
        results = score_trajectories(scene, "pour", poses)
        scores += [r.score for r in results]
        penetrating += sum(bool(r.details.get("interpenetration")) for r in results)
    demo_tilts = [np.degrees(np.arccos(np.clip(d.poses[1][2, 2], -1.0, 1.0))) for d, _ in cases]
    print(
        f"{name}: score {np.mean(scores):.1f}; interpenetrating {penetrating}/{len(scores)}; "
        f"F's end height minus the demonstration's {100 * np.mean(heights):+.1f} cm; "
        f"F's rim centroid {100 * np.median(rims):.1f} cm (median) from the demonstration's; "
        f"tilt {np.mean(tilts):.0f} deg (demonstrations {np.mean(demo_tilts):.0f})"
    )
