"""Composition weights chosen on validation demonstrations (issue 7's "composition weights").

The skill files weight every constraint 1. Whether other weights compose the primitives better
is a question to answer without looking at the test split, so this study:

1. evaluates each candidate weighting of a task's skill with the CPM that ``bench tables``
   trained for each split (``instance`` and every held-out category), on that split's
   **validation** demonstrations (taken from the training categories, so a held-out category
   is never seen while choosing);
2. keeps, per split, the candidate with the highest validation task score (the skill's own
   weights win ties);
3. evaluates the chosen weighting once on the split's test cases, the same cases and sample
   seeds as the tables, so its number is directly comparable with the tables' CPM cell (and,
   when the skill's own weights win, it *is* that cell, taken from the cache).

Everything runs through the harness's cache (:class:`WeightedCache`: the plain cache's keys
plus the study's own inputs) and :func:`~cpmlang.bench.jobs.eval_job`, so it is resumable and
nothing is recomputed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpmlang.bench.cache import Cache
from cpmlang.bench.experiments import Experiment
from cpmlang.bench.jobs import eval_job
from cpmlang.bench.pool import run_jobs
from cpmlang.bench.scales import Scale, default_cache, default_out, get_scale
from cpmlang.errors import CpmError

__all__ = ["CANDIDATES", "WeightedCache", "run_weight_study"]

# {} is the skill file's own weighting. One relation changed at a time, by a factor of 2.
CANDIDATES: dict[str, list[dict[str, float]]] = {
    "pour": [{}, {"facing_up": 0.5}, {"facing_up": 0.0}, {"tilt": 2.0}, {"align": 2.0}],
    "safe_place": [{}, {"contain": 2.0}, {"touch": 2.0}, {"place": 2.0}, {"place": 0.5}],
}


class WeightedCache(Cache):
    """The cache of evaluations with other composition weights, or on the split's validation
    demonstrations instead of its test ones. The trainings are the plain cache's; an evaluation's
    key gains ``weights`` and ``part`` only when they are set, so that the plain evaluations keep
    their keys (this cache with neither *is* the plain one)."""

    def __init__(
        self, root: str | Path, scale: Scale, data_dir: str | Path, *, weights: dict[str, float] | None = None, part: str = "test"
    ) -> None:
        if part not in ("test", "val"):
            raise CpmError(f"evaluation part must be 'test' or 'val', got {part!r}")
        super().__init__(root, scale, data_dir)
        self.weights = dict(weights or {})
        self.part = part

    def evaluation_inputs(self, experiment: Experiment, seed: int) -> dict:
        return {
            **super().evaluation_inputs(experiment, seed),
            **({"weights": self.weights} if self.weights else {}),
            **({"part": self.part} if self.part != "test" else {}),
        }

    def eval_spec(self, experiment: Experiment, seed: int, threads: int = 1) -> dict:
        return {**super().eval_spec(experiment, seed, threads), "weights": self.weights, "part": self.part}


def _label(weights: dict[str, float]) -> str:
    return "skill's weights (all 1)" if not weights else ", ".join(f"{r} {w:g}" for r, w in weights.items())


def run_weight_study(
    scale: str = "cpu",
    data_dir: str | Path = "data",
    cache_dir: str | Path | None = None,
    out_dir: str | Path | None = None,
    validation_cases: dict[str, int] | None = None,
    validation_seed: int = 0,
    tasks: tuple[str, ...] = ("pour", "safe_place"),
    workers: int = 1,
    log=None,
) -> dict:
    """Choose composition weights on validation cases and evaluate the choice on test cases.

    Args:
        scale: the ``bench tables`` scale whose trained CPMs are used (they must be cached).
        data_dir: the dataset of that run.
        cache_dir: its cache (default ``runs/bench/<scale>``).
        out_dir: where ``weights.json`` / ``weights.md`` go (default the scale's results folder).
        validation_cases: validation cases per task (default: pour 12, safe_place 30).
        validation_seed: the seed drawing validation cases and samples.
        tasks: which tasks to study.
        workers: parallel evaluation processes.

    Returns:
        The result document (also written to ``<out>/weights.json``).
    """
    from cpmlang.bench.report import write_result

    scale_obj = get_scale(scale)
    cache_root = Path(cache_dir) if cache_dir else default_cache(scale_obj.name)
    out = Path(out_dir) if out_dir else default_out(scale_obj.name)
    validation_cases = {"pour": 12, "safe_place": 30, **(validation_cases or {})}
    log = log or (lambda message: None)
    validation_scale = scale_obj.with_changes(cases={**scale_obj.cases, **validation_cases}, seeds=(validation_seed,))

    experiments = [
        Experiment(task, split, "cpm")
        for task in tasks
        for split in ("instance", *(f"category:{c}" for c in scale_obj.categories[task]))
    ]
    plain = Cache(cache_root, scale_obj, data_dir)
    missing = [e.name for e in experiments if plain.trained(e) is None or not plain.has_weights(e)]
    if missing:
        raise CpmError(
            f"{cache_root}: no trained CPM weights for {', '.join(missing)} (an archived result keeps no weights); "
            f"run `cpmlang bench tables --scale {scale_obj.name}` first"
        )

    # 1. Every candidate on validation cases.
    specs, where = [], {}
    for experiment in experiments:
        for index, weights in enumerate(CANDIDATES[experiment.task]):
            cache = WeightedCache(cache_root, validation_scale, data_dir, weights=weights, part="val")
            where[(experiment, index)] = cache
            if cache.evaluated(experiment, validation_seed) is None:
                specs.append(cache.eval_spec(experiment, validation_seed))
    log(f"weights: {len(specs)} validation evaluations to run")
    run_jobs(
        eval_job,
        specs,
        workers,
        lambda r: log(f"validation {r['experiment']} {r.get('inputs', {}).get('weights')}: {r.get('score')}"),
    )

    # 2. The best candidate per split; 3. its test evaluation on the tables' cases and seeds.
    chosen, specs = {}, []
    for experiment in experiments:
        scores = []
        for index in range(len(CANDIDATES[experiment.task])):
            record = where[(experiment, index)].evaluated(experiment, validation_seed)
            scores.append(record["score"] if record and record.get("ok") and record["score"] is not None else -np.inf)
        best = int(np.argmax(scores))  # argmax takes the first maximum: the skill's weights win ties
        chosen[experiment] = (best, scores)
        test_cache = WeightedCache(cache_root, scale_obj, data_dir, weights=CANDIDATES[experiment.task][best])
        specs += [test_cache.eval_spec(experiment, s) for s in scale_obj.seeds if test_cache.evaluated(experiment, s) is None]
    log(f"weights: {len(specs)} test evaluations to run")
    run_jobs(eval_job, specs, workers, lambda r: log(f"test {r['experiment']}@{r['seed']}: {r.get('score')}"))

    rows = []
    for experiment in experiments:
        best, scores = chosen[experiment]
        candidates = CANDIDATES[experiment.task]
        test = [
            WeightedCache(cache_root, scale_obj, data_dir, weights=candidates[best]).evaluated(experiment, s)
            for s in scale_obj.seeds
        ]
        skill = [plain.evaluated(experiment, s) for s in scale_obj.seeds]
        mean = lambda records: (
            float(np.mean([r["score"] for r in records])) if all(r and r.get("score") is not None for r in records) else None
        )  # noqa: E731
        rows.append(
            {
                "task": experiment.task,
                "split": experiment.split,
                "validation": [
                    {"weights": w, "score": None if not np.isfinite(s) else float(s)} for w, s in zip(candidates, scores)
                ],
                "chosen": candidates[best],
                "test_score_chosen": mean(test),
                "test_score_skill_weights": mean(skill),
            }
        )

    lines = [
        "# Composition weights chosen on validation demonstrations",
        "",
        f"The `{scale_obj.name}` scale's trained CPMs (`bench tables`), one per split. Each candidate weighting of the skill "
        f"is scored on the split's validation demonstrations (training categories only; {validation_cases['pour']} pour / "
        f"{validation_cases['safe_place']} safe_place cases, seed {validation_seed}, K = {scale_obj.samples}); the best is "
        f"then evaluated once on the tables' test cases ({scale_obj.cases['pour']} / {scale_obj.cases['safe_place']} per seed, "
        f"seeds {', '.join(map(str, scale_obj.seeds))}). No test number was used to choose.",
        "",
        "| task | split | "
        + " | ".join(f"val: candidate {i}" for i in range(max(map(len, CANDIDATES.values()))))
        + " | chosen | test, chosen | test, skill's weights |",
        "|---|---|" + "---:|" * max(map(len, CANDIDATES.values())) + "---|---:|---:|",
    ]
    for row in rows:
        cells = [f"{v['score']:.1f}" if v["score"] is not None else "n/a" for v in row["validation"]]
        fmt = lambda v: "n/a" if v is None else f"{v:.1f}"  # noqa: E731
        lines.append(
            f"| {row['task']} | {row['split']} | "
            + " | ".join(cells)
            + f" | {_label(row['chosen'])} | {fmt(row['test_score_chosen'])} | {fmt(row['test_score_skill_weights'])} |"
        )
    lines += [
        "",
        "Candidates: "
        + "; ".join(
            f"{task}: " + ", ".join(f"{i} = {_label(w)}" for i, w in enumerate(c))
            for task, c in CANDIDATES.items()
            if task in tasks
        ),
    ]
    data = {
        "scale": scale_obj.name,
        "candidates": {t: CANDIDATES[t] for t in tasks},
        "validation_cases": validation_cases,
        "rows": rows,
    }
    write_result("weights", data, "\n".join(lines), out)
    return data
