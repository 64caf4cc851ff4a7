"""``cpmlang bench perception``: what predicted part masks, depth noise and dropout cost CPM.

The same held-out scenes (each a demonstration's objects, poses and cameras, re-rendered from
its seeds) are run through ``cpmlang run``'s pipeline under four conditions: the renderer's
true part masks; masks predicted by a segmenter; true masks on a cloud rendered with depth
noise and point dropout; and predicted masks on that noisy cloud. Every sample is simulated and
scored. The cases are the sampler benchmark's seed-0 draw (:func:`cpmlang.bench.sampler.cases`).
Which segmenter, so that no number leaks:

* ``instance`` (default): the shipped primitives and the shipped segmenter on the instance
  split's test scenes; the segmenter's training clouds never contain a demonstration's
  instance (:mod:`cpmlang.data.clouds`).
* ``category``: for each novel function category, the segmenter of ``cpmlang bench segmenter``
  that held that category out (:data:`cpmlang.perception.training.HOLDOUT_GROUPS`), on the
  category split's test scenes. The primitives are the shipped ones (``--primitives shipped``,
  default: trained on the instance split, so they saw other instances of the category; the
  row measures what the *segmenter's* novelty costs) or the novel-category CPMs of a
  ``cpmlang bench tables`` run (``--primitives tables``: novel to both).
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

PRIMITIVE_SOURCES = ("shipped", "tables")


def _conditions_rows(task: str, split: str, demos: list, sample: Callable, samples: int, segmenter, rules=None) -> list[dict]:
    """Score ``sample(scene, index)`` (K poses) on every demonstration under every condition
    (``rules``: ``segment_object``'s options for the predicted masks)."""
    from cpmlang.errors import CpmError
    from cpmlang.perception.raw_scene import relabel_scene
    from cpmlang.sim import make_scene
    from cpmlang.tasks import score_trajectory

    rows = []
    for name, noise, dropout, predicted in CONDITIONS:
        scores, successes, failed, case_scores = [], [], 0, []
        for index, demo in enumerate(demos):
            scene = make_scene(demo.function_category, demo.anchor_category, demo.scene_seed, noise=noise, dropout=dropout)
            if predicted:
                relabel_scene(scene, segmenter, **(rules or {}))
            try:
                poses = sample(scene, index)
            except CpmError:  # a required part the segmenter did not find: the run fails
                failed += 1
                scores += [0.0] * samples
                successes += [False] * samples
                case_scores.append(0.0)
                continue
            trials = [score_trajectory(scene, task, pose) for pose in poses]
            scores += [trial.score for trial in trials]
            successes += [trial.success for trial in trials]
            case_scores.append(float(np.mean([trial.score for trial in trials])))
        rows.append(
            {
                "task": task,
                "split": split,
                "condition": name,
                "cases": len(demos),
                "samples": samples,
                "case_scores": case_scores,
                "score": float(np.mean(scores)) if scores else None,
                "success_rate": float(np.mean(successes)) if successes else None,
                "runs_failed": failed,
            }
        )
    return rows


def _only(cases: dict, tasks: tuple[str, ...] | None) -> dict:
    """``cases`` (task -> count) restricted to ``tasks`` (None: all)."""
    return cases if tasks is None else {task: count for task, count in cases.items() if task in tasks}


def _instance_rows(data_dir: str, cases: dict, samples: int, split: str, segmenter, rules: dict | None = None) -> list[dict]:
    from cpmlang.bench.sampler import cases as draw
    from cpmlang.compose.pipeline import load_primitives, run_skill
    from cpmlang.lang import load_skill
    from cpmlang.paths import skills_dir

    rows = []
    for task, count in cases.items():
        graph = load_skill(skills_dir() / f"{task}.cpm")
        primitives = load_primitives([c.relation for c in graph.constraints])
        demos = [demo for demo, _ in draw(data_dir, task, "test", count, split)]
        rows += _conditions_rows(
            task,
            split,
            demos,
            lambda scene, index: run_skill(graph, scene, samples, seed=index, primitives=primitives).poses,
            samples,
            segmenter,
            rules,
        )
    return rows


def _shipped_category_rows(data_dir: str, cases: dict, samples: int, segmenter_cache, log, rules=None) -> list[dict]:
    from cpmlang.bench.experiments import get_scale
    from cpmlang.bench.segmenter import load_group_segmenter

    rows = []
    for task, categories in get_scale("cpu").categories.items():
        if task not in cases:
            continue
        for category in categories:
            segmenter = load_group_segmenter(category, segmenter_cache)
            if log:
                log(f"{task} category:{category}: {cases[task]} cases x {len(CONDITIONS)} conditions")
            rows += _instance_rows(data_dir, {task: cases[task]}, samples, f"category:{category}", segmenter, rules)
    return rows


def _tables_category_rows(
    data_dir: str, scale_name: str, cache_dir, cases: dict | None, samples: int, segmenter_cache, log, tasks=None, rules=None
) -> list[dict]:
    from cpmlang.baselines import build_method
    from cpmlang.baselines.data import split_demonstrations
    from cpmlang.bench.experiments import Cache, Experiment, draw_cases, get_scale
    from cpmlang.bench.segmenter import load_group_segmenter
    from cpmlang.bench.tables import default_cache
    from cpmlang.errors import CpmError
    from cpmlang.tasks import load_task_skill, skill_supported

    scale = get_scale(scale_name)
    cache = Cache(cache_dir or default_cache(scale.name), scale, data_dir)
    seed = scale.seeds[0]
    rows = []
    for task, categories in scale.categories.items():
        if tasks is not None and task not in tasks:
            continue
        count = (cases or scale.cases)[task]
        graph = load_task_skill(task)
        for category in categories:
            experiment = Experiment(task, f"category:{category}", "cpm")
            if cache.trained(experiment) is None or not cache.has_weights(experiment):
                raise CpmError(
                    f"{cache.model_folder(experiment)}: no trained CPM weights for {experiment.name} (an archived "
                    "result keeps no weights); run "
                    f"`cpmlang bench tables --scale {scale.name} --only '{experiment.name}'` first"
                )
            method = build_method("cpm", sampler=scale.sampler, sampler_steps=scale.sampler_steps).load(
                cache.model_folder(experiment) / "artifacts"
            )
            test = split_demonstrations(data_dir, task, experiment.split)["test"]

            # The benchmark's seed-0 cases and sample seeds (bench.experiments.eval_job).
            def usable(scene, method=method):
                return skill_supported(graph, scene) and method.applicable(scene)

            demos = [demo for demo, _ in draw_cases(test, task, experiment.split, seed, count, usable, scale.balance)]
            if log:
                log(f"{experiment.name}: {len(demos)} cases x {len(CONDITIONS)} conditions")
            segmenter = load_group_segmenter(category, segmenter_cache)
            rows += _conditions_rows(
                task,
                experiment.split,
                demos,
                lambda scene, index: method.sample(scene, samples, seed=seed * 100_003 + index),
                samples,
                segmenter,
                rules,
            )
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
    primitives: str = "shipped",
    segmenter_cache: str | Path | None = None,
    log: Callable[[str], None] | None = None,
    tasks: tuple[str, ...] | None = None,
    handle_rule: str | None = "wall",
) -> dict:
    """Measure CPM under the four perception conditions and write ``results/perception[-category]``.

    Args:
        data_dir: the dataset.
        cases: test cases per task (default: 10 pour / 20 safe_place for ``instance``, 10 / 10
            per category for ``category``).
        samples: K per case.
        split: the split of the ``instance`` setting.
        setting: ``instance`` or ``category`` (module docstring).
        primitives: with ``category``: ``shipped`` or ``tables`` (module docstring).
        scale, cache_dir: the ``bench tables`` run whose novel-category CPMs ``tables`` uses.
        segmenter_cache: the held-out-group segmenters (default ``weights/segmenter-held-out``).
        tasks: only these tasks (default both); the result's name then ends in ``-<task>``, so
            a partial run never replaces the full report.
        handle_rule: ``segment_object``'s, for the predicted masks; not ``"wall"``: an ablation, ``-handle-<rule>``.
    """
    from cpmlang.bench.intervals import bootstrap_interval
    from cpmlang.bench.report import write_result
    from cpmlang.bench.segmenter import DEFAULT_CACHE
    from cpmlang.errors import CpmError
    from cpmlang.perception.segmenter import load_segmenter
    from cpmlang.perception.training import holdout_group

    torch.set_num_threads(1)
    segmenter_cache = segmenter_cache or DEFAULT_CACHE
    rules = {"handle_rule": handle_rule}
    if setting == "instance":
        rows = _instance_rows(
            data_dir, _only(cases or {"pour": 10, "safe_place": 20}, tasks), samples, split, load_segmenter(), rules
        )
        name, command = "perception", f"cpmlang bench perception --data {data_dir}"
        intro = (
            "CPM (the shipped primitives) on held-out scenes (novel instances: the sampler benchmark's seed-0 test cases), "
            f"K = {samples} samples each, every sample simulated, default sampler. Predicted masks come from the shipped "
            "segmenter, whose training clouds contain none of these instances. A run fails (scores 0) when the segmenter "
            "misses a part that a required constraint needs."
        )
    elif setting == "category":
        if primitives not in PRIMITIVE_SOURCES:
            raise CpmError(f"unknown --primitives {primitives!r}; expected one of {', '.join(PRIMITIVE_SOURCES)}")
        if primitives == "shipped":
            rows = _shipped_category_rows(
                data_dir, _only(cases or {"pour": 10, "safe_place": 10}, tasks), samples, segmenter_cache, log, rules
            )
            who = (
                "the shipped primitives (trained on the instance split: they saw other instances of the category, so the "
                "absolute scores are not novel-category scores; the gap between true and predicted masks is what this "
                "measures)"
            )
        else:
            rows = _tables_category_rows(data_dir, scale, cache_dir, cases, samples, segmenter_cache, log, tasks, rules)
            who = f"the CPM that `cpmlang bench tables --scale {scale}` trained without the category"
        name = "perception-category"
        command = f"cpmlang bench perception --setting category --primitives {primitives} --data {data_dir}"
        intro = (
            f"CPM on novel function categories: {who}, on the category split's test cases (re-rendered from their seeds), "
            f"K = {samples} samples each, every sample simulated, default sampler. Predicted masks come from the segmenter "
            "that held the category out (`cpmlang bench segmenter`, column *segmenter*), so the segmenter never saw the "
            "category. A run fails (scores 0) when the segmenter misses a part that a required constraint needs."
        )
    else:
        raise CpmError(f"unknown perception setting {setting!r}; expected 'instance' or 'category'")
    held = f" --segmenters {segmenter_cache}" if Path(segmenter_cache) != Path(DEFAULT_CACHE) else ""
    command += "".join(f" --{t.replace('safe_', '')}-cases {n}" for t, n in (cases or {}).items()) + held
    if tasks is not None and set(tasks) != {"pour", "safe_place"}:
        name += "-" + "-".join(tasks)
        command += " --tasks " + " ".join(tasks)
    if handle_rule != "wall":
        name += f"-handle-{handle_rule or 'network'}"
        command += f" --handle-rule {handle_rule or 'network'}"
        rule = "of the network" if handle_rule is None else f"rule {handle_rule}"
        intro += f" Ablation: the predicted masks take the handle {rule}, not the default (from the container's wall)."
    by_split = setting == "category"
    header = (
        "| task | held-out category | segmenter | condition | cases | task score | success | failed runs |"
        if by_split
        else "| task | condition | cases | task score | success | failed runs |"
    )
    lines = [f"# Perception robustness ({setting})", "", intro, "", header, "|" + "---|" * (header.count("|") - 1)]
    for row in rows:
        score = "n/a" if row["score"] is None else f"{row['score']:.1f}"
        success = "n/a" if row["success_rate"] is None else f"{row['success_rate']:.0%}"
        cells = [row["task"]]
        if by_split:
            category = row["split"].split(":", 1)[1]
            cells += [category, f"held out ({holdout_group(category)})"]
        cells += [row["condition"], str(row["cases"]), score, success, str(row["runs_failed"])]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "Averages" + (" over the held-out categories" if by_split else "") + ", and predicted minus true masks "
        "(paired over the same cases and samples, 95% bootstrap interval over cases):",
        "",
        "| task | condition | task score | success | predicted - true |",
        "|---|---|---:|---:|---|",
    ]
    gaps = {}
    for task in dict.fromkeys(r["task"] for r in rows):
        for condition, *_ in CONDITIONS:
            chosen = [r for r in rows if r["task"] == task and r["condition"] == condition and r["score"] is not None]
            if not chosen:
                continue
            cell = f"| {task} | {condition} | {np.mean([r['score'] for r in chosen]):.1f} | {np.mean([r['success_rate'] for r in chosen]):.0%} |"
            reference = condition.replace("predicted masks", "true masks")
            if condition != reference:
                pairs = [
                    (r, next(t for t in rows if (t["task"], t["split"], t["condition"]) == (task, r["split"], reference)))
                    for r in chosen
                ]
                difference = np.concatenate([np.subtract(r["case_scores"], t["case_scores"]) for r, t in pairs])
                low, high = bootstrap_interval(difference)
                gaps[f"{task}: {condition}"] = {"mean": float(difference.mean()), "interval": [low, high]}
                cell += f" {difference.mean():+.1f} [{low:+.1f}, {high:+.1f}] |"
            else:
                cell += " |"
            lines.append(cell)
    data = {
        "setting": setting,
        "split": split if setting == "instance" else "category",
        "primitives": primitives if by_split else "shipped",
        "scale": scale if by_split and primitives == "tables" else None,
        "gaps": gaps,
        "rows": rows,
    }
    write_result(name, data, "\n".join(lines), out_dir, command=command)
    return data
