"""Rendering the benchmark's report: markdown tables beside the paper's numbers, bar plots of
the per-category scores, ``REPORT.md`` and ``REPORT.json``, and one JSON per experiment.

A report may also carry a second sampler's table 2 (:func:`sampler_beside_lines`): the same
trainings, test cases and sample seeds evaluated with another sampler (``bench tables
--sampler ddpm --out DIR``), read from that run's ``REPORT.json`` (``bench tables --beside DIR``).

Length (~360 lines, over the project's ~300): every section of the one report (tables, paired
differences, training variance, the second sampler, costs) is rendered here, from the same
aggregates.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cpmlang.bench.aggregate import cell_interval, cell_value, measured_costs, paired_between, paired_difference
from cpmlang.bench.experiments import PAPER_TASKS, TABLES, Experiment, Table, all_experiments, variance_experiments
from cpmlang.bench.jobs import balance_phrase
from cpmlang.bench.paper_numbers import paper_value
from cpmlang.bench.scales import Scale
from cpmlang.files import atomic_write_text

__all__ = ["load_beside", "plot_categories", "render_table", "sampler_beside_lines", "write_experiment_files", "write_report"]


def _fmt(mean, std=None, interval=None) -> str:
    if mean is None:
        return "n/a"
    text = f"{mean:.1f} ± {std:.1f}" if std is not None else f"{mean:.1f}"
    return text + (f" [{interval[0]:.1f}, {interval[1]:.1f}]" if interval else "")


REFERENCE_METHOD = "cpm"  # the method every other row of a table is paired against


def _paired_lines(
    table: Table, results: dict[str, dict], columns: list[tuple[str, tuple[str, ...], str]]
) -> tuple[list[str], list[dict]]:
    """CPM minus each other row of ``table`` on the same test cases, per column
    ``(task, categories, heading)``: markdown lines and the differences as data."""
    others = [m for m in table.methods(columns[0][0]) if m != REFERENCE_METHOD]
    if REFERENCE_METHOD not in table.methods(columns[0][0]) or not others:
        return [], []
    lines = [
        "CPM minus each row on the same test cases (paired; 95% bootstrap interval over cases; ahead / tie / behind: "
        "whether the interval excludes 0):",
        "",
        "| CPM vs | " + " | ".join(heading for _, _, heading in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    data = []
    for other in others:
        row = []
        for task, categories, heading in columns:
            pair = (
                paired_difference(table, results, task, REFERENCE_METHOD, other, categories)
                if other in table.methods(task)
                else None
            )
            if pair is None:
                row.append("n/a")
                continue
            low, high = pair["ci"]
            row.append(f"{pair['difference']:+.1f} [{low:+.1f}, {high:+.1f}] {pair['verdict']}")
            data.append({"method": other, "task": task, "column": heading, **pair})
        lines.append(f"| {_label(other, columns[0][0])} | " + " | ".join(row) + " |")
    return lines + [""], data


def _fmt_paper(value) -> str:
    if value is None:
        return "–"
    return f"{value[0]:.2f} ± {value[1]:.2f}" if isinstance(value, tuple) else f"{value:.2f}"


def _label(name: str, task: str) -> str:
    """A method's row label (a primitive as its constraint, ``<align, rim, rim>``)."""
    from cpmlang.baselines import build_method

    if name.startswith("primitive:"):
        from cpmlang.tasks import load_task_skill

        relation = name.split(":", 1)[1]
        c = next(c for c in load_task_skill(task).constraints if c.relation == relation)
        return f"⟨{c.relation}, {c.function_part}, {c.anchor_part}⟩"
    return build_method(name).label


def render_table(table: Table, results: dict[str, dict], scale: Scale) -> tuple[list[str], dict]:
    """Markdown lines of one table, and its data: ``cells`` (ours: mean, std over seeds,
    interval over cases; the paper's) and ``paired`` (CPM minus each other row)."""
    lines, cells, pairs = [f"### {table.title}", ""], [], []

    def cell(task: str, method: str, categories: tuple[str, ...], category: str | None = None) -> tuple[str, str]:
        ours = cell_value(table, results, task, method, categories)
        ours["ci"] = cell_interval(table, results, task, method, categories)
        paper = paper_value(table.key, method, task, category)
        cells.append({"method": method, "task": task, "category": category, **ours, "paper": paper})
        partial = table.average and ours["splits"] not in (0, len(categories))
        return _fmt(ours["mean"], ours["std"], ours["ci"]) + (
            f" ({ours['splits']}/{len(categories)} categories)" if partial else ""
        ), _fmt_paper(paper)

    if table.setting == "category" and not table.average:  # one column per held-out category
        columns = [(t, c) for t in PAPER_TASKS for c in scale.categories[t]]
        lines += ["| Method | " + " | ".join(f"{t}: {c}" for t, c in columns) + " |", "|---|" + "---:|" * len(columns)]
        for method in table.methods(PAPER_TASKS[0]):
            row = [f"{ours} (paper {paper})" for ours, paper in (cell(t, method, (c,), c) for t, c in columns)]
            lines.append(f"| {_label(method, PAPER_TASKS[0])} | " + " | ".join(row) + " |")
        paired_columns = [(t, (c,), f"{t}: {c}") for t, c in columns]
    elif all(table.methods(t) == table.methods(PAPER_TASKS[0]) for t in PAPER_TASKS):  # one column per task
        lines += [
            "| Method | " + " | ".join(f"{t} (ours) | {t} (paper)" for t in PAPER_TASKS) + " |",
            "|---|" + "---:|---:|" * len(PAPER_TASKS),
        ]
        for method in table.methods(PAPER_TASKS[0]):
            row = [value for t in PAPER_TASKS for value in cell(t, method, scale.categories[t])]
            lines.append(f"| {_label(method, PAPER_TASKS[0])} | " + " | ".join(row) + " |")
        paired_columns = [(t, scale.categories[t], t) for t in PAPER_TASKS]
    else:  # rows differ per task (table 4): one sub-table per task, as the paper prints it
        for task in PAPER_TASKS:
            lines += [f"| {task} | ours | paper |", "|---|---:|---:|"]
            for method in table.methods(task):
                lines.append(f"| {_label(method, task)} | " + " | ".join(cell(task, method, scale.categories[task])) + " |")
            lines.append("")
            paired, task_pairs = _paired_lines(table, results, [(task, scale.categories[task], task)])
            lines += paired
            pairs += task_pairs
        paired_columns = []
    lines.append("")
    if paired_columns:
        paired, pairs = _paired_lines(table, results, paired_columns)
        lines += paired
    return lines, {"cells": cells, "paired": pairs}


def _variance_lines(results: dict[str, dict], scale: Scale) -> tuple[list[str], list[dict]]:
    """The training-variance rows: each method of :attr:`Scale.variance` trained with a second
    seed, against its first training on the same test cases, per held-out category."""
    experiments = [e for e in variance_experiments(scale) if e.name in results]
    if not experiments:
        return [], []
    lines = [
        "### Training variance: a second training seed, novel categories (task score)",
        "",
        "The same method, task, split, budget, test cases and sample seeds; only the training seed differs (the "
        "seeds above vary test cases and samples, not the weights). Difference = second training minus first, paired "
        "on the same cases, 95% bootstrap interval.",
        "",
        "| task | held-out category | method | first training | second training | second minus first |",
        "|---|---|---|---:|---:|---|",
    ]
    data = []
    for experiment in experiments:
        first = Experiment(experiment.task, experiment.split, experiment.method)
        pair = paired_between(results, [(experiment.name, first.name)])
        a, b = results.get(first.name, {}).get("score"), results[experiment.name].get("score")
        difference = (
            f"{pair['difference']:+.1f} [{pair['ci'][0]:+.1f}, {pair['ci'][1]:+.1f}] {pair['verdict']}" if pair else "n/a"
        )
        lines.append(
            f"| {experiment.task} | {experiment.category} | {_label(experiment.method, experiment.task)} | "
            f"{_fmt(a)} | {_fmt(b)} | {difference} |"
        )
        data.append({"experiment": experiment.name, "first": a, "second": b, "paired": pair})
    return lines + [""], data


def load_beside(folder: str | Path) -> dict:
    """Another run's ``REPORT.json`` for :func:`sampler_beside_lines`: ``{"sampler", "scale",
    "experiments", "folder"}``.

    Raises:
        CpmError: the folder has no readable ``REPORT.json``, or it names no sampler.
    """
    from cpmlang.errors import CpmError

    path = Path(folder) / "REPORT.json"
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CpmError(f"{path}: expected the REPORT.json of a `bench tables --sampler ...` run ({error})") from None
    if not report.get("sampler"):
        raise CpmError(f"{path}: names no sampler (written before reports recorded theirs); rerun its `bench tables` command")
    return {
        "sampler": report["sampler"],
        "scale": report.get("scale"),
        "experiments": report["experiments"],
        "folder": str(folder),
    }


def sampler_beside_lines(results: dict[str, dict], scale: Scale, beside: dict) -> tuple[list[str], dict]:
    """Table 2 again with the sampler of ``beside`` (:func:`load_beside`), for the methods that
    run evaluated: each cell as this report's sampler, the other, and the other minus this one
    paired on the same test cases and sample seeds; then CPM against each baseline with the
    other sampler. Markdown lines and the data."""
    table = TABLES["table2"]
    other, label = beside["experiments"], beside["sampler"]
    columns = [(t, c) for t in PAPER_TASKS for c in scale.categories[t]]
    methods = [
        m for m in table.methods(PAPER_TASKS[0]) if any(Experiment(t, f"category:{c}", m).name in other for t, c in columns)
    ]
    if not methods:
        return [], {}
    this = scale.sampler_label
    lines = [
        f"### Table 2 with {label} beside {this} (task score)",
        "",
        f"The same trainings, test cases and sample seeds evaluated with {label} (`{beside['folder']}`); each cell: "
        f"{this} / {label} / {label} minus {this} on the same cases (paired, 95% bootstrap interval).",
        "",
        "| Method | " + " | ".join(f"{t}: {c}" for t, c in columns) + " |",
        "|---|" + "---:|" * len(columns),
    ]
    cells = []
    for method in methods:
        row = []
        for task, category in columns:
            name = Experiment(task, f"category:{category}", method).name
            a, b = (results.get(name) or {}).get("score"), (other.get(name) or {}).get("score")
            pair = paired_between({"a": other.get(name) or {}, "b": results.get(name) or {}}, [("a", "b")])
            difference = (
                f"{pair['difference']:+.1f} [{pair['ci'][0]:+.1f}, {pair['ci'][1]:+.1f}] {pair['verdict']}" if pair else "n/a"
            )
            row.append(f"{_fmt(a)} / {_fmt(b)} / {difference}")
            cells.append({"method": method, "task": task, "category": category, "this": a, "other": b, "paired": pair})
        lines.append(f"| {_label(method, PAPER_TASKS[0])} | " + " | ".join(row) + " |")
    lines.append("")
    paired, pairs = _paired_lines(table, other, [(t, (c,), f"{t}: {c}") for t, c in columns])
    if paired:
        lines += [f"With {label}:", "", *paired]
    return lines, {"sampler": label, "folder": beside["folder"], "cells": cells, "paired": pairs}


def plot_categories(table: Table, results: dict[str, dict], scale: Scale, path: Path) -> Path:
    """Grouped bars of a category table (ours, with the spread over seeds; the paper's as x)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, len(PAPER_TASKS), figsize=(6 * len(PAPER_TASKS), 4), squeeze=False)
    for ax, task in zip(axes[0], PAPER_TASKS):
        methods, categories = table.methods(task), scale.categories[task]
        width = 0.8 / len(methods)
        for i, method in enumerate(methods):
            x = np.arange(len(categories)) + (i - (len(methods) - 1) / 2) * width
            cells = [cell_value(table, results, task, method, (c,)) for c in categories]
            ax.bar(
                x,
                [c["mean"] or 0 for c in cells],
                width,
                yerr=[c["std"] or 0 for c in cells],
                label=_label(method, task),
                capsize=2,
            )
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


def write_report(
    results: dict[str, dict],
    scale: Scale,
    out: Path,
    data_dir: Path,
    summary: dict,
    command: str | None,
    beside: dict | None = None,
) -> Path:
    """Write ``<out>/REPORT.md`` and ``REPORT.json`` (and the plots); with ``beside``
    (:func:`load_beside`) also table 2 with that run's sampler. Returns the markdown's path."""
    from cpmlang.bench.report import write_result

    sampler = scale.sampler_label
    budget = f"{scale.train_steps} steps" if scale.train_steps else "the config's stopping rule"
    if scale.train_time:
        budget += f" or {scale.train_time} (DD:HH:MM:SS), whichever comes first"
    spread = f"mean ± sample std over {len(scale.seeds)} seeds" if len(scale.seeds) > 1 else "one seed, so no spread"
    spread += ", [95% bootstrap interval over test cases, resampled within each held-out category]"
    introduction = (
        f"Our numbers ({spread}) beside **the paper's published numbers** (Liu et al., CoRL 2023, tables 1-4 and the appendix tables), "
        "always labelled *paper*. "
        f"Protocol: per seed, {scale.cases['pour']} pour and {scale.cases['safe_place']} safe_place test cases drawn from "
        f"the split's held-out demonstrations (fewer where the split has fewer"
        + (f"; their {balance_phrase(scale.balance)}" if scale.balance else "")
        + f"), K = {scale.samples} samples each, every "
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
    if summary.get("gates") == "skipped":
        lines += [
            "**The world's gates were not run** (`--no-gates`): these tables come from a world that may reward an "
            "average pose; the gates' last result is `results/gates.md`.",
            "",
        ]
    if (out / "READING.md").is_file():
        # Written by a person after looking at the numbers (why they differ from the paper's).
        lines += [
            "**How to read these numbers** (what was measured about why they differ from the paper's): [READING.md](READING.md).",
            "",
        ]
    tables = {}
    for table in TABLES.values():
        table_lines, table_data = render_table(table, results, scale)
        lines += table_lines
        tables[table.key] = table_data
        if table.key in ("table2", "table2_success", "table4"):
            image = plot_categories(table, results, scale, out / f"{table.key}.png")
            lines += [f"![{table.key}]({image.name})", ""]
    variance_lines, variance = _variance_lines(results, scale)
    lines += variance_lines
    second = {}
    if beside is not None:
        beside_lines, second = sampler_beside_lines(results, scale, beside)
        lines += beside_lines
    missing = [e.name for e in all_experiments(scale) if e.name not in results]
    if missing:
        lines += [
            f"Not available ({len(missing)}): "
            + ", ".join(f"`{m}`" for m in missing[:40])
            + (" ..." if len(missing) > 40 else ""),
            "",
        ]
    if summary.get("failed"):
        lines += ["Failed in this run:", ""] + [f"- `{k}`: {v.splitlines()[0]}" for k, v in summary["failed"].items()] + [""]
    train_s, trial_s = measured_costs(results)
    lines += [
        "### Costs measured in this run",
        "",
        f"- training: {np.mean(train_s):.1f} s per training on average ({len(train_s)} trainings, each with all its networks)"
        if train_s
        else "- training: n/a",
        *[f"- {t}: {np.mean(v):.3f} s per simulated trial" for t, v in trial_s.items() if v],
        "",
    ]
    data = {
        "scale": scale.name,
        "sampler": sampler,
        "data_dir": str(data_dir),
        "tables": tables,
        "training_variance": variance,
        "second_sampler": second,
        "experiments": results,
        "summary": {k: v for k, v in summary.items() if k != "report"},
    }
    _, md = write_result("REPORT", data, "\n".join(lines), out, command=command)
    return md


def write_experiment_files(results: dict[str, dict], scale: Scale, out: Path, command: str | None) -> None:
    """``<out>/experiments/<slug>.json``: each experiment's result, with its provenance.

    A file whose result is unchanged keeps the provenance it has: a staged run rewrites every
    experiment of the report, and the command and commit of a file are those that computed it.
    """
    from cpmlang.bench.report import provenance

    for result in results.values():
        path = out / "experiments" / f"{Experiment(result['task'], result['split'], result['method']).slug}.json"
        body = {"scale": scale.name, **result}
        origin = provenance(command)
        if path.exists():
            try:
                previous = json.loads(path.read_text())
            except (OSError, ValueError):
                previous = {}
            if json.loads(json.dumps(body)) == {k: v for k, v in previous.items() if k != "provenance"}:
                origin = previous.get("provenance", origin)
        atomic_write_text(path, json.dumps({"provenance": origin, **body}, indent=2) + "\n")
