"""The benchmark's aggregation: one experiment's result over its seeds, a table cell's value
(averaged over held-out categories where the table asks), and the costs a run measured."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpmlang.bench.cache import Cache, split_digest
from cpmlang.bench.experiments import PAPER_TASKS, Experiment, Table, all_experiments, table_splits
from cpmlang.bench.intervals import stratified_interval, verdict

__all__ = [
    "aggregate",
    "cell_interval",
    "cell_value",
    "collect_results",
    "measured_costs",
    "paired_between",
    "paired_difference",
]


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
        out[f"{metric}_per_case"] = _case_values(usable, metric)
    return out


def _case_values(seeds: list[dict], metric: str) -> dict[str, float]:
    """Per test case (key ``"<seed>/<demo_id>"``), the metric over its K samples: the mean
    score, or the percentage of successes."""
    out = {}
    for result in seeds:
        for record in result.get("records", []):
            values = record["scores"] if metric == "score" else [100.0 * s for s in record["successes"]]
            out[f"{result['seed']}/{record['demo_id']}"] = float(np.mean(values))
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
    found = [results.get(Experiment(task, s, method).name) for s in table_splits(table, categories)]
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


def cell_interval(table: Table, results: dict[str, dict], task: str, method: str, categories: tuple[str, ...]):
    """A cell's 95% bootstrap interval over test cases (``(low, high)``, or None without
    per-case values): cases are resampled within each held-out category, seeds pooled."""
    strata = []
    for split in table_splits(table, categories):
        result = results.get(Experiment(task, split, method).name)
        if result and result.get(f"{table.metric}_per_case"):
            strata.append(np.array(list(result[f"{table.metric}_per_case"].values())))
    if not strata:
        return None
    _, low, high = stratified_interval(strata)
    return low, high


def paired_difference(
    table: Table, results: dict[str, dict], task: str, method: str, other: str, categories: tuple[str, ...]
) -> dict | None:
    """``method`` minus ``other`` on the test cases both were evaluated on (same seed, same
    demonstration), averaged as the cell is (over categories), with its 95% bootstrap interval
    and its verdict; None when they share no case."""
    names = [
        (Experiment(task, split, method).name, Experiment(task, split, other).name) for split in table_splits(table, categories)
    ]
    return paired_between(results, names, table.metric)


def paired_between(results: dict[str, dict], names: list[tuple[str, str]], metric: str = "score") -> dict | None:
    """The first experiment of each pair minus the second on the test cases both were
    evaluated on, each pair a stratum (e.g. one held-out category), with its 95% bootstrap
    interval and verdict; None when no pair shares a case."""
    strata = []
    for first, second in names:
        a = (results.get(first) or {}).get(f"{metric}_per_case") or {}
        b = (results.get(second) or {}).get(f"{metric}_per_case") or {}
        common = sorted(set(a) & set(b))
        if common:
            strata.append(np.array([a[k] - b[k] for k in common]))
    if not strata:
        return None
    estimate, low, high = stratified_interval(strata)
    cases = sum(len(s) for s in strata)
    return {"difference": estimate, "ci": (low, high), "verdict": verdict((low, high)), "cases": cases}


def measured_costs(results: dict[str, dict]) -> tuple[list[float], dict[str, list[float]]]:
    """Seconds per training (each training once) and seconds per simulated trial, per task."""
    trainings = {
        r["training"]["inputs"]["method"]
        + str(r["training"]["inputs"]["split"])
        + r["task"]
        + str(r["training"]["inputs"].get("train_seed", 0)): r["training"]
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
