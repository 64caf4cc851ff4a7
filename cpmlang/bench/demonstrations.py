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
    openings = pour_openings(data_dir) if "pour" in stats else None
    if openings:
        lines += [
            "",
            f"Pour into narrow openings (A's inner rim radius at most F's): {openings['narrow_share']:.0%} of the "
            f"{openings['candidates']} candidates; the expert succeeds on {openings['narrow_success']:.0%} of them "
            f"and on {openings['wide_success']:.0%} of the wide ones.",
            "",
            "| anchor category | simulated | success rate |",
            "|---|---:|---:|",
            *[
                f"| {name} | {row['simulated']} | {row['success_rate']:.0%} |"
                for name, row in sorted(openings["anchors"].items())
            ],
        ]
    markdown = "\n".join(lines)
    data = {"tasks": stats, **({"pour_openings": openings} if openings else {})}
    write_result("data", data, markdown, out_dir, command=f"cpmlang bench data --data {data_dir}")
    return markdown


def pour_openings(data_dir: str | Path) -> dict | None:
    """How the pour candidates split between narrow openings (A's inner rim radius at most F's)
    and wide ones, and the expert's success rate on each and per anchor category. The objects
    are regenerated from each candidate's scene seed (about 10 ms each)."""
    import numpy as np

    from cpmlang.data.experts import plan_case
    from cpmlang.data.generate import task_attempts
    from cpmlang.data.shards import read_manifest
    from cpmlang.objects import generate
    from cpmlang.sim.scenes import scene_object_seeds
    from cpmlang.tasks.pour import opening_is_narrow

    attempts = task_attempts(data_dir, "pour")
    if attempts is None or not len(attempts["index"]):
        return None
    base_seed = int(read_manifest(Path(data_dir) / "pour" / "manifest.json")["base_seed"])
    narrow, anchors = [], {}
    for index, anchor, success in zip(attempts["index"], attempts["anchor_category"], attempts["success"]):
        case = plan_case("pour", int(index), base_seed)
        seeds = scene_object_seeds(case.scene_seed)
        narrow.append(
            opening_is_narrow(
                generate(case.anchor_category, seeds["anchor"]), generate(case.function_category, seeds["function"])
            )
        )
        row = anchors.setdefault(str(anchor), {"simulated": 0, "kept": 0})
        row["simulated"] += 1
        row["kept"] += int(success)
    narrow, success = np.array(narrow), np.asarray(attempts["success"], bool)
    for row in anchors.values():
        row["success_rate"] = row["kept"] / row["simulated"]
    return {
        "candidates": len(narrow),
        "narrow_share": float(narrow.mean()),
        "narrow_success": float(success[narrow].mean()) if narrow.any() else 0.0,
        "wide_success": float(success[~narrow].mean()) if (~narrow).any() else 0.0,
        "anchors": anchors,
    }
