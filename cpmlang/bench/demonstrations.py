"""``cpmlang bench data``: candidates simulated and demonstrations kept, per category
(``results/data.md``, the paper's table of simulations and successful demonstrations)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["run_data_benchmark"]


def run_data_benchmark(data_dir: str | Path = "data", out_dir: str | Path | None = None) -> str:
    """Count the dataset's candidates and kept demonstrations, write the report; returns its markdown."""
    from cpmlang.bench.report import write_result
    from cpmlang.data.generate import dataset_statistics

    stats = dataset_statistics(data_dir)
    lines = [
        "# Demonstrations",
        "",
        "Candidates simulated by the experts and successful demonstrations kept (the paper's table of simulations and successful demonstrations).",
        "",
        "| task | function category | simulated | kept | success rate |",
        "|---|---|---:|---:|---:|",
    ]
    for task, entry in stats.items():
        for category, row in sorted(entry["categories"].items()):
            lines.append(f"| {task} | {category} | {row['simulated']} | {row['kept']} | {row['success_rate']:.0%} |")
        rate = entry["kept_per_worker_minute"]
        lines.append(
            f"| **{task}** | all | **{entry['simulated']}** | **{entry['kept']}** | {entry['kept'] / max(entry['simulated'], 1):.0%} |"
        )
        if rate:
            lines.append(f"| | kept per worker-minute | | {rate:.1f} | |")
    markdown = "\n".join(lines)
    write_result("data", {"tasks": stats}, markdown, out_dir, command=f"cpmlang bench data --data {data_dir}")
    return markdown
