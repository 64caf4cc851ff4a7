"""The `cpu` scale's training budget from measured validation-loss curves (issue 16, item 3).

Protocol (fixed before reading the curves):

* curves: every primitive training under the run folders given (default ``runs/catprim``:
  the held-out-category primitives of the sampler study, `small` config, 1,500 steps, world v1
  data; ``cpmlang train primitive R --split category:C --max-steps 1500``), read from
  Lightning's ``metrics.csv`` (every version, in order, so resumed runs are whole);
* finished runs only: a training counts when its last evaluation is at 95% or more of the
  largest last step among the runs (an unfinished run's curve would end early);
* smoothing: the validation loss averaged over a window of 3 consecutive evaluations (one per
  epoch), since a DDPM's validation loss is a noisy estimate;
* final improvement: the first smoothed value minus the last one; the budget step of a
  training is the first step whose smoothed loss has made 95% of that improvement;
* the scale's budget: the largest budget step over the trainings, rounded up to 100 steps
  (every primitive of the scale gets the same steps, so the slowest sets them).

Usage: ``python studies/budget_curve.py [RUN_DIR ...]``; writes ``results/budget-curve.{json,md}``.
"""

from __future__ import annotations

import csv
import math
import sys
from pathlib import Path

import numpy as np

from cpmlang.bench.report import write_result

WINDOW = 3
SHARE = 0.95


def read_curve(run: Path) -> list[tuple[int, float]]:
    """(step, validation loss) of one training, over all its Lightning versions."""
    points: dict[int, float] = {}
    versions = sorted((run / "logs").glob("version_*/metrics.csv"), key=lambda p: int(p.parent.name.split("_")[1]))
    for path in versions:
        with path.open() as handle:
            for row in csv.DictReader(handle):
                if row.get("val_loss"):
                    points[int(row["step"])] = float(row["val_loss"])
    return sorted(points.items())


def budget_step(curve: list[tuple[int, float]]) -> dict:
    steps = np.array([s for s, _ in curve])
    losses = np.array([v for _, v in curve])
    smooth = np.convolve(losses, np.ones(WINDOW) / WINDOW, mode="valid")
    smooth_steps = steps[WINDOW - 1 :]
    first, last = smooth[0], smooth[-1]
    target = first - SHARE * (first - last)
    reached = int(smooth_steps[np.argmax(smooth <= target)]) if first > last else int(smooth_steps[0])
    return {
        "evaluations": len(curve),
        "last_step": int(steps[-1]),
        "first_smoothed": float(first),
        "last_smoothed": float(last),
        "budget_step": reached,
        "share_of_run": reached / int(steps[-1]),
    }


def main(folders: list[str]) -> None:
    runs = sorted(run for folder in folders for run in Path(folder).iterdir() if (run / "logs").is_dir())
    rows = {}
    for run in runs:
        curve = read_curve(run)
        if len(curve) > WINDOW:
            rows[run.name] = budget_step(curve)
    if not rows:
        raise SystemExit(f"no training curves under {', '.join(folders)}")
    longest = max(row["last_step"] for row in rows.values())
    rows = {name: row for name, row in rows.items() if row["last_step"] >= 0.95 * longest}
    worst = max(row["budget_step"] for row in rows.values())
    budget = int(math.ceil(worst / 100.0) * 100)
    lines = [
        "# Training budget from validation-loss curves (issue 16, item 3)",
        "",
        "Protocol: `studies/budget_curve.py`'s docstring. Validation loss smoothed over 3 evaluations; a training's "
        "budget step is the first at which it has made 95% of its whole improvement (first smoothed value minus the "
        "last); the scale's budget is the largest, rounded up to 100 steps.",
        "",
        "| training | evaluations | last step | first / last smoothed val loss | 95% reached at step | share of the run |",
        "|---|---:|---:|---|---:|---:|",
    ]
    for name, row in rows.items():
        lines.append(
            f"| {name} | {row['evaluations']} | {row['last_step']} | {row['first_smoothed']:.4f} / "
            f"{row['last_smoothed']:.4f} | {row['budget_step']} | {row['share_of_run']:.2f} |"
        )
    median = int(np.median([row["budget_step"] for row in rows.values()]))
    lines += ["", f"Median budget step {median}; largest {worst}: **{budget} steps** per primitive.", ""]
    write_result(
        "budget-curve",
        {"window": WINDOW, "share": SHARE, "rows": rows, "budget": budget, "median_step": median},
        "\n".join(lines),
        command="python studies/budget_curve.py " + " ".join(folders),
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main(sys.argv[1:] or ["runs/catprim"])
