"""The sampler study's timing pass: seconds of one ``run`` per variant, and its own report.

Protocol: one torch thread; ``scenes`` validation scenes of the instance split per task (the
cases :func:`cpmlang.bench.sampler.cases` draws); on each scene every variant runs once in turn,
so load on the machine falls on all variants alike and the ratios between variants hold even
when the absolute seconds do not; the median over scenes is reported. The machine's load
average is recorded before and after the pass, since a loaded machine stretches every time.

Variants that share a sampler (the same spec, loop, composition and ranking under two labels)
are timed once (:func:`timing_key`).
"""

from __future__ import annotations

import json
import os
import time
from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from cpmlang.bench.sampler import Variant

TIME_BUDGET = 0.2  # of DDPM-200's seconds per run: the default may cost no more (the sampler issue's target)


def timing_key(variant: Variant) -> str:
    """What a variant's time depends on (not its label): the same sampler under two labels is timed once."""
    spec = {k: v for k, v in variant.spec.to_dict().items() if k != "name"}
    return json.dumps(
        {**spec, "naive": variant.naive, "composition": variant.composition, "ranking": variant.ranking}, sort_keys=True
    )


def time_variants(variants: list[Variant], data_dir: str, scenes: int, samples: int, primitives: dict, tasks) -> dict:
    """Median seconds of one run per (task, timing key), with the load average around the pass."""
    from cpmlang.bench.sampler import _run, cases
    from cpmlang.tasks import load_task_skill

    unique = {timing_key(v): v for v in variants}
    variants = list(unique.values())
    torch.set_num_threads(1)
    load_before = os.getloadavg()
    seconds: dict[str, dict[str, list[float]]] = {task: {v.label: [] for v in variants} for task in tasks}
    for task in tasks:
        graph = load_task_skill(task)
        for index, (_, scene) in enumerate(cases(data_dir, task, "val", scenes)):
            for variant in variants:
                start = time.perf_counter()
                _run(variant, graph, scene, samples, index, primitives["instance"])
                seconds[task][variant.label].append(time.perf_counter() - start)
    timing = {
        task: {
            timing_key(v): {"label": v.label, "median": float(np.median(rows[v.label])), "all": rows[v.label]} for v in variants
        }
        for task, rows in seconds.items()
    }
    timing["load_average"] = {"before": list(load_before), "after": list(os.getloadavg())}
    return timing


def timing_rows(timing: dict, reference_key: str, naive_key: str | None) -> dict[str, list[dict]]:
    """Per task, each timed variant's median and its ratio to the reference (DDPM-200), and
    the naive loop's time over each variant's."""
    rows = {}
    for task, by_key in timing.items():
        if task == "load_average":
            continue
        reference = by_key[reference_key]["median"]
        naive = by_key[naive_key]["median"] if naive_key in by_key else None
        rows[task] = [
            {
                "label": entry["label"],
                "seconds": entry["median"],
                "vs_ddpm200": entry["median"] / reference,
                **({"naive_over_this": naive / entry["median"]} if naive else {}),
            }
            for entry in sorted(by_key.values(), key=lambda e: e["median"])
        ]
    return rows


def timing_markdown(rows: dict[str, list[dict]], timing: dict, scenes: int, samples: int, rechosen: dict | None = None) -> str:
    """The timing report: every variant's seconds per run, task by task, fastest first, and
    the default's rule applied again with these times (``rechosen``) when given."""
    load = timing.get("load_average")
    lines = [
        "# Composed sampler: seconds per run by variant (timing pass)",
        "",
        f"Protocol: {scenes} validation scenes of the instance split per task, K = {samples}, one torch thread, "
        "every variant run on each scene in turn (load falls on all alike; read the ratios); median seconds of one "
        "`run` (sampling and ranking). Naive = the paper-style loop (clouds re-encoded every step, one sample and "
        "one constraint per forward pass, the pull-back by autograd through 4x4 matrices).",
        "",
    ]
    if load:
        lines += [
            f"Load average (1, 5, 15 min) before the pass: {', '.join(f'{x:.2f}' for x in load['before'])}; "
            f"after: {', '.join(f'{x:.2f}' for x in load['after'])} (this machine has {os.cpu_count()} cores).",
            "",
        ]
    if rechosen:
        ranked = ", ".join(f"{c['variant']} {c['mean_all']:.1f}" for c in rechosen["ranking"][:5])
        same = "the same choice" if rechosen["chosen"] == rechosen["was"] else "a different choice"
        lines += [
            "## The default's rule with these times",
            "",
            f"Applied to the validation scores of `{rechosen['validation_report']}` (no case re-scored): within the "
            f"budget, best first: {ranked}. Chosen: **{rechosen['chosen']}**; the report chose {rechosen['was']} "
            f"({same}).",
            "",
        ]
    for task, task_rows in rows.items():
        lines += [
            f"## {task}",
            "",
            "| variant | s / run | time / ddpm-200 | within the default's budget (0.2) | naive / this |",
            "|---|---:|---:|---|---:|",
        ]
        for row in task_rows:
            within = "yes" if row["vs_ddpm200"] <= TIME_BUDGET else "no"
            speedup = f"{row['naive_over_this']:.1f}x" if "naive_over_this" in row else "-"
            lines.append(f"| {row['label']} | {row['seconds']:.3f} | {row['vs_ddpm200']:.3f} | {within} | {speedup} |")
        lines.append("")
    return "\n".join(lines)


__all__ = ["TIME_BUDGET", "time_variants", "timing_key", "timing_markdown", "timing_rows"]
