"""``cpmlang bench perception``: what predicted part masks, depth noise and dropout cost CPM.

The same held-out scenes (each a demonstration's objects, poses and cameras, re-rendered from
its seeds) are run through ``cpmlang run``'s pipeline under four conditions: the renderer's
true part masks; masks predicted by the shipped segmenter; true masks on a cloud rendered with
depth noise and point dropout; and predicted masks on that noisy cloud. Every sample is
simulated and scored.
"""

from __future__ import annotations

import numpy as np
import torch

CONDITIONS = [
    # name, depth noise (m), dropout, predicted masks
    ("true masks", 0.0, 0.0, False),
    ("predicted masks", 0.0, 0.0, True),
    ("true masks, noise 3 mm + dropout 30%", 0.003, 0.3, False),
    ("predicted masks, noise 3 mm + dropout 30%", 0.003, 0.3, True),
]


def run_perception_benchmark(data_dir: str = "data", cases: dict | None = None, samples: int = 5, split: str = "instance", out_dir=None) -> dict:
    from cpmlang.bench.report import write_result
    from cpmlang.bench.sampler import test_scenes
    from cpmlang.compose.pipeline import load_primitives, run_skill
    from cpmlang.errors import CpmError
    from cpmlang.lang import load_skill
    from cpmlang.paths import skills_dir
    from cpmlang.perception.raw_scene import relabel_scene
    from cpmlang.perception.segmenter import load_segmenter
    from cpmlang.sim import make_scene, score_trajectory

    torch.set_num_threads(1)
    cases = cases or {"pour": 10, "safe_place": 20}
    segmenter = load_segmenter()
    rows = []
    for task, count in cases.items():
        graph = load_skill(skills_dir() / f"{task}.cpm")
        primitives = load_primitives([c.relation for c in graph.constraints])
        demos = test_scenes(data_dir, task, count, split)
        for name, noise, dropout, predicted in CONDITIONS:
            scores, successes, failed = [], [], 0
            for demo in demos:
                scene = make_scene(demo.function_category, demo.anchor_category, demo.scene_seed, noise=noise, dropout=dropout)
                if predicted:
                    relabel_scene(scene, segmenter)
                try:
                    result = run_skill(graph, scene, samples, seed=0, primitives=primitives)
                except CpmError:  # a required part the segmenter did not find: the run fails
                    failed += 1
                    scores += [0.0] * samples
                    successes += [False] * samples
                    continue
                for pose in result.poses:
                    trial = score_trajectory(scene, task, pose)
                    scores.append(trial.score)
                    successes.append(trial.success)
            rows.append({"task": task, "condition": name, "cases": len(demos), "samples": samples,
                         "score": float(np.mean(scores)), "success_rate": float(np.mean(successes)), "runs_failed": failed})
    lines = ["# Perception robustness", "",
             "CPM on held-out scenes (novel instances), K = 5 samples each, every sample simulated. "
             "A run fails (scores 0) when the segmenter misses a part that a required constraint needs.", "",
             "| task | condition | cases | task score | success | failed runs |", "|---|---|---:|---:|---:|---:|"]
    for row in rows:
        lines.append(f"| {row['task']} | {row['condition']} | {row['cases']} | {row['score']:.1f} | {row['success_rate']:.0%} | {row['runs_failed']} |")
    data = {"split": split, "rows": rows}
    write_result("perception", data, "\n".join(lines), out_dir, command=f"cpmlang bench perception --data {data_dir}")
    return data
