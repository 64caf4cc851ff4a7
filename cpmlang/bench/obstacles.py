"""``cpmlang bench obstacles``: what an analytic ``clear`` constraint buys beside a third object.

Protocol (fixed before the run):

* **scenes**: for each task, scenes of ``make_scene(F, A, seed, obstacle=B)``: F and A as the
  robot benchmark draws them (the task's function categories in turn with its anchor
  categories in turn), and B standing beside A, 1-4 cm from its footprint, on a side away from
  F (:data:`OBSTACLES`: a wine glass, "a tall glass", beside a pour; a cup beside a safe
  placing). Test scenes: seeds :data:`SEED_BASE` + i; validation scenes, on which the guidance
  scale is chosen: seeds :data:`VALIDATION_SEED_BASE` + i;
* **skills**: the plain skill (``pour``, ``safe_place``) against the one that adds ``clear``
  constraints on B (``pour_past``, ``safe_place_past``): the same trained primitives, nothing
  retrained; ``samples`` trajectories a scene with the default sampler, seed = the scene's
  index, both skills alike;
* **the guidance scale**: per task, the one of :data:`SCALES` with the highest mean score on
  the validation scenes (a touch of B scores 0), the smaller on a tie; the test scenes are run
  at that scale only. Every ``clear`` run also projects its samples after sampling (the default
  :data:`cpmlang.compose.analytic.PROJECTION_STEPS`), so scale 0 is the projection alone;
* **scores**: ``cpmlang eval``'s, on the scene with B: F touching B anywhere along the path
  scores 0 and fails (``contact_with``); the *task score* is the task's own score, B aside;
* **measures**: the share of samples that touch B (plain and with ``clear``; the relative
  reduction), the success rate, the task score on the scenes where no plain sample touches B
  (paired per scene: what ``clear`` costs where it is not needed), with 95% bootstrap intervals
  over scenes (:mod:`cpmlang.bench.intervals`), and the median seconds of a run (sampling and
  ranking, not scoring) in one process; each also for the rank-0 sample (the one ``cpmlang
  run`` puts first), and the differences with ``clear`` - plain paired per scene.

Per-scene results are kept in ``cache`` (one JSON file per scene, skill and scale), so a
killed run resumes.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cpmlang.bench.cache import commit_cached

__all__ = ["OBSTACLES", "SCALES", "SEED_BASE", "VALIDATION_SEED_BASE", "run_obstacle_benchmark"]

SEED_BASE = 800_000
VALIDATION_SEED_BASE = 850_000
OBSTACLES = {"pour": "wine_glass", "safe_place": "cup"}
SKILLS = {"pour": ("pour", "pour_past"), "safe_place": ("safe_place", "safe_place_past")}
SCALES = (0.0, 0.3, 1.0, 3.0, 10.0)  # 0: no guidance while sampling, the projection after it only


def _scenes(task, count: int, seed_base: int):
    from cpmlang.sim import make_scene

    for index in range(count):
        function = task.function_categories[index % len(task.function_categories)]
        anchor = task.anchor_categories[(index // len(task.function_categories)) % len(task.anchor_categories)]
        yield index, function, anchor, make_scene(function, anchor, seed_base + index, obstacle=OBSTACLES[task.name])


def _run_scene(task, graph, scene, index: int, samples: int, scale: float) -> dict:
    from cpmlang.compose.pipeline import run_skill
    from cpmlang.tasks import score_trajectories

    start = time.perf_counter()
    result = run_skill(graph, scene, samples, seed=index, guidance_scale=scale)
    seconds = time.perf_counter() - start
    trials = score_trajectories(scene, task, result.poses)
    return {
        "seconds": seconds,
        "scores": [t.score for t in trials],
        "success": [t.success for t in trials],
        "contact": [t.details.get("contact_with") is not None for t in trials],
        "task_scores": [t.details.get("task_score", t.score) for t in trials],
    }


def _rows(task, graphs, count: int, seed_base: int, samples: int, scale: float, cache: Path, tag: str, log) -> list[dict]:
    """Per scene: the plain skill's run and the ``clear`` skill's at ``scale``."""
    plain, past = graphs
    rows = []
    for index, function, anchor, scene in _scenes(task, count, seed_base):
        base = cache / f"{task.name}-{tag}-{index:03d}"
        row = {
            "index": index,
            "function": function,
            "anchor": anchor,
            "plain": commit_cached(
                base.with_name(base.name + "-plain.json"), lambda: _run_scene(task, plain, scene, index, samples, 0.0)
            ),
            "past": commit_cached(
                base.with_name(base.name + f"-past-{scale:g}.json"), lambda: _run_scene(task, past, scene, index, samples, scale)
            ),
        }
        rows.append(row)
        if log:
            log(
                f"{task.name} {tag} scene {index} ({function} -> {anchor}), scale {scale:g}: contacts "
                f"{sum(row['plain']['contact'])} -> {sum(row['past']['contact'])}, mean score "
                f"{np.mean(row['plain']['scores']):.1f} -> {np.mean(row['past']['scores']):.1f}"
            )
    return rows


def _summary(rows: list[dict]) -> dict:
    from cpmlang.bench.intervals import bootstrap_interval, verdict

    def per_scene(skill: str, key: str) -> np.ndarray:
        return np.array([np.mean(row[skill][key]) for row in rows], float)

    def first(skill: str, key: str) -> np.ndarray:  # the rank-0 sample, what `cpmlang run` puts first
        return np.array([float(row[skill][key][0]) for row in rows], float)

    summary = {"scenes": len(rows)}
    for skill in ("plain", "past"):
        for key in ("contact", "success", "scores"):
            values = per_scene(skill, key)
            summary[f"{skill}_{key}"] = float(values.mean())
            summary[f"{skill}_{key}_interval"] = bootstrap_interval(values)
        for key in ("contact", "success"):
            values = first(skill, key)
            summary[f"{skill}_rank0_{key}"] = float(values.mean())
            summary[f"{skill}_rank0_{key}_interval"] = bootstrap_interval(values)
        summary[f"{skill}_seconds_median"] = float(np.median([row[skill]["seconds"] for row in rows]))
    # with clear - plain, paired per scene (all samples, and the rank-0 sample)
    for key in ("contact", "success"):
        for label, values in (("", per_scene), ("rank0_", first)):
            difference = values("past", key) - values("plain", key)
            summary[f"{label}{key}_difference"] = float(difference.mean())
            summary[f"{label}{key}_difference_interval"] = bootstrap_interval(difference)
            low, high = summary[f"{label}{key}_difference_interval"]
            # "ahead" reads as better with clear: fewer touches, more successes
            summary[f"{label}{key}_difference_verdict"] = verdict((-high, -low) if key == "contact" else (low, high))
    rank0_plain = summary["plain_rank0_contact"]
    summary["rank0_contact_reduction"] = (1 - summary["past_rank0_contact"] / rank0_plain) if rank0_plain > 0 else None
    plain_contact = summary["plain_contact"]
    summary["contact_reduction"] = (1 - summary["past_contact"] / plain_contact) if plain_contact > 0 else None
    free = [row for row in rows if not any(row["plain"]["contact"])]
    summary["free_scenes"] = len(free)
    if free:
        difference = np.array([np.mean(r["past"]["task_scores"]) - np.mean(r["plain"]["task_scores"]) for r in free])
        summary |= {
            "free_plain_task_score": float(np.mean([np.mean(r["plain"]["task_scores"]) for r in free])),
            "free_past_task_score": float(np.mean([np.mean(r["past"]["task_scores"]) for r in free])),
            "free_difference": float(difference.mean()),
            "free_difference_interval": bootstrap_interval(difference),
        }
        summary["free_difference_verdict"] = verdict(summary["free_difference_interval"])
    summary["time_ratio"] = summary["past_seconds_median"] / summary["plain_seconds_median"]
    return summary


def run_obstacle_benchmark(
    tasks: tuple[str, ...] = ("pour", "safe_place"),
    cases: int = 30,
    validation_cases: int = 20,
    samples: int = 5,
    out_dir=None,
    cache: str | Path = "runs/obstacles",
    log: Callable[[str], None] | None = None,
) -> dict:
    """Run the protocol (module docstring); write ``<out>/obstacles.json`` and ``obstacles.md``
    (with one task only, ``obstacles-<task>``) and return the data."""
    from cpmlang.bench.report import write_result
    from cpmlang.lang import load_skill
    from cpmlang.paths import skills_dir
    from cpmlang.tasks import get_task

    cache = Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    per_task = {}
    for name in tasks:
        task = get_task(name)
        graphs = tuple(load_skill(str(skills_dir() / f"{skill}.cpm")) for skill in SKILLS[name])
        validation = {}
        for scale in SCALES:
            rows = _rows(task, graphs, validation_cases, VALIDATION_SEED_BASE, samples, scale, cache, "validation", log)
            validation[scale] = _summary(rows)
        chosen = max(SCALES, key=lambda s: (round(validation[s]["past_scores"], 6), -s))
        rows = _rows(task, graphs, cases, SEED_BASE, samples, chosen, cache, "test", log)
        per_task[name] = {
            "obstacle": OBSTACLES[name],
            "skills": list(SKILLS[name]),
            "scale": chosen,
            "validation": {f"{s:g}": validation[s] for s in SCALES},
            "summary": _summary(rows),
            "per_scene": rows,
        }
    data = {"cases": cases, "validation_cases": validation_cases, "samples": samples, "seed_base": SEED_BASE, "tasks": per_task}
    report = "obstacles" if tuple(tasks) == ("pour", "safe_place") else f"obstacles-{'-'.join(tasks)}"
    command = f"cpmlang bench obstacles --cases {cases} --validation-cases {validation_cases} --samples {samples}"
    if report != "obstacles":
        command += " --tasks " + " ".join(tasks)
    write_result(report, data, _markdown(data), out_dir, command=command)
    return data


def _percent(summary: dict, key: str) -> str:
    low, high = summary[f"{key}_interval"]
    return f"{100 * summary[key]:.0f}% [{100 * low:.0f}, {100 * high:.0f}]"


def _markdown(data: dict) -> str:
    from cpmlang.bench.report import protocol_header

    lines = protocol_header(
        "Pouring and placing beside a third object: what `clear` buys", sys.modules[__name__], "Per-scene results"
    )
    lines += [
        "",
        "| task | B | scale | scenes | touches B: plain | with clear | reduction | success: plain | with clear | s per run: plain | with clear |",
        "|---|---|---:|---:|---|---|---:|---|---|---:|---:|",
    ]
    for name, entry in data["tasks"].items():
        s = entry["summary"]
        reduction = f"{100 * s['contact_reduction']:.0f}%" if s["contact_reduction"] is not None else "n/a"
        lines.append(
            f"| {name} | {entry['obstacle']} | {entry['scale']:g} | {s['scenes']} | {_percent(s, 'plain_contact')} | "
            f"{_percent(s, 'past_contact')} | {reduction} | {_percent(s, 'plain_success')} | {_percent(s, 'past_success')} | "
            f"{s['plain_seconds_median']:.1f} | {s['past_seconds_median']:.1f} ({s['time_ratio']:.2f}x) |"
        )
    lines += [
        "",
        "The rank-0 sample (the trajectory `cpmlang run` puts first; with `clear`, samples that keep it go first):",
        "",
        "| task | touches B: plain | with clear | reduction | success: plain | with clear |",
        "|---|---|---|---:|---|---|",
    ]
    for name, entry in data["tasks"].items():
        s = entry["summary"]
        reduction = f"{100 * s['rank0_contact_reduction']:.0f}%" if s["rank0_contact_reduction"] is not None else "n/a"
        lines.append(
            f"| {name} | {_percent(s, 'plain_rank0_contact')} | {_percent(s, 'past_rank0_contact')} | {reduction} | "
            f"{_percent(s, 'plain_rank0_success')} | {_percent(s, 'past_rank0_success')} |"
        )
    lines += [
        "",
        "With clear - plain, paired per scene (points; 95% bootstrap interval over scenes; *ahead* when the interval says clear is better, fewer touches or more successes, *behind* when worse, else *tie*):",
        "",
        "| task | touches B, all samples | touches B, rank 0 | success, all samples | success, rank 0 |",
        "|---|---|---|---|---|",
    ]
    for name, entry in data["tasks"].items():
        s = entry["summary"]

        def paired(key: str) -> str:
            low, high = s[f"{key}_difference_interval"]
            return f"{100 * s[f'{key}_difference']:+.1f} [{100 * low:+.1f}, {100 * high:+.1f}] ({s[f'{key}_difference_verdict']})"

        lines.append(
            f"| {name} | {paired('contact')} | {paired('rank0_contact')} | {paired('success')} | {paired('rank0_success')} |"
        )
    lines += [
        "",
        "Task score (B aside) on the scenes where no plain sample touches B: what `clear` costs where it is not needed.",
        "",
        "| task | scenes | plain | with clear | with clear - plain |",
        "|---|---:|---:|---:|---|",
    ]
    for name, entry in data["tasks"].items():
        s = entry["summary"]
        if s["free_scenes"]:
            low, high = s["free_difference_interval"]
            lines.append(
                f"| {name} | {s['free_scenes']} | {s['free_plain_task_score']:.1f} | {s['free_past_task_score']:.1f} | "
                f"{s['free_difference']:+.1f} [{low:+.1f}, {high:+.1f}] ({s['free_difference_verdict']}) |"
            )
    lines += [
        "",
        "Validation (the scale is chosen here; mean score counting a touch of B as 0):",
        "",
        "| task | scale | touches B | mean score |",
        "|---|---:|---:|---:|",
    ]
    for name, entry in data["tasks"].items():
        for scale, s in entry["validation"].items():
            lines.append(f"| {name} | {scale} | {100 * s['past_contact']:.0f}% | {s['past_scores']:.1f} |")
        plain = next(iter(entry["validation"].values()))
        lines.append(f"| {name} | plain | {100 * plain['plain_contact']:.0f}% | {plain['plain_scores']:.1f} |")
    return "\n".join(lines)
