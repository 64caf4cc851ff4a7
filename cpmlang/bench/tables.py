"""``cpmlang bench tables``: the paper's tables 1-4 (and the appendix's success-rate tables),
recomputed with every method of :mod:`cpmlang.baselines` through one harness.

This module runs it: select the experiments (:mod:`~cpmlang.bench.experiments`), train and
evaluate what the cache (:mod:`~cpmlang.bench.cache`) lacks as jobs (:mod:`~cpmlang.bench.jobs`,
:mod:`~cpmlang.bench.pool`), aggregate (:mod:`~cpmlang.bench.aggregate`) and write the report
(:mod:`~cpmlang.bench.render`). The sizes are :mod:`~cpmlang.bench.scales`; the paper's numbers
:mod:`~cpmlang.bench.paper_numbers`. Results: one JSON per experiment under
``<out>/experiments/``, ``<out>/REPORT.md`` (+ ``REPORT.json``) with our numbers beside the
paper's, and bar plots of the per-category scores.

Length (~340 lines, over the project's ~300): :func:`run_tables` is one schedule (what to train,
what to evaluate under one or two samplers, what waits for which training) whose parts share its
local state; split, they would pass that state back and forth.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

from cpmlang.bench.aggregate import aggregate, collect_results
from cpmlang.bench.archive import archive_experiment, archived_under_other_inputs, restore_archive
from cpmlang.bench.cache import Cache, split_digest
from cpmlang.bench.experiments import (
    ABLATIONS,
    BASELINES,
    PAPER_TASKS,
    TABLES,
    Experiment,
    Table,
    all_experiments,
    select_experiments,
    table_experiments,
)
from cpmlang.bench.jobs import bench_job
from cpmlang.bench.pool import run_jobs
from cpmlang.bench.render import load_beside, write_experiment_files, write_report
from cpmlang.bench.scales import SCALES, Scale, default_cache, default_out, get_scale, scales_markdown
from cpmlang.files import atomic_write_text

# The names of the tables' layout and of the scales stay importable from here.
__all__ = [
    "ABLATIONS",
    "BASELINES",
    "SCALES",
    "TABLES",
    "PAPER_TASKS",
    "Table",
    "aggregate",
    "all_experiments",
    "default_cache",
    "default_out",
    "ensure_smoke_data",
    "run_tables",
    "scales_markdown",
    "select_experiments",
    "table_experiments",
]


# Base seeds of the smoke dataset, per task: with world v2's experts (38% of pour candidates
# kept) base seed 0's 18 pour candidates leave the instance split without a pour test
# demonstration; base seed 2 gives 7 demonstrations, 3 instance-test and 2 held-out mugs.
SMOKE_BASE_SEEDS = {"pour": 2, "safe_place": 0}


def ensure_smoke_data(folder: Path, sizes: dict[str, int]) -> Path:
    """Simulate a small dataset (both tasks) into ``folder`` unless it is already complete
    (candidates from :data:`SMOKE_BASE_SEEDS`)."""
    from cpmlang.data.examples import build_examples, skill_graphs
    from cpmlang.data.generate import generate_dataset, load_demonstrations
    from cpmlang.data.splits import write_splits
    from cpmlang.paths import skills_dir

    marker = folder / "complete.json"
    if marker.is_file() and json.loads(marker.read_text()) == sizes:
        return folder
    for task, count in sizes.items():
        generate_dataset(task, count, folder, workers=1, shard_size=6, base_seed=SMOKE_BASE_SEEDS.get(task, 0), progress=False)
    demos = load_demonstrations(folder)
    write_splits(demos, folder)
    build_examples(demos, skill_graphs(skills_dir()), folder)
    atomic_write_text(marker, json.dumps(sizes))
    return folder


def _log(message: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def run_tables(
    scale: str | Scale = "smoke",
    data_dir: str | Path | None = None,
    out_dir: str | Path | None = None,
    only: list[str] | None = None,
    cache_dir: str | Path | None = None,
    workers: int = 1,
    threads: int = 1,
    dry_run: bool = False,
    command: str | None = None,
    log: Callable[[str], None] | None = _log,
    sampler: str | None = None,
    sampler_steps: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    gates: bool = True,
    archive_dir: str | Path | None = None,
    beside: str | Path | None = None,
    also_sampler: str | None = None,
    also_sampler_steps: int | None = None,
    also_only: list[str] | None = None,
    also_out: str | Path | None = None,
) -> dict:
    """Compute (or take from the cache) the selected experiments and write the report.

    Args:
        scale: a name of :data:`SCALES` or a :class:`Scale`.
        data_dir: the dataset; default: simulate one into the cache (``smoke``) or ``data``.
        out_dir: results folder (default :func:`default_out`).
        only: ``--only`` patterns (see :func:`select_experiments`).
        cache_dir: cache folder (default ``runs/bench/<scale>``).
        workers: processes running jobs in parallel (``ray``: tasks at once, None for no cap).
        threads: torch threads per job (``ray``: the CPUs each task reserves).
        dry_run: list what would run (and what is cached); compute nothing.
        sampler, sampler_steps: evaluate the diffusion methods with another sampler than the
            scale's (``ddpm``, ``ddim``). Only the evaluations change: the scale's cached
            trainings are reused, and the report goes to ``<default out>-<sampler><steps>``.
        backend, ray_address: where the jobs run (``local`` or ``ray``; :mod:`cpmlang.parallel`).
            The cache and its keys are the same with either.
        gates: run the world's gates first where the scale asks for them
            (:mod:`cpmlang.bench.gates`; a failing gate raises
            :class:`~cpmlang.bench.gates.GateFailure`); False (``--no-gates``) skips them and
            logs that it did.
        archive_dir: the committed copy of the finished results (default ``<out>/archive``;
            :mod:`cpmlang.bench.archive`): restored into the cache first, and each experiment
            is added to it as soon as all its seeds are evaluated, so a run spans sessions.
        beside: the report folder of the same scale's run with another ``sampler`` (e.g.
            ``--sampler ddpm --out DIR``); its table 2 goes into this report beside this one's
            (:func:`~cpmlang.bench.render.sampler_beside_lines`). Read before any work, so a
            wrong folder fails at once.
        also_sampler, also_sampler_steps, also_only, also_out: evaluate the experiments that ``also_only`` selects
            (default: all selected) a second time with ``also_sampler``, in the same pool: each
            training's evaluations under both samplers follow it, so a model whose weights are
            not archived is trained once for both. The second sampler's report is written to
            ``also_out`` (default ``<out>-<sampler>``, with its own archive), exactly as a
            ``--sampler ... --out also_out`` run would write it, and goes beside this one as
            ``beside`` would put it.

    Returns:
        A summary: ``trained``, ``train_cached``, ``evaluated``, ``eval_cached``, ``skipped``
        (splits without data), ``failed`` (name -> message), ``report`` (path).
    """
    from cpmlang.parallel import make_executor

    scale = get_scale(scale) if isinstance(scale, str) else scale
    if beside is not None and also_sampler is not None:
        from cpmlang.errors import CpmError

        raise CpmError("--beside and --also-sampler both name the report that goes beside this one; give one of them")
    second = load_beside(beside) if beside is not None else None
    if second is not None and second["scale"] != scale.name:
        from cpmlang.errors import CpmError

        raise CpmError(f"--beside {beside}: a {second['scale']} run's report; this run is {scale.name} (its test cases differ)")
    make_executor(backend, workers, ray_address=ray_address)  # a bad backend, or Ray missing, fails before any work
    jobs = {"backend": backend, "ray_address": ray_address, "threads": threads}
    log = log or (lambda message: None)
    cache_root = Path(cache_dir) if cache_dir else default_cache(scale.name)
    out = Path(out_dir) if out_dir else default_out(scale.name)
    if sampler is not None:
        from cpmlang.models.sampling import get_sampler

        get_sampler(sampler, sampler_steps)  # an unknown name is a clear error, with the choices
        scale = scale.with_changes(sampler=sampler, sampler_steps=sampler_steps)
        if not out_dir:
            out = out.with_name(f"{out.name}-{sampler}{sampler_steps or ''}")
    if data_dir is None:
        data_dir = ensure_smoke_data(cache_root / "data", scale.generate) if scale.generate else Path("data")
    data_dir = Path(data_dir)
    cache = Cache(cache_root, scale, data_dir)
    archive = Path(archive_dir) if archive_dir else out / "archive"
    summary: dict = {"trained": [], "train_cached": [], "evaluated": [], "eval_cached": [], "skipped": {}, "failed": {}}
    restored = restore_archive(cache, archive)
    if restored:
        log(f"restored {restored} finished entries from {archive}")

    def available(experiment: Experiment) -> bool:
        from cpmlang.data.splits import load_split

        if split_digest(data_dir, experiment.split) is None:
            summary["skipped"][experiment.name] = f"no split file for {experiment.split!r} in {data_dir}"
            return False
        if not (data_dir / experiment.task).is_dir():
            summary["skipped"][experiment.name] = f"no {experiment.task} demonstrations in {data_dir}"
            return False
        if not any(i.startswith(f"{experiment.task}-") for i in load_split(data_dir, experiment.split)["test"]):
            summary["skipped"][experiment.name] = f"split {experiment.split!r} has no {experiment.task} test demonstrations"
            return False
        return True

    selected = [e for e in select_experiments(scale, only) if available(e)]
    # The second sampler's evaluations, their own cache view (the same trainings) and report.
    also = None
    if also_sampler is not None:
        from cpmlang.errors import CpmError
        from cpmlang.models.sampling import get_sampler

        get_sampler(also_sampler, also_sampler_steps)
        also_scale = scale.with_changes(sampler=also_sampler, sampler_steps=also_sampler_steps)
        if (also_scale.sampler, also_scale.sampler_steps) == (scale.sampler, scale.sampler_steps):
            raise CpmError(f"--also-sampler {also_scale.sampler_label}: the run's own sampler; name another")
        also_folder = Path(also_out) if also_out else out.with_name(f"{out.name}-{also_sampler}")
        also = Cache(cache_root, also_scale, data_dir)
        restore_archive(also, also_folder / "archive")
        also_selected = [e for e in select_experiments(scale, also_only) if available(e)] if also_only else list(selected)
    stale = archived_under_other_inputs(cache, selected, archive)
    if stale:
        differing = sorted({k for keys in stale.values() for k in keys})
        log(
            f"{len(stale)} of the selected trainings are archived only under other inputs ({', '.join(differing)} differ), "
            f"so their results are not reused, e.g. {next(iter(stale))}; a dataset rebuilt under other numerics or code "
            "differs in data and split_file (cpmlang.numerics)"
        )
        summary["archived_under_other_inputs"] = stale

    # 1. Train what is not cached (each training once, however many experiments use it).
    trainings = {}
    for experiment in selected + (also_selected if also else []):
        trainings.setdefault(cache.model_folder(experiment), experiment)
    # 2. Evaluations not cached (under each sampler: the view of the cache that keys them); a
    # training restored without its weights is trained again when one of them needs it.
    views = [(cache, selected)] + ([(also, also_selected)] if also else [])
    missing = [(view, e, s) for view, chosen in views for e in chosen for s in scale.seeds if view.evaluated(e, s) is None]
    retrain = {cache.model_folder(e) for _, e, _ in missing if cache.trained(e) and not cache.has_weights(e)}
    to_train = []
    for folder, experiment in trainings.items():
        (summary["train_cached"] if cache.trained(experiment) and folder not in retrain else to_train).append(experiment)
    # A training run now re-keys every evaluation of it (its new record is in their keys), cached or not.
    retraining = {cache.model_folder(e) for e in to_train}
    pending = [
        (view, e, s)
        for view, chosen in views
        for e in chosen
        for s in scale.seeds
        if cache.model_folder(e) in retraining or view.evaluated(e, s) is None
    ]
    to_evaluate = [(e, s) for view, e, s in pending if view is cache]
    summary["train_cached"] = [e.training.name for e in summary["train_cached"]]
    summary["eval_cached"] = [f"{e.name}@{s}" for e in selected for s in scale.seeds if (e, s) not in to_evaluate]
    if dry_run:
        summary["to_train"] = [e.training.name for e in to_train]
        summary["to_evaluate"] = [f"{e.name}@{s}" for e, s in to_evaluate]
        summary["to_evaluate"] += [f"{e.name}@{s} ({view.scale.sampler_label})" for view, e, s in pending if view is not cache]
        return summary

    if scale.gates and not gates:
        summary["gates"] = "skipped"
        log("world gates skipped (--no-gates): this world's tables may reward an average pose (results/gates.md)")
    elif scale.gates and any(e.task == "pour" for e in selected):
        from cpmlang.bench.gates import check_gates

        log("world gates (results/gates.md) before any table ...")
        check_gates(data_dir, out.parent if out_dir is None else out, workers=workers, balance=scale.balance)
    log(
        f"{scale.name}: {len(selected)} experiments; {len(to_train)} trainings and {len(to_evaluate)} evaluations to run, the rest cached ({cache_root})"
    )

    def trained_one(record: dict) -> None:
        if record["ok"]:
            summary["trained"].append(record["experiment"])
            log(f"trained {record['experiment']} in {record['seconds']:.0f} s")
        else:
            summary["failed"][record["experiment"]] = record["error"]
            log(f"FAILED training {record['experiment']}: {record['error']}")

    by_name = {e.name: e for e in selected + (also_selected if also else [])}

    def evaluated_one(record: dict) -> None:
        second = also is not None and record["sampler"] == [also.scale.sampler, also.scale.sampler_steps]
        name = f"{record['experiment']}@{record['seed']}" + (f" ({also.scale.sampler_label})" if second else "")
        if record["ok"]:
            summary["evaluated"].append(name)
            score = "n/a" if record["score"] is None else f"{record['score']:.1f}"
            log(f"evaluated {name}: score {score} over {record['trials']} trials in {record['seconds']:.0f} s")
            if second:
                archive_experiment(also, by_name[record["experiment"]], scale.seeds, also_folder / "archive")
            else:
                archive_experiment(cache, by_name[record["experiment"]], scale.seeds, archive)
        else:
            summary["failed"][name] = record["error"]
            log(f"FAILED evaluating {name}: {record['error']}")

    for experiment in selected:  # finished in an earlier run, not yet archived
        archive_experiment(cache, experiment, scale.seeds, archive)
    for experiment in also_selected if also else []:
        archive_experiment(also, experiment, scale.seeds, also_folder / "archive")
    for experiment in to_train:  # a stale record must not stand while its training reruns
        (cache.model_folder(experiment) / "done.json").unlink(missing_ok=True)
    # Longest first (the cache's past trainings of the same method and task give the estimate;
    # a method never trained here counts as the longest): two workers given a 70-minute
    # training last would finish together an hour later than given it first.
    to_train.sort(key=lambda e: -(cache.expected_training_seconds(e) or float("inf")))
    # The trainings first (the long poles), then the evaluations whose training is already
    # done, in one pool; each training's own evaluations join the pool as soon as it ends, so a
    # worker is never left idle behind the last long training.
    early, waiting_on = [], {}  # waiting_on: a training's name -> the evaluations that follow it
    for view, e, s in pending:
        if cache.model_folder(e) in retraining:
            waiting_on.setdefault(e.training.name, []).append((view, e, s))
        elif cache.trained(e):
            early.append((view, e, s))
    first = [("train", cache.train_spec(e, threads)) for e in to_train]
    first += [("eval", view.eval_spec(e, s, threads)) for view, e, s in early]

    def evaluations_after(record: dict) -> list:
        if record["job"] != "train" or not record["ok"]:
            return []
        # The specs are made now: an evaluation's key holds the finished training's record.
        return [("eval", view.eval_spec(e, s, threads)) for view, e, s in waiting_on.pop(record["experiment"], [])]

    run_jobs(
        bench_job,
        first,
        workers,
        lambda r: (trained_one if r["job"] == "train" else evaluated_one)(r),
        follow_up=evaluations_after,
        **jobs,
    )
    # What is left (an evaluation whose training failed, or one made stale): listed afresh.
    pending = [(view, e, s) for view, chosen in views for e in chosen for s in scale.seeds if view.evaluated(e, s) is None]
    ready = [(view, e, s) for view, e, s in pending if cache.trained(e)]
    for view, experiment, seed in pending:
        if (view, experiment, seed) not in ready and experiment.training.name not in summary["failed"]:
            summary["failed"][f"{experiment.name}@{seed}"] = "its training is not available"
    run_jobs(bench_job, [("eval", view.eval_spec(e, s, threads)) for view, e, s in ready], workers, evaluated_one, **jobs)

    # 3. Results: every experiment of every table whose seeds are all cached (selected or not);
    # the second sampler's report first, so that this one can put it beside its own.
    if also is not None:
        also_results = collect_results(also, data_dir, summary["skipped"])
        write_experiment_files(also_results, also.scale, also_folder, command)
        summary["also_report"] = str(write_report(also_results, also.scale, also_folder, data_dir, summary, command, None))
        second = load_beside(also_folder)
    results = collect_results(cache, data_dir, summary["skipped"])
    write_experiment_files(results, scale, out, command)
    summary["report"] = str(write_report(results, scale, out, data_dir, summary, command, second))
    log(f"wrote {summary['report']}")
    return summary
