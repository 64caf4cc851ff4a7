"""The benchmark's jobs: train one experiment, evaluate one experiment at one seed.

They are top-level functions of plain-dict specs (:meth:`~cpmlang.bench.cache.Cache.train_spec`,
:meth:`~cpmlang.bench.cache.Cache.eval_spec`) so that a process pool or Ray can run them
(:mod:`cpmlang.bench.pool`); each writes its cache entry last, atomically.

Protocol (paper, appendix "Evaluation Details"; docs/formats.md, Task scores): the test cases of a seed are
drawn from the split's held-out test demonstrations (so a solution exists) that have the
parts the skill requires, in an order fixed by the seed, task and split alone (the same cases
for every method; a single primitive skips the cases lacking its parts, as the paper did);
each method samples K poses per case, and every sample is simulated and scored.
"""

from __future__ import annotations

import json
import shutil
import time
import traceback
from pathlib import Path

import numpy as np

from cpmlang.bench.cache import _sha
from cpmlang.bench.experiments import Experiment
from cpmlang.errors import CpmError
from cpmlang.files import atomic_write_text
from cpmlang.geometry.poses import is_rigid

__all__ = ["balance_phrase", "bench_job", "budget_shortfalls", "draw_cases", "eval_job", "train_job"]


def _failure(error: BaseException) -> dict:
    message = error.render() if isinstance(error, CpmError) else f"{type(error).__name__}: {error}"
    return {"ok": False, "error": message, "traceback": None if isinstance(error, CpmError) else traceback.format_exc()}


def bench_job(job: tuple[str, dict]) -> dict:
    """``("train", spec)`` or ``("eval", spec)``: one pool runs both kinds, so evaluations of
    experiments trained earlier use the workers a long training leaves idle. The result is
    the job's record with ``"job"`` added."""
    kind, spec = job
    if kind == "train":
        return {**train_job(spec), "job": kind}
    # The sampler tells the harness which report an evaluation belongs to (bench tables --also-sampler).
    return {**eval_job(spec), "job": kind, "sampler": [spec["sampler"], spec["sampler_steps"]]}


def train_job(spec: dict) -> dict:
    """Train one experiment's method and write ``done.json``; returns the record (or a failure)."""
    import torch

    from cpmlang.baselines import build_method
    from cpmlang.models.config import ModelConfig

    torch.set_num_threads(spec["threads"])
    experiment = Experiment(**spec["experiment"])
    folder = Path(spec["folder"])
    start = time.perf_counter()
    try:
        method = build_method(experiment.method)
        artifacts = method.train(
            spec["data_dir"],
            experiment.split,
            experiment.task,
            ModelConfig.from_dict(spec["config"]),
            folder,
            max_steps=spec["max_steps"],
            max_time=spec["max_time"],
        )
    except Exception as error:  # noqa: BLE001 - one failed training must not stop the other experiments
        return {"experiment": experiment.name, **_failure(error)}
    info = json.loads((Path(artifacts) / "method.json").read_text())
    short = budget_shortfalls(info.get("training", {}), spec["max_steps"])
    if short:
        # Equal budgets: every network of a scale gets its steps; the clock cap is a safety net.
        cap = f" (the wall-clock cap {spec['max_time']} bound)" if spec["max_time"] else ""
        names = "; ".join(f"{name} reached {steps} of {spec['max_steps']} steps" for name, steps in short)
        # Nothing short is kept: a rerun would otherwise reuse the finished part of it (CPM keeps
        # the primitives it finished).
        shutil.rmtree(Path(artifacts), ignore_errors=True)
        return {
            "experiment": experiment.name,
            "ok": False,
            "error": f"training budget not reached: {names}{cap}; raise the scale's train_time or lower its train_steps",
            "traceback": None,
        }
    record = {
        "ok": True,
        "experiment": experiment.name,
        "inputs": spec["inputs"],
        "seconds": round(time.perf_counter() - start, 2),
        "training": info.get("training", {}),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    atomic_write_text(folder / "done.json", json.dumps(record, indent=2) + "\n")
    return record


def budget_shortfalls(training: dict, max_steps: int | None, name: str = "network") -> list[tuple[str, int]]:
    """The networks of a method's training record (``method.json``'s ``training``: one network's
    stats, or the stats of several under their names) that stopped short of ``max_steps``
    optimiser steps, as ``(name, steps)``; none when the budget is the config's own rule."""
    if not max_steps or max_steps <= 0 or not isinstance(training, dict):
        return []
    if isinstance(training.get("steps"), int):
        return [(name, training["steps"])] if training["steps"] < max_steps else []
    return [short for key, value in training.items() for short in budget_shortfalls(value, max_steps, str(key))]


def _valid_poses(poses: np.ndarray, samples: int) -> bool:
    if poses.shape != (samples, 2, 4, 4) or not np.isfinite(poses).all():
        return False
    return bool(is_rigid(poses).all())


def balance_phrase(balance: str) -> str:
    """How a report says :func:`draw_cases` balanced its cases: ``"anchor category values in turn"``."""
    return f"{balance.replace('_', ' ')} values in turn"


def draw_cases(test_demos: list, task: str, split: str, seed: int, count: int, usable, balance: str | None = None) -> list:
    """The seed's test cases: the test demonstrations in an order fixed by (seed, task, split),
    keeping the first ``count`` for which ``usable(scene)`` holds. Returns (demo, scene) pairs.

    With ``balance`` (a demonstration attribute, e.g. ``"anchor_category"``) the cases are taken
    from its values in turn, each value's demonstrations in that same order, so every value
    gives as many cases as it can (a value that runs out leaves its turns to the others). Kept
    demonstrations skew towards what the expert finds easy (pour: 72% wide anchors), and an
    unbalanced draw inherits that skew (README, "Benchmark tables", protocol).
    """
    order = np.random.default_rng([seed, int(_sha(f"{task}/{split}")[:8], 16)]).permutation(len(test_demos))
    if balance:
        queues: dict[str, list[int]] = {}
        for index in order:  # values in the order they first appear: fixed by the seed too
            queues.setdefault(str(getattr(test_demos[index], balance)), []).append(int(index))
        turns = [queue[::-1] for queue in queues.values()]
        order = []
        while any(turns):
            order += [turn.pop() for turn in turns if turn]
    chosen = []
    for index in order:
        scene = test_demos[index].to_scene()
        if usable(scene):
            chosen.append((test_demos[index], scene))
            if len(chosen) == count:
                break
    return chosen


def eval_job(spec: dict) -> dict:
    """Evaluate one experiment at one seed and write its JSON; returns it (or a failure)."""
    import torch

    from cpmlang.baselines import build_method
    from cpmlang.baselines.data import split_demonstrations
    from cpmlang.tasks import load_task_skill, score_trajectories, skill_supported

    torch.set_num_threads(spec["threads"])
    experiment = Experiment(**spec["experiment"])
    task, samples, seed = experiment.task, spec["samples"], spec["seed"]
    start = time.perf_counter()
    try:
        method = build_method(experiment.method, sampler=spec["sampler"], sampler_steps=spec["sampler_steps"]).load(
            spec["artifacts"]
        )
        # An evaluation variant of the weights study (bench.weights.WeightedCache): other
        # composition weights, or the split's validation demonstrations.
        if spec.get("weights"):
            method.reweight(spec["weights"])
        graph = load_task_skill(task)
        part = spec.get("part", "test")
        demonstrations = split_demonstrations(spec["data_dir"], task, experiment.split)[part]
        # Validation cases are drawn in their own order (so they never coincide with test ones).
        order_split = experiment.split if part == "test" else f"{experiment.split}/{part}"
        cases = draw_cases(
            demonstrations,
            task,
            order_split,
            seed,
            spec["cases"],
            lambda s: skill_supported(graph, s) and method.applicable(s),
            balance=spec.get("balance"),
        )
        records = []
        for index, (demo, scene) in enumerate(cases):
            record = {
                "demo_id": demo.demo_id,
                "function_category": demo.function_category,
                "anchor_category": demo.anchor_category,
                "error": None,
            }
            t0 = time.perf_counter()
            try:
                poses = np.asarray(method.sample(scene, samples, seed=seed * 100_003 + index), dtype=np.float64)
            except CpmError as error:  # e.g. a part the method needs is missing: every sample fails
                poses, record["error"] = None, error.render()
            t1 = time.perf_counter()
            if poses is not None and not _valid_poses(poses, samples):
                poses, record["error"] = None, "the method returned non-rigid or malformed poses"
            results = score_trajectories(scene, task, poses) if poses is not None else []
            record["scores"] = [float(r.score) for r in results] or [0.0] * samples
            record["successes"] = [bool(r.success) for r in results] or [False] * samples
            record["sample_seconds"] = round(t1 - t0, 4)
            record["score_seconds"] = round(time.perf_counter() - t1, 4)
            records.append(record)
    except Exception as error:  # noqa: BLE001
        return {"experiment": experiment.name, "seed": seed, **_failure(error)}
    scores = [s for r in records for s in r["scores"]]
    successes = [s for r in records for s in r["successes"]]
    result = {
        "ok": True,
        "experiment": experiment.name,
        "seed": seed,
        "inputs": spec["inputs"],
        "cases": len(records),
        "trials": len(scores),
        "score": float(np.mean(scores)) if scores else None,
        "success_rate": 100.0 * float(np.mean(successes)) if successes else None,
        "errors": sum(r["error"] is not None for r in records),
        "seconds": round(time.perf_counter() - start, 2),
        "sample_seconds_per_case": float(np.mean([r["sample_seconds"] for r in records])) if records else None,
        "score_seconds_per_trial": float(sum(r["score_seconds"] for r in records) / max(len(scores), 1)),
        "records": records,
    }
    atomic_write_text(spec["path"], json.dumps(result, indent=1) + "\n")
    return result
