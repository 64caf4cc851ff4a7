"""Issue 15, item 6: the shipped primitives (world v1's data) against the same six retrained on
world v2's data, composed as a user runs them, on validation cases.

Protocol (fixed before the run):

* **primitives**: ``old`` = the shipped ``primitives/`` folder; ``new`` = the same folder with
  the trained relations that ``--new`` holds (``runs/v2-primitives/NAME``: ``cpmlang train
  primitive NAME --data data --split instance --max-steps 3000``) in their place;
* **cases**: the validation part of the instance split of ``--data`` (world v2's
  demonstrations), drawn as ``cpmlang bench sampler --part val`` draws them: pour 40,
  safe_place 100 (``--pour-cases``, ``--place-cases``);
* **sampling**: the shipped default sampler, K = 5 samples a case, seed = case index, the same
  for both sets; every sample simulated and scored;
* **measures**: mean score over all K and of the ranked-first sample, per task, with 95%
  bootstrap intervals over cases, and the paired difference new - old on the same cases;
* **decision**: a task's retrained primitives replace the shipped ones unless the paired
  all-K difference is behind (its interval below 0); the issue asks for the retrain, so a tie
  ships it.

Usage::

    python studies/retrained_primitives.py --new runs/v2-primitives --out results   # results/retrained-primitives.*
    python studies/retrained_primitives.py --tasks pour --out results   # results/retrained-primitives-pour.*
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

TASK_CASES = {"pour": "pour_cases", "safe_place": "place_cases"}


def _root_with(new: Path, shipped: Path, folder: Path) -> list[str]:
    """Fill ``folder`` with links to every shipped primitive, the trained ones of ``new`` in
    their place; returns the names replaced."""
    replaced = []
    for spec in shipped.iterdir():
        if (spec / "spec.yaml").is_file():
            source = new / spec.name
            if (source / "model.safetensors").is_file():
                replaced.append(spec.name)
            else:
                source = spec
            (folder / spec.name).symlink_to(source.resolve())
    return sorted(replaced)


def main(argv=None) -> int:
    from cpmlang.bench.intervals import bootstrap_interval, verdict
    from cpmlang.bench.report import write_result
    from cpmlang.bench.sampler import Variant, score_variant
    from cpmlang.compose.pipeline import load_primitives
    from cpmlang.models.sampling import DEFAULT_SAMPLER, get_sampler
    from cpmlang.paths import shipped_primitives_dir
    from cpmlang.registry import Registry
    from cpmlang.tasks import load_task_skill

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="data")
    parser.add_argument("--new", default="runs/v2-primitives")
    parser.add_argument("--pour-cases", type=int, default=40)
    parser.add_argument("--place-cases", type=int, default=100)
    parser.add_argument("--samples", type=int, default=5)
    parser.add_argument("--tasks", nargs="+", default=list(TASK_CASES))
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)

    shipped = shipped_primitives_dir()
    variant = Variant(f"default ({DEFAULT_SAMPLER})", get_sampler(DEFAULT_SAMPLER))
    rows = {}
    with tempfile.TemporaryDirectory(prefix="cpmlang-retrained-") as folder:
        replaced = _root_with(Path(args.new), shipped, Path(folder))
        roots = {"old": shipped, "new": Path(folder)}
        if not replaced:
            raise SystemExit(f"--new {args.new}: no trained primitive folder (NAME/model.safetensors) to compare")
        for task in args.tasks:
            relations = sorted(set(load_task_skill(task).relations))
            scores = {}
            for label, root in roots.items():
                primitives = load_primitives(relations, Registry.discover(root))
                result = score_variant(
                    variant, task, "val", args.data, getattr(args, TASK_CASES[task]), args.samples, {"instance": primitives}
                )
                scores[label] = np.array([c["scores"] for c in result["cases"]], float)
                print(f"{task} {label}: {scores[label].mean():.1f}", flush=True)
            row = {"cases": len(scores["old"]), "relations": relations, "retrained": [r for r in relations if r in replaced]}
            for key, pick in (("all", lambda s: s.mean(axis=1)), ("rank0", lambda s: s[:, 0])):
                for label in roots:
                    values = pick(scores[label])
                    row[f"{label}_{key}"] = float(values.mean())
                    row[f"{label}_{key}_ci"] = bootstrap_interval(values)
                diff = pick(scores["new"]) - pick(scores["old"])
                row[f"diff_{key}"] = float(diff.mean())
                row[f"diff_{key}_ci"] = bootstrap_interval(diff)
                row[f"diff_{key}_verdict"] = verdict(row[f"diff_{key}_ci"])
            row["ship"] = bool(row["retrained"]) and row["diff_all_verdict"] != "behind"
            rows[task] = row

    def cell(row, key):
        low, high = row[f"{key}_ci"]
        return f"{row[key]:.1f} [{low:.1f}, {high:.1f}]"

    def diff(row, key):
        low, high = row[f"diff_{key}_ci"]
        return f"{row[f'diff_{key}']:+.1f} [{low:+.1f}, {high:+.1f}] {row[f'diff_{key}_verdict']}"

    lines = [
        "# Retrained primitives (world v2's data) against the shipped ones (world v1's), composed, on validation cases",
        "",
        (__doc__ or "").split("Protocol (fixed before the run):")[1].split("Usage::")[0].strip(),
        "",
        "| task | cases | retrained | all K: old | all K: new | new - old | rank 0: old | rank 0: new | new - old | ships |",
        "|---|---:|---|---|---|---|---|---|---|---|",
    ]
    for task, row in rows.items():
        lines.append(
            f"| {task} | {row['cases']} | {', '.join(row['retrained']) or '-'} | {cell(row, 'old_all')} | {cell(row, 'new_all')} "
            f"| {diff(row, 'all')} | {cell(row, 'old_rank0')} | {cell(row, 'new_rank0')} | {diff(row, 'rank0')} "
            f"| {'yes' if row['ship'] else 'no' if row['retrained'] else '-'} |"
        )
    command = "python studies/retrained_primitives.py " + " ".join(argv if argv is not None else sys.argv[1:])
    name = "retrained-primitives" + ("" if set(args.tasks) == set(TASK_CASES) else "-" + "-".join(args.tasks))
    write_result(name, {"rows": rows}, "\n".join(lines), args.out, command)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
