"""``cpmlang bench sampler``: the paper's naive 200-step DDPM against the cached, batched and
few-step samplers, on the same held-out pour scenes (issue on composition)."""

from __future__ import annotations


import numpy as np
import torch

METHODS = [
    # name, sampler, steps, naive
    ("ddpm-200 naive (paper: re-encode every step, unbatched)", "ddpm", None, True),
    ("ddpm-200 cached+batched", "ddpm", None, False),
    ("ddim-20 cached+batched", "ddim", 20, False),
    ("ddim-10 cached+batched", "ddim", 10, False),
]


def test_scenes(data_dir: str, task: str, count: int, split: str = "instance"):
    """The first ``count`` held-out demonstrations of ``task`` (by id) as scenes."""
    from cpmlang.data.generate import load_demonstrations
    from cpmlang.data.splits import load_split

    test_ids = set(load_split(data_dir, split)["test"])
    demos = [d for d in load_demonstrations(data_dir, task) if d.demo_id in test_ids]
    demos.sort(key=lambda d: d.demo_id)
    return demos[:count]


def run_sampler_benchmark(data_dir: str = "data", num_scenes: int = 20, samples: int = 5, threads: int = 1, out_dir=None) -> dict:
    from cpmlang.bench.report import write_result
    from cpmlang.compose.pipeline import load_primitives, run_skill
    from cpmlang.lang import load_skill
    from cpmlang.paths import skills_dir
    from cpmlang.sim import score_trajectory

    torch.set_num_threads(threads)
    graph = load_skill(skills_dir() / "pour.cpm")
    primitives = load_primitives([c.relation for c in graph.constraints])
    demos = test_scenes(data_dir, "pour", num_scenes)
    rows = []
    for name, sampler, steps, naive in METHODS:
        seconds, scores, top = [], [], []
        for demo in demos:
            scene = demo.to_scene()
            result = run_skill(graph, scene, samples, seed=0, sampler=sampler, steps=steps, naive=naive, primitives=primitives)
            seconds.append(result.seconds)
            trial_scores = [score_trajectory(scene, "pour", pose).score for pose in result.poses]
            scores.append(float(np.mean(trial_scores)))
            top.append(trial_scores[0])
        rows.append(
            {
                "method": name,
                "sampler": sampler,
                "steps": steps or 200,
                "naive": naive,
                "seconds_per_run": float(np.mean(seconds)),
                "task_score_all_samples": float(np.mean(scores)),
                "task_score_rank0": float(np.mean(top)),
            }
        )
    base = rows[0]["seconds_per_run"]
    for row in rows:
        row["speedup_vs_naive"] = base / row["seconds_per_run"]
    data = {"task": "pour", "scenes": len(demos), "samples": samples, "threads": threads, "rows": rows}
    lines = [
        "# Composed sampler: speed and task score",
        "",
        f"{len(demos)} held-out pour scenes (instance split), K = {samples} samples each, torch threads = {threads}. "
        "Wall time of one `run` (sampling and ranking), task score over all K samples and of the rank-0 sample.",
        "",
        "| method | s / run | speed-up | score (all K) | score (rank 0) |",
        "|---|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(
            f"| {row['method']} | {row['seconds_per_run']:.2f} | {row['speedup_vs_naive']:.1f}x | "
            f"{row['task_score_all_samples']:.1f} | {row['task_score_rank0']:.1f} |"
        )
    write_result("sampler", data, "\n".join(lines), out_dir, command=f"cpmlang bench sampler --data {data_dir} --scenes {num_scenes}")
    return data
