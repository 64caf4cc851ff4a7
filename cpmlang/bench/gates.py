"""``cpmlang bench gates``: does the world reward a good pose and only a good pose?

A benchmark can only separate methods if its world refuses what needs no learning. Before any
table (``cpmlang bench tables`` runs this first and stops when a gate fails) and on demand,
three references are scored on the test cases of every novel-category pour split (the split
``category-<F>`` of each pour function category), with their numbers written to
``results/gates.md``:

* replay (:class:`~cpmlang.baselines.replay.Replay`): K random training trajectories mapped into
  the scene's object frames; its mean score must be at most :data:`REPLAY_MAX`;
* average pose (:class:`~cpmlang.baselines.average_pose.AveragePose`): the training
  demonstrations' mean object-frame trajectory; at most :data:`AVERAGE_MAX`;
* expert: the test demonstrations' own stored poses, scored again; at least :data:`EXPERT_MIN`
  on every split (the scorer is deterministic, so this checks that what the data generator
  kept is still what the scorer rewards, and that the kept demonstrations are clear successes).

**Where the references score** (a diagnosis beside the gates, which are judged on all of a
split's cases): each case is *narrow* (A's opening no wider than F's,
:func:`cpmlang.tasks.pour.opening_is_narrow`, the world's own split of the pour candidates) or
*wide*, and the report gives both strata and each anchor category. Pouring into a wide
opening succeeds from most poses above it, and no physical change tried made it refuse an
average pose (``studies/world_gate_levers.py``: particles that bounce, restitution 0.3 and
0.5, moved no reference by more than a point on validation scenes).

Protocol: the test cases of a split are drawn as the ``cpu`` tables draw them
(:func:`cpmlang.bench.jobs.draw_cases`, seed 0, the first ``cases`` with the skill's parts,
anchor categories in turn: ``balance``);
replay draws K = ``samples`` trajectories a case (seed = case index); the average pose and the
expert are one trajectory a case. [a, b] is a 95% bootstrap interval over cases; a gate is
judged on the mean.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpmlang.bench.jobs import balance_phrase
from cpmlang.bench.scales import SCALES
from cpmlang.errors import CpmError

__all__ = ["AVERAGE_MAX", "EXPERT_MIN", "REPLAY_MAX", "GateFailure", "check_gates", "run_gates"]

REPLAY_MAX = 20.0
AVERAGE_MAX = 30.0
EXPERT_MIN = 95.0
TASK = "pour"


class GateFailure(CpmError):
    """A world that fails a gate; the message carries the numbers."""


def _score_case(job: tuple) -> tuple[int, list[float]]:
    """(index, scores) of one case ``(index, (scene, trajectories (n, 2, 4, 4)))``, one
    simulator for all its trajectories."""
    from cpmlang.tasks import score_trajectories

    index, (scene, poses) = job
    return index, [r.score for r in score_trajectories(scene, TASK, poses)]


def _narrow(scene) -> bool:
    """Whether a (generated) case pours into an opening no wider than F's; the generators' info
    is enough, no physical model is built."""
    from cpmlang.sim.bodies import generated
    from cpmlang.tasks.pour import opening_is_narrow

    anchor, function = scene.anchor, scene.function
    return opening_is_narrow(generated(anchor.category, anchor.seed), generated(function.category, function.seed))


def run_gates(
    data_dir: str | Path = "data",
    out_dir: str | Path | None = None,
    cases: int = 40,
    samples: int = 5,
    workers: int = 1,
    command: str | None = None,
    balance: str | None = SCALES["cpu"].balance,
) -> dict:
    """Score the three references on every novel-category pour split; write ``gates.json`` and
    ``gates.md`` to ``out_dir`` (default results/); return the data (``passed`` is whether every
    gate holds). Training the references is instant (they store poses). ``balance``: as the
    scale's (:class:`~cpmlang.bench.scales.Scale`; default the ``cpu`` tables' draw, which the
    gates stand for), None for the seeded order alone."""
    import tempfile

    from cpmlang.baselines import build_method
    from cpmlang.baselines.data import split_demonstrations
    from cpmlang.bench.intervals import bootstrap_interval
    from cpmlang.bench.jobs import draw_cases
    from cpmlang.bench.report import write_result
    from cpmlang.models.config import preset
    from cpmlang.parallel import make_executor
    from cpmlang.tasks import get_task, load_task_skill, skill_supported

    graph = load_task_skill(TASK)
    splits = [f"category-{c}" for c in get_task(TASK).function_categories]
    jobs, layout = [], []
    with tempfile.TemporaryDirectory(prefix="cpmlang-gates-") as folder:
        for split in splits:
            name = split.replace("category-", "category:")
            replay, average = build_method("replay"), build_method("average_pose")
            replay.train(data_dir, name, TASK, preset("small"), Path(folder) / split / "replay")
            average.train(data_dir, name, TASK, preset("small"), Path(folder) / split / "average")
            test = split_demonstrations(data_dir, TASK, name)["test"]
            for index, (demo, scene) in enumerate(
                draw_cases(test, TASK, name, 0, cases, lambda s: skill_supported(graph, s), balance)
            ):
                poses = np.concatenate(
                    [replay.sample(scene, samples, seed=index), average.sample(scene, 1, seed=index), demo.poses[None]]
                )
                jobs.append((scene, poses))
                layout.append((split, demo.anchor_category, _narrow(scene)))
    scores = [None] * len(jobs)
    for index, result in make_executor("local", workers).map_unordered(_score_case, list(enumerate(jobs))):
        scores[index] = result

    def summary(cases: list[np.ndarray]) -> dict:
        """Means and intervals of the three references over some cases' score rows."""
        row: dict = {"cases": len(cases)}
        if not cases:
            return row
        per_case = np.stack(cases)
        for key, values in (
            ("replay", per_case[:, :samples].mean(axis=1)),
            ("average_pose", per_case[:, samples]),
            ("expert", per_case[:, -1]),
        ):
            row[key] = float(values.mean())
            row[f"{key}_ci"] = bootstrap_interval(values)
        return row

    rows = {}
    for split in splits:
        mine = [(narrow, np.asarray(s)) for (name, _, narrow), s in zip(layout, scores) if name == split]
        row = summary([s for _, s in mine])
        row["narrow"] = summary([s for narrow, s in mine if narrow])
        row["wide"] = summary([s for narrow, s in mine if not narrow])
        rows[split] = row
    # The same scores by anchor category over all splits: which anchors forgive (a diagnosis).
    by_anchor = {
        anchor: summary([np.asarray(s) for (_, a, _), s in zip(layout, scores) if a == anchor])
        for anchor in sorted({a for _, a, _ in layout})
    }
    failures = []
    for split, row in rows.items():
        if not row["cases"]:
            failures.append(f"{split}: no test cases")
            continue
        if row["replay"] > REPLAY_MAX:
            failures.append(f"{split}: replay scores {row['replay']:.1f} > {REPLAY_MAX:g}")
        if row["average_pose"] > AVERAGE_MAX:
            failures.append(f"{split}: average pose scores {row['average_pose']:.1f} > {AVERAGE_MAX:g}")
        if row["expert"] < EXPERT_MIN:
            failures.append(f"{split}: the expert's stored poses score {row['expert']:.1f} < {EXPERT_MIN:g}")
    data = {
        "task": TASK,
        "cases": cases,
        "balance": balance,
        "samples": samples,
        "splits": rows,
        "by_anchor": by_anchor,
        "failures": failures,
        "passed": not failures,
    }

    def cell(row, key):
        if not row["cases"]:
            return "-"
        low, high = row[f"{key}_ci"]
        return f"{row[key]:.1f} [{low:.1f}, {high:.1f}]"

    def table(stratum: str | None) -> list[str]:
        return [
            "| split | cases | replay | average pose | expert |",
            "|---|---:|---|---|---|",
            *[
                f"| {split} | {part['cases']} | {cell(part, 'replay')} | {cell(part, 'average_pose')} | {cell(part, 'expert')} |"
                for split, row in rows.items()
                for part in [row[stratum] if stratum else row]
                if row["cases"]
            ],
        ]

    lines = [
        "# World gates (pour, novel categories)",
        "",
        f"Gates: replay <= {REPLAY_MAX:g}, average pose <= {AVERAGE_MAX:g}, the expert's stored poses >= {EXPERT_MIN:g}, "
        "on every split. "
        f"Protocol: up to {cases} test cases a split drawn as the benchmark draws them (seed 0"
        + (f"; {balance_phrase(balance)}" if balance else "")
        + f"); replay K = {samples} "
        "a case; average pose and expert one trajectory a case; [a, b] = 95% bootstrap interval over cases.",
        "",
        *table(None),
        "",
        "**All gates hold.**" if not failures else "**Gates failed:** " + "; ".join(failures) + ".",
        "",
        "The same cases split by opening (a diagnosis, not a gate): narrow = A's inner rim radius at most F's.",
        "",
        "Narrow openings:",
        "",
        *table("narrow"),
        "",
        "Wide openings:",
        "",
        *table("wide"),
        "",
        "By anchor category (all splits together; a diagnosis):",
        "",
        "| anchor | cases | replay | average pose | expert |",
        "|---|---:|---:|---:|---:|",
        *[
            f"| {anchor} | {e['cases']} | {e['replay']:.1f} | {e['average_pose']:.1f} | {e['expert']:.1f} |"
            for anchor, e in by_anchor.items()
        ],
    ]
    write_result("gates", data, "\n".join(lines), out_dir, command=command or f"cpmlang bench gates --data {data_dir}")
    return data


def check_gates(data_dir: str | Path, out_dir: str | Path | None = None, **options) -> dict:
    """:func:`run_gates`, raising :class:`GateFailure` with the numbers when a gate fails."""
    data = run_gates(data_dir, out_dir, **options)
    if not data["passed"]:
        raise GateFailure("the world fails its gates (results/gates.md): " + "; ".join(data["failures"]))
    return data
