"""``cpmlang bench keyposes``: what a primitive's third key pose buys on a pour.

Protocol (fixed before the run):

* **data**: a pour dataset of three-key-pose demonstrations (``cpmlang data generate --task
  pour --num 2400 --keyposes 3``): the expert carries F upright to right over where it tilts,
  then tilts it in place (:mod:`cpmlang.sim.reference_poses`), and only the demonstrations
  whose path through the middle pose succeeds are kept; its ``instance`` split;
* **primitives**: ``tilt`` trained twice on that split with the same config (its spec's) and
  budget, :data:`STEPS` optimiser steps, seed 0 (a clock cap of :data:`MAX_MINUTES` is a
  safety net, reported when it binds): its three-pose model, and a two-pose model from the same
  demonstrations' start and end poses (``--keyposes 2``). ``align`` and ``facing_up`` are the
  shipped two-pose primitives in both skills, so the skills differ only in ``tilt``;
* **skills**: ``pour`` (two key poses) against ``pour_carry`` (``skills/pour_carry.cpm``:
  ``pour`` with ``keyposes 3``, whose middle pose only the three-pose ``tilt`` models);
* **test scenes**: the first ``cases`` demonstrations (by id) of the split's test part (novel
  instances), each scene made again from its seeds with its meshes; ``samples`` trajectories
  a scene with the default sampler, seed = the scene's index, both skills alike; nothing is
  chosen on these scenes;
* **measures**: ``cpmlang eval``'s score of every sample and of the rank-0 one, the success
  rate, with 95% bootstrap intervals over scenes, and three-pose - two-pose paired per scene
  (:mod:`cpmlang.bench.intervals`); the median seconds of a run (sampling and ranking).

The trainings resume from their checkpoints and each scene's results are kept in ``cache``
(one JSON file per scene and skill, tied to the commit), so a killed run resumes.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cpmlang.bench.cache import commit_cached

__all__ = ["MAX_MINUTES", "STEPS", "run_keyposes_benchmark", "train_tilt_models"]

STEPS = 3000  # optimiser steps of each tilt model (the shipped tilt took 2766 under its 18-minute cap)
MAX_MINUTES = 60  # a safety net: two trainings share the 2 cores here at ~1.6 steps/s each
RELATION = "tilt"
SKILLS = ("pour", "pour_carry")


def _model_dir(models: Path, keyposes: int) -> Path:
    return models / f"{RELATION}-keyposes-{keyposes}"


def train_tilt_models(data_dir: str | Path, models: str | Path, keyposes: tuple[int, ...] = (2, 3), log=None) -> dict:
    """Train (or resume, or find finished) the protocol's ``tilt`` models under ``models``;
    returns what each training did (``training.json`` beside its weights), by key poses."""
    import json

    from cpmlang.files import atomic_write_text
    from cpmlang.models.train import train_primitive

    models = Path(models)
    done = {}
    for count in keyposes:
        out, run = _model_dir(models, count), models / f"run-{RELATION}-{count}"
        record = out / "training.json"
        if not record.is_file():
            if log:
                log(f"training {RELATION} with {count} key poses for {STEPS} steps -> {out}")
            result = train_primitive(
                RELATION,
                data_dir=data_dir,
                max_steps=STEPS,
                max_time=f"{MAX_MINUTES}m",
                out_dir=out,
                run_dir=run,
                resume=(run / "checkpoints" / "last.ckpt").is_file(),
                threads=1,
                progress=False,
                keyposes=count,
                command=f"cpmlang bench keyposes --data {data_dir} --models {models}",
            )
            summary = {
                "keyposes": count,
                "steps": result.steps,
                "clock_cap_bound": result.steps < STEPS,
                "train_seconds": round(result.seconds, 1),
                "best_val_loss": result.best_val_loss,
            }
            atomic_write_text(record, json.dumps(summary, indent=2) + "\n")
        done[count] = json.loads(record.read_text())
    return done


def _test_scenes(data_dir: Path, cases: int):
    from cpmlang.data.generate import load_demonstrations
    from cpmlang.data.splits import load_split
    from cpmlang.sim import make_scene

    test = set(load_split(data_dir, "instance").test)
    demos = sorted((d for d in load_demonstrations(data_dir, "pour") if d.demo_id in test), key=lambda d: d.demo_id)
    for index, demo in enumerate(demos[:cases]):
        yield index, demo, make_scene(demo.function_category, demo.anchor_category, demo.scene_seed)


def _run_scene(graph, scene, index: int, samples: int, primitives: dict) -> dict:
    from cpmlang.compose.pipeline import run_skill
    from cpmlang.tasks import score_trajectories

    start = time.perf_counter()
    result = run_skill(graph, scene, samples, seed=index, primitives=primitives)
    seconds = time.perf_counter() - start
    trials = score_trajectories(scene, "pour", result.poses)
    return {"seconds": seconds, "scores": [t.score for t in trials], "success": [t.success for t in trials]}


def _summary(rows: list[dict]) -> dict:
    from cpmlang.bench.intervals import bootstrap_interval, verdict

    def values(skill: str, key: str, rank0: bool) -> np.ndarray:
        return np.array([float(row[skill][key][0]) if rank0 else float(np.mean(row[skill][key])) for row in rows])

    summary: dict = {"scenes": len(rows)}
    for key in ("scores", "success"):
        for label, rank0 in (("", False), ("rank0_", True)):
            for skill in SKILLS:
                v = values(skill, key, rank0)
                summary[f"{skill}_{label}{key}"] = float(v.mean())
                summary[f"{skill}_{label}{key}_interval"] = bootstrap_interval(v)
            difference = values(SKILLS[1], key, rank0) - values(SKILLS[0], key, rank0)
            summary[f"{label}{key}_difference"] = float(difference.mean())
            summary[f"{label}{key}_difference_interval"] = bootstrap_interval(difference)
            summary[f"{label}{key}_difference_verdict"] = verdict(summary[f"{label}{key}_difference_interval"])
    for skill in SKILLS:
        summary[f"{skill}_seconds_median"] = float(np.median([row[skill]["seconds"] for row in rows]))
    return summary


def run_keyposes_benchmark(
    data_dir: str | Path,
    models: str | Path = "runs/keyposes",
    cases: int = 30,
    samples: int = 5,
    out_dir=None,
    cache: str | Path = "runs/keyposes/rows",
    log: Callable[[str], None] | None = None,
) -> dict:
    """Run the protocol (module docstring); write ``<out>/keyposes.json`` and ``keyposes.md``."""
    from cpmlang.bench.report import write_result
    from cpmlang.compose.pipeline import load_primitives
    from cpmlang.lang import load_skill
    from cpmlang.models.io import load_primitive
    from cpmlang.paths import skills_dir

    data_dir, models, cache = Path(data_dir), Path(models), Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    training = train_tilt_models(data_dir, models, log=log)
    graphs = {name: load_skill(str(skills_dir() / f"{name}.cpm")) for name in SKILLS}
    shipped = load_primitives(["align", "facing_up"])
    primitives = {name: shipped | {RELATION: load_primitive(_model_dir(models, graphs[name].keyposes))} for name in SKILLS}
    rows = []
    for index, demo, scene in _test_scenes(data_dir, cases):
        row = {"index": index, "demo": demo.demo_id, "function": demo.function_category, "anchor": demo.anchor_category}
        for name in SKILLS:
            row[name] = commit_cached(
                cache / f"{demo.demo_id}-{name}.json", lambda: _run_scene(graphs[name], scene, index, samples, primitives[name])
            )
        rows.append(row)
        if log:
            log(
                f"scene {index} {demo.demo_id} ({demo.function_category} -> {demo.anchor_category}): mean score "
                + " -> ".join(f"{np.mean(row[name]['scores']):.1f}" for name in SKILLS)
            )
    data = {
        "cases": cases,
        "samples": samples,
        "steps": STEPS,
        "training": {str(count): entry for count, entry in training.items()},
        "summary": _summary(rows),
        "per_scene": rows,
    }
    command = f"cpmlang bench keyposes --data {data_dir} --cases {cases} --samples {samples}"
    write_result("keyposes", data, _markdown(data), out_dir, command=command)
    return data


def _markdown(data: dict) -> str:
    from cpmlang.bench.report import protocol_header

    s = data["summary"]
    lines = protocol_header(
        "Pouring through a middle key pose: what a three-pose tilt buys", sys.modules[__name__], "The trainings"
    )

    def cell(key: str, percent: bool) -> str:
        low, high = s[f"{key}_interval"]
        scale = 100 if percent else 1
        unit = "%" if percent else ""
        return f"{scale * s[key]:.1f}{unit} [{scale * low:.1f}, {scale * high:.1f}]"

    def paired(key: str, percent: bool) -> str:
        low, high = s[f"{key}_difference_interval"]
        scale = 100 if percent else 1
        return (
            f"{scale * s[f'{key}_difference']:+.1f} [{scale * low:+.1f}, {scale * high:+.1f}] ({s[f'{key}_difference_verdict']})"
        )

    lines += [
        "",
        f"{s['scenes']} test scenes, {data['samples']} samples each.",
        "",
        "| measure | pour (2 key poses) | pour_carry (3 key poses) | 3 - 2, paired per scene |",
        "|---|---|---|---|",
    ]
    for label, key, percent in (
        ("mean score, all samples", "scores", False),
        ("score of the rank-0 sample", "rank0_scores", False),
        ("success, all samples", "success", True),
        ("success of the rank-0 sample", "rank0_success", True),
    ):
        lines.append(
            f"| {label} | {cell(f'pour_{key}', percent)} | {cell(f'pour_carry_{key}', percent)} | {paired(key, percent)} |"
        )
    lines.append(f"| median seconds a run | {s['pour_seconds_median']:.2f} | {s['pour_carry_seconds_median']:.2f} | |")
    lines += [
        "",
        "The trainings of `tilt` (the same budget):",
        "",
        "| key poses | steps | clock cap bound | seconds | best validation loss |",
        "|---:|---:|---|---:|---:|",
    ]
    for count, entry in data["training"].items():
        loss = entry.get("best_val_loss")
        lines.append(
            f"| {count} | {entry['steps']} | {'yes' if entry['clock_cap_bound'] else 'no'} | {entry['train_seconds']} | "
            f"{'n/a' if loss is None else f'{loss:.4f}'} |"
        )
    return "\n".join(lines)
