"""``cpmlang bench perception``: what predicted part masks, depth noise and dropout cost CPM.

The same held-out scenes (each a demonstration's objects, poses and cameras, re-rendered from
its seeds) are run through ``cpmlang run``'s pipeline under four conditions: the renderer's
true part masks; masks predicted by the shipped segmenter; true masks on a cloud rendered with
depth noise and point dropout; and predicted masks on that noisy cloud. Every sample is
simulated and scored.

Two settings:

* ``instance`` (default): the shipped primitives on the instance split's first test scenes;
* ``category``: the benchmark's novel-category experiments (table 2): for each held-out
  function category, the CPM that ``cpmlang bench tables --scale S`` trained without it (taken
  from that run's cache, never retrained here) on the same test cases as the benchmark's seed 0.
  Its "true masks" row therefore re-measures the benchmark's seed-0 cell on re-rendered scenes.
  The shipped segmenter was trained with wine_glass and pen withheld, so only those two
  categories are novel to the segmenter as well; for the others it has seen other instances of
  the category (its training split), which the report marks.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

CONDITIONS = [
    # name, depth noise (m), dropout, predicted masks
    ("true masks", 0.0, 0.0, False),
    ("predicted masks", 0.0, 0.0, True),
    ("true masks, noise 3 mm + dropout 30%", 0.003, 0.3, False),
    ("predicted masks, noise 3 mm + dropout 30%", 0.003, 0.3, True),
]

# The held-out categories of the shipped segmenter (weights/segmenter/README.md).
SEGMENTER_HELD_OUT = ("wine_glass", "pen")


def _conditions_rows(task: str, split: str, demos: list, sample: Callable, samples: int, segmenter) -> list[dict]:
    """Score ``sample(scene, index)`` (K poses) on every demonstration under every condition."""
    from cpmlang.errors import CpmError
    from cpmlang.perception.raw_scene import relabel_scene
    from cpmlang.sim import make_scene, score_trajectory

    rows = []
    for name, noise, dropout, predicted in CONDITIONS:
        scores, successes, failed = [], [], 0
        for index, demo in enumerate(demos):
            scene = make_scene(demo.function_category, demo.anchor_category, demo.scene_seed, noise=noise, dropout=dropout)
            if predicted:
                relabel_scene(scene, segmenter)
            try:
                poses = sample(scene, index)
            except CpmError:  # a required part the segmenter did not find: the run fails
                failed += 1
                scores += [0.0] * samples
                successes += [False] * samples
                continue
            for pose in poses:
                trial = score_trajectory(scene, task, pose)
                scores.append(trial.score)
                successes.append(trial.success)
        rows.append({"task": task, "split": split, "condition": name, "cases": len(demos), "samples": samples,
                     "score": float(np.mean(scores)) if scores else None,
                     "success_rate": float(np.mean(successes)) if successes else None, "runs_failed": failed})
    return rows


def _instance_rows(data_dir: str, cases: dict, samples: int, split: str, segmenter) -> list[dict]:
    from cpmlang.bench.sampler import test_scenes
    from cpmlang.compose.pipeline import load_primitives, run_skill
    from cpmlang.lang import load_skill
    from cpmlang.paths import skills_dir

    rows = []
    for task, count in cases.items():
        graph = load_skill(skills_dir() / f"{task}.cpm")
        primitives = load_primitives([c.relation for c in graph.constraints])
        demos = test_scenes(data_dir, task, count, split)
        rows += _conditions_rows(task, split, demos, lambda scene, index: run_skill(graph, scene, samples, seed=0, primitives=primitives).poses, samples, segmenter)
    return rows


def _category_rows(data_dir: str, scale_name: str, cache_dir, cases: dict | None, samples: int, segmenter, log) -> list[dict]:
    from cpmlang.baselines import build_method
    from cpmlang.baselines.cpm import load_task_skill, skill_supported
    from cpmlang.baselines.data import split_demonstrations
    from cpmlang.bench.experiments import Cache, Experiment, draw_cases, get_scale
    from cpmlang.bench.tables import default_cache
    from cpmlang.errors import CpmError

    scale = get_scale(scale_name)
    cache = Cache(cache_dir or default_cache(scale.name), scale, data_dir)
    seed = scale.seeds[0]
    rows = []
    for task, categories in scale.categories.items():
        count = (cases or scale.cases)[task]
        graph = load_task_skill(task)
        for category in categories:
            experiment = Experiment(task, f"category:{category}", "cpm")
            if cache.trained(experiment) is None:
                raise CpmError(
                    f"{cache.model_folder(experiment)}: no trained CPM for {experiment.name}; run "
                    f"`cpmlang bench tables --scale {scale.name} --only '{experiment.name}'` first"
                )
            method = build_method("cpm", sampler=scale.sampler, sampler_steps=scale.sampler_steps).load(cache.model_folder(experiment) / "artifacts")
            test = split_demonstrations(data_dir, task, experiment.split)["test"]
            # The benchmark's seed-0 cases and sample seeds (bench.experiments.eval_job).
            demos = [demo for demo, _ in draw_cases(test, task, experiment.split, seed, count, lambda s: skill_supported(graph, s) and method.applicable(s))]
            if log:
                log(f"{experiment.name}: {len(demos)} cases x {len(CONDITIONS)} conditions")
            rows += _conditions_rows(task, experiment.split, demos, lambda scene, index: method.sample(scene, samples, seed=seed * 100_003 + index), samples, segmenter)
    return rows


def run_perception_benchmark(
    data_dir: str = "data",
    cases: dict | None = None,
    samples: int = 5,
    split: str = "instance",
    out_dir=None,
    setting: str = "instance",
    scale: str = "cpu",
    cache_dir: str | Path | None = None,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Measure CPM under the four perception conditions and write ``results/perception[-category]``.

    Args:
        data_dir: the dataset.
        cases: test cases per task (default: instance 10 pour / 20 safe_place; category: the
            scale's cases).
        samples: K per case.
        split: the split of the ``instance`` setting.
        setting: ``instance`` (shipped primitives) or ``category`` (the benchmark's models).
        scale, cache_dir: the benchmark run whose novel-category CPMs are used (``category``).
    """
    from cpmlang.bench.report import write_result
    from cpmlang.errors import CpmError
    from cpmlang.perception.segmenter import load_segmenter

    torch.set_num_threads(1)
    segmenter = load_segmenter()
    if setting == "instance":
        rows = _instance_rows(data_dir, cases or {"pour": 10, "safe_place": 20}, samples, split, segmenter)
        name, command = "perception", f"cpmlang bench perception --data {data_dir}"
        intro = ("CPM (the shipped primitives) on held-out scenes (novel instances), K = 5 samples each, every sample simulated. "
                 "A run fails (scores 0) when the segmenter misses a part that a required constraint needs.")
    elif setting == "category":
        rows = _category_rows(data_dir, scale, cache_dir, cases, samples, segmenter, log)
        name, command = "perception-category", f"cpmlang bench perception --setting category --scale {scale} --data {data_dir}"
        intro = (f"CPM on novel categories: for each held-out function category, the CPM that `cpmlang bench tables --scale {scale}` "
                 "trained without that category, on the benchmark's seed-0 test cases (re-rendered from their seeds), "
                 f"K = {samples} samples each, every sample simulated. A run fails (scores 0) when the segmenter misses a part "
                 "that a required constraint needs. *Segmenter*: whether the shipped segmenter saw the category in training "
                 f"(it was trained with {', '.join(SEGMENTER_HELD_OUT)} withheld).")
    else:
        raise CpmError(f"unknown perception setting {setting!r}; expected 'instance' or 'category'")
    by_split = setting == "category"
    header = "| task | held-out category | segmenter | condition | cases | task score | success | failed runs |" if by_split else "| task | condition | cases | task score | success | failed runs |"
    lines = [f"# Perception robustness ({setting})", "", intro, "", header, "|" + "---|" * (header.count("|") - 1)]
    for row in rows:
        score = "n/a" if row["score"] is None else f"{row['score']:.1f}"
        success = "n/a" if row["success_rate"] is None else f"{row['success_rate']:.0%}"
        cells = [row["task"]]
        if by_split:
            category = row["split"].split(":", 1)[1]
            cells += [category, "held out" if category in SEGMENTER_HELD_OUT else "seen"]
        cells += [row["condition"], str(row["cases"]), score, success, str(row["runs_failed"])]
        lines.append("| " + " | ".join(cells) + " |")
    if by_split:
        lines += ["", "Averages over the held-out categories:", "", "| task | condition | task score | success |", "|---|---|---:|---:|"]
        for task in dict.fromkeys(r["task"] for r in rows):
            for condition, *_ in CONDITIONS:
                chosen = [r for r in rows if r["task"] == task and r["condition"] == condition and r["score"] is not None]
                if chosen:
                    lines.append(f"| {task} | {condition} | {np.mean([r['score'] for r in chosen]):.1f} | {np.mean([r['success_rate'] for r in chosen]):.0%} |")
    data = {"setting": setting, "split": split if setting == "instance" else "category", "scale": scale if by_split else None, "rows": rows}
    write_result(name, data, "\n".join(lines), out_dir, command=command)
    return data
