"""The ``cpmlang bench`` commands behind their arguments: each runs one benchmark, prints its
summary and returns the exit status (``cpmlang.cli.bench_commands`` only parses and calls)."""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = [
    "data_command",
    "perception_command",
    "primitives_command",
    "sampler_command",
    "segmenter_command",
    "tables_command",
    "weights_command",
]


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def tables_command(
    scale: str, *, scales: bool = False, dry_run: bool = False, backend: str = "local", workers: int | None = None, **options
) -> int:
    """``bench tables``: the scales' table (``scales``), the dry run's lists, or the run's summary."""
    from cpmlang.bench.scales import scales_markdown
    from cpmlang.bench.tables import run_tables

    if scales:
        print(scales_markdown())
        return 0
    workers = workers if workers is not None else (1 if backend == "local" else None)
    summary = run_tables(scale, workers=workers, dry_run=dry_run, backend=backend, **options)
    if dry_run:
        for key in ("to_train", "to_evaluate", "train_cached", "eval_cached"):
            print(f"{key} ({len(summary[key])}):")
            for name in summary[key]:
                print(f"  {name}")
        for name, reason in summary["skipped"].items():
            print(f"skipped {name}: {reason}")
        return 0
    print(
        f"trained {len(summary['trained'])} (cached {len(summary['train_cached'])}), evaluated {len(summary['evaluated'])} "
        f"(cached {len(summary['eval_cached'])}), skipped {len(summary['skipped'])}, failed {len(summary['failed'])}; report {summary['report']}"
    )
    return 1 if summary["failed"] else 0


def sampler_command(*arguments, time_only: bool = False, **options) -> int:
    """``bench sampler``: the arguments of :func:`~cpmlang.bench.sampler.run_sampler_benchmark`; prints each row."""
    from cpmlang.bench.sampler import run_sampler_benchmark

    data = run_sampler_benchmark(*arguments, time_only=time_only, **options)
    if time_only:
        for task, rows in data["rows"].items():
            for row in rows:
                print(f"{task:<10} {row['label']:<40} {row['seconds']:6.2f} s  {row['vs_ddpm200']:5.2f} of ddpm-200")
        return 0
    for task, rows in data["rows"].items():
        for label, row in rows.items():
            seconds = f"{row['seconds_per_run']:6.2f} s" if "seconds_per_run" in row else "      -"
            print(f"{task:<10} {label:<40} {seconds}  all K {row['all']:5.1f}  rank 0 {row['rank0']:5.1f}")
    return 0


def weights_command(scale: str, data_dir: str | Path, **options) -> int:
    """``bench weights``: the study, then each split's choice and test scores."""
    from cpmlang.bench.weights import run_weight_study

    data = run_weight_study(scale, data_dir, log=_stderr, **options)
    for row in data["rows"]:
        print(
            f"{row['task']:<11} {row['split']:<20} chosen {row['chosen'] or 'skill weights'}: test {row['test_score_chosen']} (skill weights {row['test_score_skill_weights']})"
        )
    return 0


def primitives_command(data_dir: str | Path, names: list[str], cases: int, out_dir: str | Path | None) -> int:
    from cpmlang.bench.primitives import run_primitives_benchmark

    run_primitives_benchmark(data_dir, names, cases, out_dir)
    return 0


def data_command(data_dir: str | Path, out_dir: str | Path | None) -> int:
    from cpmlang.bench.demonstrations import run_data_benchmark

    print(run_data_benchmark(data_dir, out_dir))
    return 0


def segmenter_command(
    data_dir: str,
    cache: str | None,
    max_steps: int,
    out_dir: str | None,
    compare: list[str] | None,
    val: str,
    extra_clouds: str | None = None,
    force: bool = False,
) -> int:
    """``bench segmenter``: the held-out-group benchmark, or (``compare``) trained segmenters on a validation render."""
    from cpmlang.bench.segmenter import run_segmenter_benchmark
    from cpmlang.training import quiet_lightning as _quiet_lightning

    _quiet_lightning()
    if compare:
        from cpmlang.bench.segmenter import compare_on_validation

        compared = compare_on_validation(compare, val, out_dir)
        for name, row in compared["segmenters"].items():
            print(f"{name}: mean IoU {row['mean_iou']:.3f}, tools {row['mean_iou_tools']:.3f}")
        return 0
    from cpmlang.bench.segmenter import DEFAULT_CACHE

    data = run_segmenter_benchmark(
        data_dir, cache or DEFAULT_CACHE, max_steps, out_dir=out_dir, log=_stderr, extra_clouds=extra_clouds, force=force
    )
    for key, value in data["summary"].items():
        print(f"{key}: {'n/a' if value is None else round(value, 3)}")
    return 0


def perception_command(
    data_dir: str, *, setting: str, primitives: str, scale: str, pour_cases: int | None, place_cases: int | None, **options
) -> int:
    """``bench perception``: the cases per task (the setting's defaults, or the scale's with the
    tables' primitives, where not given), the benchmark, then each row."""
    from cpmlang.bench.perception import run_perception_benchmark
    from cpmlang.bench.scales import get_scale

    defaults = (
        {"pour": 10, "safe_place": 20}
        if setting == "instance"
        else {"pour": 10, "safe_place": 10}
        if primitives == "shipped"
        else None
    )
    cases = None
    if pour_cases is not None or place_cases is not None or defaults:
        base = defaults or get_scale(scale).cases
        cases = {
            "pour": pour_cases if pour_cases is not None else base["pour"],
            "safe_place": place_cases if place_cases is not None else base["safe_place"],
        }
    data = run_perception_benchmark(data_dir, cases, setting=setting, scale=scale, primitives=primitives, log=_stderr, **options)
    for row in data["rows"]:
        score = "n/a" if row["score"] is None else f"{row['score']:5.1f}"
        success = "n/a" if row["success_rate"] is None else f"{row['success_rate']:.0%}"
        print(
            f"{row['task']:<11} {row['split']:<20} {row['condition']:<44} score {score}  success {success}  failed {row['runs_failed']}"
        )
    return 0
