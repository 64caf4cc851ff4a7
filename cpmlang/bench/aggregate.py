"""The benchmark's aggregation: one experiment's result over its seeds, a table cell's value
(averaged over held-out categories where the table asks), and the costs a run measured."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpmlang.bench.cache import Cache, split_digest
from cpmlang.bench.experiments import PAPER_TASKS, Experiment, Table, all_experiments

__all__ = ["aggregate", "cell_value", "collect_results", "measured_costs"]


def _spread(values: list[float]) -> float | None:
    """Spread over seeds: the sample standard deviation (None with one seed)."""
    return float(np.std(values, ddof=1)) if len(values) > 1 else None


def aggregate(experiment: Experiment, seeds: list[dict], training: dict | None) -> dict:
    """One experiment's result over its seeds."""
    usable = [s for s in seeds if s.get("trials")]
    out = {
        "experiment": experiment.name,
        "task": experiment.task,
        "split": experiment.split,
        "method": experiment.method,
        "seeds": [
            {
                k: s.get(k)
                for k in (
                    "seed",
                    "cases",
                    "trials",
                    "score",
                    "success_rate",
                    "errors",
                    "seconds",
                    "sample_seconds_per_case",
                    "score_seconds_per_trial",
                )
            }
            for s in seeds
        ],
        "cases_per_seed": [s.get("cases") for s in seeds],
        "training": training,
    }
    for metric in ("score", "success_rate"):
        values = [s[metric] for s in usable]
        out[metric] = float(np.mean(values)) if values else None
        out[f"{metric}_std"] = _spread(values)
        out[f"{metric}_per_seed"] = values
    return out


def collect_results(cache: Cache, data_dir: Path, skipped: dict[str, str]) -> dict[str, dict]:
    """Every experiment of every table whose seeds are all cached (selected or not), aggregated."""
    scale = cache.scale
    results = {}
    for experiment in all_experiments(scale):
        if (
            experiment.name in skipped
            or split_digest(data_dir, experiment.split) is None
            or not (data_dir / experiment.task).is_dir()
        ):
            continue
        seeds = [cache.evaluated(experiment, s) for s in scale.seeds]
        if any(s is None for s in seeds):
            continue
        results[experiment.name] = aggregate(experiment, seeds, cache.trained(experiment))
    return results


def cell_value(table: Table, results: dict[str, dict], task: str, method: str, categories: tuple[str, ...]) -> dict:
    """Our value (mean, std over seeds) of one cell; averaged over categories where asked."""
    splits = ["instance"] if table.setting == "instance" else [f"category:{c}" for c in categories]
    found = [results.get(Experiment(task, s, method).name) for s in splits]
    found = [r for r in found if r and r.get(table.metric) is not None]
    if not found:
        return {"mean": None, "std": None, "splits": 0}
    if len(found) == 1:
        return {"mean": found[0][table.metric], "std": found[0][f"{table.metric}_std"], "splits": 1}
    # Average over categories per seed, then the spread of those averages over seeds.
    per_seed = [
        np.mean([r[f"{table.metric}_per_seed"][i] for r in found])
        for i in range(min(len(r[f"{table.metric}_per_seed"]) for r in found))
    ]
    return {"mean": float(np.mean(per_seed)), "std": _spread(per_seed), "splits": len(found)}


def measured_costs(results: dict[str, dict]) -> tuple[list[float], dict[str, list[float]]]:
    """Seconds per training (each training once) and seconds per simulated trial, per task."""
    trainings = {
        r["training"]["inputs"]["method"] + str(r["training"]["inputs"]["split"]) + r["task"]: r["training"]
        for r in results.values()
        if r.get("training")
    }
    train_s = [t["seconds"] for t in trainings.values()]
    trial_s = {
        t: [
            s["score_seconds_per_trial"]
            for r in results.values()
            if r["task"] == t
            for s in r["seeds"]
            if s.get("score_seconds_per_trial")
        ]
        for t in PAPER_TASKS
    }
    return train_s, trial_s
