"""``cpmlang bench tables``: the paper's tables 1-4 (and the appendix's success-rate tables),
recomputed with every method of :mod:`cpmlang.baselines` through one harness.

Layout (paper, section 5 and appendix "Additional Results"):

* ``table1``: novel instances (``instance`` split), pour and safe_place, every baseline and CPM;
* ``table2``: novel categories, one split per held-out function category;
* ``table3``: the ablations on the category splits, averaged over the held-out categories;
* ``table4``: each single primitive against the composition, averaged likewise;
* ``table1_success``, ``table2_success``: the same experiments, success rates.

Experiments shared by several tables (CPM on ``category:mug`` is in tables 2, 3 and 4) run
once. The engine (scales, caching, jobs) is :mod:`cpmlang.bench.experiments`; the paper's
numbers are :mod:`cpmlang.bench.paper_numbers`. Results: one JSON per experiment under
``<out>/experiments/``, ``<out>/REPORT.md`` (+ ``REPORT.json``) with our numbers beside the
paper's, and bar plots of the per-category scores.
"""

from __future__ import annotations

import fnmatch
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cpmlang.bench.experiments import (
    SCALES,
    Cache,
    Experiment,
    Scale,
    eval_job,
    get_scale,
    run_jobs,
    split_digest,
    train_job,
)
from cpmlang.bench.paper_numbers import paper_value
from cpmlang.errors import CpmError
from cpmlang.files import atomic_write_text

__all__ = ["TABLES", "Table", "default_cache", "default_out", "run_tables", "select_experiments", "table_experiments"]

TASKS = ("pour", "safe_place")
# ``replay`` is not in the paper: a no-learning reference row that shows what the scorer forgives.
BASELINES = ("replay", "transformer_bc", "taxpose", "pc_ddpm", "part_aware_pc_ddpm", "cpm")
# ``cpm_object_frames`` is not in the paper: it separates the 6D row's two changes;
# ``cpm_direct_sum`` measures this project's pull-back against the paper's literal sum.
ABLATIONS = ("cpm_6d", "cpm_object_frames", "cpm_train_composed", "cpm_direct_sum", "cpm")


def _primitives(task: str) -> tuple[str, ...]:
    from cpmlang.baselines.cpm import load_task_skill

    return tuple(f"primitive:{r}" for r in load_task_skill(task).relations) + ("cpm",)


@dataclass(frozen=True)
class Table:
    """One table of the report.

    Attributes:
        key: ``table1`` ... (also a ``--only`` pattern).
        title: its caption.
        setting: ``instance`` (one column per task) or ``category`` (one split per held-out
            category).
        methods: the rows, per task.
        metric: ``score`` or ``success_rate``.
        average: average the category splits into one column per task (tables 3, 4).
    """

    key: str
    title: str
    setting: str
    methods: Callable[[str], tuple[str, ...]]
    metric: str = "score"
    average: bool = False


TABLES: dict[str, Table] = {
    t.key: t
    for t in [
        Table("table1", "Table 1: novel instances of seen categories (task score)", "instance", lambda task: BASELINES),
        Table("table2", "Table 2: novel categories, by held-out function category (task score)", "category", lambda task: BASELINES),
        Table("table3", "Table 3: ablations, novel categories, averaged over held-out categories (task score)", "category", lambda task: ABLATIONS, average=True),
        Table("table4", "Table 4: single primitives vs composition, novel categories, averaged (task score)", "category", _primitives, average=True),
        Table("table1_success", "Table 1 (appendix): novel instances (success rate, %)", "instance", lambda task: BASELINES, "success_rate"),
        Table("table2_success", "Table 2 (appendix): novel categories (success rate, %)", "category", lambda task: BASELINES, "success_rate"),
    ]
}


def _splits(table: Table, scale: Scale, task: str) -> list[str]:
    return ["instance"] if table.setting == "instance" else [f"category:{c}" for c in scale.categories[task]]


def table_experiments(table: Table, scale: Scale) -> list[Experiment]:
    return [Experiment(task, split, method) for task in TASKS for split in _splits(table, scale, task) for method in table.methods(task)]


def all_experiments(scale: Scale) -> list[Experiment]:
    """Every experiment of every table, once, in a stable order."""
    return sorted({e for table in TABLES.values() for e in table_experiments(table, scale)})


def select_experiments(scale: Scale, only: list[str] | None) -> list[Experiment]:
    """The experiments matching any ``--only`` pattern: a table key (``table3``) or a glob over
    experiment names (``pour/*/cpm``, ``*/category:mug/*``). No patterns: all of them."""
    experiments = all_experiments(scale)
    if not only:
        return experiments
    chosen: set[Experiment] = set()
    for pattern in only:
        if pattern in TABLES:
            chosen.update(table_experiments(TABLES[pattern], scale))
            continue
        matched = [e for e in experiments if fnmatch.fnmatchcase(e.name, pattern)]
        if not matched:
            raise CpmError(f"--only {pattern!r} matches no experiment; tables: {', '.join(TABLES)}; experiments look like {experiments[0].name}")
        chosen.update(matched)
    return sorted(chosen)


def default_out(scale: str) -> Path:
    """``results/bench`` for the committed ``cpu`` run, ``results/bench-<scale>`` otherwise."""
    from cpmlang.paths import results_dir

    return results_dir() / ("bench" if scale == "cpu" else f"bench-{scale}")


def default_cache(scale: str) -> Path:
    from cpmlang.paths import runs_dir

    return runs_dir() / "bench" / scale


def ensure_smoke_data(folder: Path, sizes: dict[str, int]) -> Path:
    """Simulate a small dataset (both tasks) into ``folder`` unless it is already complete."""
    from cpmlang.data.examples import build_examples, skill_graphs
    from cpmlang.data.generate import generate_dataset, load_demonstrations
    from cpmlang.data.splits import write_splits
    from cpmlang.paths import skills_dir

    marker = folder / "complete.json"
    if marker.is_file() and json.loads(marker.read_text()) == sizes:
        return folder
    for task, count in sizes.items():
        generate_dataset(task, count, folder, workers=1, shard_size=6, progress=False)
    demos = load_demonstrations(folder)
    write_splits(demos, folder)
    build_examples(demos, skill_graphs(skills_dir()), folder)
    atomic_write_text(marker, json.dumps(sizes))
    return folder


# -- aggregation -------------------------------------------------------------------------------------


def _spread(values: list[float]) -> float | None:
    """Spread over seeds: the sample standard deviation (None with one seed)."""
    return float(np.std(values, ddof=1)) if len(values) > 1 else None


def aggregate(experiment: Experiment, seeds: list[dict], training: dict | None) -> dict:
    """One experiment's result over its seeds."""
    usable = [s for s in seeds if s.get("trials")]
    out = {
        "experiment": experiment.name, "task": experiment.task, "split": experiment.split, "method": experiment.method,
        "seeds": [{k: s.get(k) for k in ("seed", "cases", "trials", "score", "success_rate", "errors", "seconds", "sample_seconds_per_case", "score_seconds_per_trial")} for s in seeds],
        "cases_per_seed": [s.get("cases") for s in seeds],
        "training": training,
    }
    for metric in ("score", "success_rate"):
        values = [s[metric] for s in usable]
        out[metric] = float(np.mean(values)) if values else None
        out[f"{metric}_std"] = _spread(values)
        out[f"{metric}_per_seed"] = values
    return out


def _cell(table: Table, results: dict[str, dict], task: str, method: str, categories: tuple[str, ...], scale: Scale) -> dict:
    """Our value (mean, std over seeds) of one cell; averaged over categories where asked."""
    splits = ["instance"] if table.setting == "instance" else [f"category:{c}" for c in categories]
    found = [results.get(Experiment(task, s, method).name) for s in splits]
    found = [r for r in found if r and r.get(table.metric) is not None]
    if not found:
        return {"mean": None, "std": None, "splits": 0}
    if len(found) == 1:
        return {"mean": found[0][table.metric], "std": found[0][f"{table.metric}_std"], "splits": 1}
    # Average over categories per seed, then the spread of those averages over seeds.
    per_seed = [np.mean([r[f"{table.metric}_per_seed"][i] for r in found]) for i in range(min(len(r[f"{table.metric}_per_seed"]) for r in found))]
    return {"mean": float(np.mean(per_seed)), "std": _spread(per_seed), "splits": len(found)}


def _fmt(mean, std=None) -> str:
    if mean is None:
        return "n/a"
    return f"{mean:.1f} ± {std:.1f}" if std is not None else f"{mean:.1f}"


def _fmt_paper(value) -> str:
    if value is None:
        return "–"
    return f"{value[0]:.2f} ± {value[1]:.2f}" if isinstance(value, tuple) else f"{value:.2f}"


def _label(name: str, task: str) -> str:
    """A method's row label (a primitive as its constraint, ``<align, rim, rim>``)."""
    from cpmlang.baselines import build_method

    if name.startswith("primitive:"):
        from cpmlang.baselines.cpm import load_task_skill

        relation = name.split(":", 1)[1]
        c = next(c for c in load_task_skill(task).constraints if c.relation == relation)
        return f"⟨{c.relation}, {c.function_part}, {c.anchor_part}⟩"
    return build_method(name).label


def render_table(table: Table, results: dict[str, dict], scale: Scale) -> tuple[list[str], list[dict]]:
    """Markdown lines of one table, and its cells as data (ours: mean, std; the paper's)."""
    lines, cells = [f"### {table.title}", ""], []

    def cell(task: str, method: str, categories: tuple[str, ...], category: str | None = None) -> tuple[str, str]:
        ours = _cell(table, results, task, method, categories, scale)
        paper = paper_value(table.key, method, task, category)
        cells.append({"method": method, "task": task, "category": category, **ours, "paper": paper})
        partial = table.average and ours["splits"] not in (0, len(categories))
        return _fmt(ours["mean"], ours["std"]) + (f" ({ours['splits']}/{len(categories)} categories)" if partial else ""), _fmt_paper(paper)

    if table.setting == "category" and not table.average:  # one column per held-out category
        columns = [(t, c) for t in TASKS for c in scale.categories[t]]
        lines += ["| Method | " + " | ".join(f"{t}: {c}" for t, c in columns) + " |", "|---|" + "---:|" * len(columns)]
        for method in table.methods(TASKS[0]):
            row = [f"{ours} (paper {paper})" for ours, paper in (cell(t, method, (c,), c) for t, c in columns)]
            lines.append(f"| {_label(method, TASKS[0])} | " + " | ".join(row) + " |")
    elif all(table.methods(t) == table.methods(TASKS[0]) for t in TASKS):  # one column per task
        lines += ["| Method | " + " | ".join(f"{t} (ours) | {t} (paper)" for t in TASKS) + " |", "|---|" + "---:|---:|" * len(TASKS)]
        for method in table.methods(TASKS[0]):
            row = [value for t in TASKS for value in cell(t, method, scale.categories[t])]
            lines.append(f"| {_label(method, TASKS[0])} | " + " | ".join(row) + " |")
    else:  # rows differ per task (table 4): one sub-table per task, as the paper prints it
        for task in TASKS:
            lines += [f"| {task} | ours | paper |", "|---|---:|---:|"]
            for method in table.methods(task):
                lines.append(f"| {_label(method, task)} | " + " | ".join(cell(task, method, scale.categories[task])) + " |")
            lines.append("")
    return lines + [""], cells


def plot_categories(table: Table, results: dict[str, dict], scale: Scale, path: Path) -> Path:
    """Grouped bars of a category table (ours, with the spread over seeds; the paper's as x)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(TASKS), figsize=(6 * len(TASKS), 4), squeeze=False)
    for ax, task in zip(axes[0], TASKS):
        methods, categories = table.methods(task), scale.categories[task]
        width = 0.8 / len(methods)
        for i, method in enumerate(methods):
            x = np.arange(len(categories)) + (i - (len(methods) - 1) / 2) * width
            cells = [_cell(table, results, task, method, (c,), scale) for c in categories]
            ax.bar(x, [c["mean"] or 0 for c in cells], width, yerr=[c["std"] or 0 for c in cells], label=_label(method, task), capsize=2)
            paper = [paper_value(table.key if table.key != "table4" else "table2", method, task, c) for c in categories]
            paper = [p[0] if isinstance(p, tuple) else p for p in paper]
            ax.scatter(x, [np.nan if p is None else p for p in paper], marker="x", color="black", zorder=3, s=18)
        ax.set_xticks(np.arange(len(categories)), categories)
        ax.set_ylim(0, 100)
        ax.set_title(f"{task} (held-out function category)")
        ax.set_ylabel("success rate (%)" if table.metric == "success_rate" else "task score")
    axes[0][-1].legend(fontsize=7, loc="upper right")
    figure.suptitle(f"{table.title}; x = the paper's number, bars = ours ({scale.name} scale)", fontsize=9)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def write_report(results: dict[str, dict], scale: Scale, out: Path, data_dir: Path, summary: dict, command: str | None) -> Path:
    from cpmlang.bench.report import write_result

    sampler = scale.sampler + (f"-{scale.sampler_steps}" if scale.sampler_steps else "")
    budget = f"{scale.train_steps} steps" if scale.train_steps else "the config's stopping rule"
    if scale.train_time:
        budget += f" or {scale.train_time} (DD:HH:MM:SS), whichever comes first"
    spread = f"mean ± sample std over {len(scale.seeds)} seeds" if len(scale.seeds) > 1 else "one seed, so no spread"
    introduction = (
        f"Our numbers ({spread}) beside **the paper's published numbers** (Liu et al., CoRL 2023, tables 1-4 and the appendix tables), "
        "always labelled *paper*. "
        f"Protocol: per seed, {scale.cases['pour']} pour and {scale.cases['safe_place']} safe_place test cases drawn from "
        f"the split's held-out demonstrations (fewer where the split has fewer), K = {scale.samples} samples each, every "
        f"sample simulated and scored. Every network: the `{scale.model}` config, {budget}; diffusion sampler {sampler}. "
        f"Data: `{data_dir}`."
    )
    caveats = (
        "Differences from the paper: procedural objects instead of PartNet/ShapeNet; one training per experiment "
        "(the seeds vary test cases and samples, not the weights); Transformer-BC and TAX-Pose are deterministic, so "
        "their K samples differ only through the random subsample of input points; this scale's data, networks and "
        "budgets are much smaller than the paper's."
    )
    lines = [f"# Benchmark tables ({scale.name} scale)", "", introduction, "", caveats, ""]
    if (out / "READING.md").is_file():
        # Written by a person after looking at the numbers (why they differ from the paper's).
        lines += ["**How to read these numbers** (what was measured about why they differ from the paper's): [READING.md](READING.md).", ""]
    tables = {}
    for table in TABLES.values():
        table_lines, cells = render_table(table, results, scale)
        lines += table_lines
        tables[table.key] = cells
        if table.key in ("table2", "table2_success", "table4"):
            image = plot_categories(table, results, scale, out / f"{table.key}.png")
            lines += [f"![{table.key}]({image.name})", ""]
    missing = [e.name for e in all_experiments(scale) if e.name not in results]
    if missing:
        lines += [f"Not available ({len(missing)}): " + ", ".join(f"`{m}`" for m in missing[:40]) + (" ..." if len(missing) > 40 else ""), ""]
    if summary.get("failed"):
        lines += ["Failed in this run:", ""] + [f"- `{k}`: {v.splitlines()[0]}" for k, v in summary["failed"].items()] + [""]
    trainings = {r["training"]["inputs"]["method"] + str(r["training"]["inputs"]["split"]) + r["task"]: r["training"] for r in results.values() if r.get("training")}
    train_s = [t["seconds"] for t in trainings.values()]
    trial_s = {t: [s["score_seconds_per_trial"] for r in results.values() if r["task"] == t for s in r["seeds"] if s.get("score_seconds_per_trial")] for t in TASKS}
    lines += [
        "### Costs measured in this run",
        "",
        f"- training: {np.mean(train_s):.1f} s per training on average ({len(train_s)} trainings, each with all its networks)" if train_s else "- training: n/a",
        *[f"- {t}: {np.mean(v):.3f} s per simulated trial" for t, v in trial_s.items() if v],
        "",
    ]
    data = {"scale": scale.name, "data_dir": str(data_dir), "tables": tables, "experiments": results, "summary": {k: v for k, v in summary.items() if k != "report"}}
    _, md = write_result("REPORT", data, "\n".join(lines), out, command=command)
    return md


# -- the entry point ------------------------------------------------------------------------------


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

    Returns:
        A summary: ``trained``, ``train_cached``, ``evaluated``, ``eval_cached``, ``skipped``
        (splits without data), ``failed`` (name -> message), ``report`` (path).
    """
    from cpmlang.parallel import make_executor

    scale = get_scale(scale) if isinstance(scale, str) else scale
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
    summary: dict = {"trained": [], "train_cached": [], "evaluated": [], "eval_cached": [], "skipped": {}, "failed": {}}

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

    # 1. Train what is not cached (each training once, however many experiments use it).
    trainings = {}
    for experiment in selected:
        trainings.setdefault(cache.model_folder(experiment), experiment)
    to_train = []
    for experiment in trainings.values():
        (summary["train_cached"] if cache.trained(experiment) else to_train).append(experiment)
    summary["train_cached"] = [e.training.name for e in summary["train_cached"]]
    # 2. Evaluations not cached.
    to_evaluate = [(e, s) for e in selected for s in scale.seeds if cache.evaluated(e, s) is None]
    summary["eval_cached"] = [f"{e.name}@{s}" for e in selected for s in scale.seeds if (e, s) not in to_evaluate]
    if dry_run:
        summary["to_train"] = [e.training.name for e in to_train]
        summary["to_evaluate"] = [f"{e.name}@{s}" for e, s in to_evaluate]
        return summary

    log(f"{scale.name}: {len(selected)} experiments; {len(to_train)} trainings and {len(to_evaluate)} evaluations to run, the rest cached ({cache_root})")

    def trained_one(record: dict) -> None:
        if record["ok"]:
            summary["trained"].append(record["experiment"])
            log(f"trained {record['experiment']} in {record['seconds']:.0f} s")
        else:
            summary["failed"][record["experiment"]] = record["error"]
            log(f"FAILED training {record['experiment']}: {record['error']}")

    run_jobs(train_job, [cache.train_spec(e, threads) for e in to_train], workers, trained_one, **jobs)

    def evaluated_one(record: dict) -> None:
        name = f"{record['experiment']}@{record['seed']}"
        if record["ok"]:
            summary["evaluated"].append(name)
            score = "n/a" if record["score"] is None else f"{record['score']:.1f}"
            log(f"evaluated {name}: score {score} over {record['trials']} trials in {record['seconds']:.0f} s")
        else:
            summary["failed"][name] = record["error"]
            log(f"FAILED evaluating {name}: {record['error']}")

    ready = [(e, s) for e, s in to_evaluate if cache.trained(e)]
    for experiment, seed in to_evaluate:
        if (experiment, seed) not in ready and experiment.training.name not in summary["failed"]:
            summary["failed"][f"{experiment.name}@{seed}"] = "its training is not available"
    run_jobs(eval_job, [cache.eval_spec(e, s, threads) for e, s in ready], workers, evaluated_one, **jobs)

    # 3. Results: every experiment of every table whose seeds are all cached (selected or not).
    results = {}
    for experiment in all_experiments(scale):
        if experiment.name in summary["skipped"] or split_digest(data_dir, experiment.split) is None or not (data_dir / experiment.task).is_dir():
            continue
        seeds = [cache.evaluated(experiment, s) for s in scale.seeds]
        if any(s is None for s in seeds):
            continue
        result = aggregate(experiment, seeds, cache.trained(experiment))
        results[experiment.name] = result
        path = out / "experiments" / f"{experiment.slug}.json"
        from cpmlang.bench.report import provenance

        atomic_write_text(path, json.dumps({"provenance": provenance(command), "scale": scale.name, **result}, indent=2) + "\n")
    summary["report"] = str(write_report(results, scale, out, data_dir, summary, command))
    log(f"wrote {summary['report']}")
    return summary


def scales_markdown() -> str:
    """The scales' sizes and costs as a markdown table (for the README)."""
    lines = ["| scale | model | steps per network | cases per seed (pour / safe_place) | K | seeds | sampler | held-out categories | cost |", "|---|---|---:|---|---:|---:|---|---|---|"]
    for s in SCALES.values():
        categories = "; ".join(f"{t}: {', '.join(c)}" for t, c in s.categories.items())
        lines.append(
            f"| `{s.name}` | `{s.model}` | {s.train_steps or 'config'}{' (≤ ' + s.train_time + ')' if s.train_time else ''} | "
            f"{s.cases['pour']} / {s.cases['safe_place']} | {s.samples} | {len(s.seeds)} | {s.sampler}{'-' + str(s.sampler_steps) if s.sampler_steps else ''} | {categories} | {s.cost} |"
        )
    return "\n".join(lines)
