"""What the benchmark runs: experiments, and the paper's tables as lists of them.

An **experiment** is one method on one task under one split (``pour/category:mug/cpm``).
Layout of the tables (paper, section 5 and appendix "Additional Results"):

* ``table1``: novel instances (``instance`` split), pour and safe_place, every baseline and CPM;
* ``table2``: novel categories, one split per held-out function category;
* ``table3``: the ablations on the category splits, averaged over the held-out categories;
* ``table4``: each single primitive against the composition, averaged likewise;
* ``table1_success``, ``table2_success``: the same experiments, success rates.

Experiments shared by several tables (CPM on ``category:mug`` is in tables 2, 3 and 4) run once.
The rest of the harness: :mod:`~cpmlang.bench.scales` (sizes), :mod:`~cpmlang.bench.cache`
(keys), :mod:`~cpmlang.bench.jobs` and :mod:`~cpmlang.bench.pool` (running),
:mod:`~cpmlang.bench.aggregate`, :mod:`~cpmlang.bench.render` and :mod:`~cpmlang.bench.tables`
(the run). The names that lived here before the split are still importable from here.
"""

from __future__ import annotations

import fnmatch
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from cpmlang.errors import CpmError

if TYPE_CHECKING:
    from cpmlang.bench.scales import Scale

__all__ = [
    "ABLATIONS",
    "BASELINES",
    "TABLES",
    "PAPER_TASKS",
    "Experiment",
    "Table",
    "all_experiments",
    "select_experiments",
    "table_experiments",
    "table_splits",
    "variance_experiments",
]


@dataclass(frozen=True, order=True)
class Experiment:
    """One method on one task under one split; ``train_seed`` > 0 trains it again with another
    seed (the config's seed plus ``train_seed``), for the training-variance rows."""

    task: str
    split: str
    method: str
    train_seed: int = 0

    @property
    def name(self) -> str:
        return f"{self.task}/{self.split}/{self.method}" + (f"+train{self.train_seed}" if self.train_seed else "")

    @property
    def slug(self) -> str:
        """A file-name form of the name."""
        return self.name.replace("/", "__").replace(":", "-")

    @property
    def category(self) -> str | None:
        return self.split.split(":", 1)[1] if self.split.startswith("category:") else None

    @property
    def training_method(self) -> str:
        from cpmlang.baselines import method_class

        return method_class(self.method).trains_as or self.method

    @property
    def training(self) -> Experiment:
        """The experiment whose training this one uses (itself, or ``cpm``'s for a primitive)."""
        return Experiment(self.task, self.split, self.training_method, self.train_seed)


# The paper's tasks, the columns of its tables 1 to 4; the harness reproduces those tables only (a
# task added to cpmlang.tasks is run by `cpmlang run`, `eval`, `data` and the other benchmarks).
PAPER_TASKS = ("pour", "safe_place")
# ``replay`` is not in the paper: a no-learning reference row that shows what the scorer forgives.
BASELINES = ("replay", "transformer_bc", "taxpose", "pc_ddpm", "part_aware_pc_ddpm", "cpm")
# ``cpm_object_frames`` is not in the paper: it separates the 6D row's two changes;
# ``cpm_direct_sum`` measures this project's pull-back against the paper's literal sum.
ABLATIONS = ("cpm_6d", "cpm_object_frames", "cpm_train_composed", "cpm_direct_sum", "cpm")


def _primitives(task: str) -> tuple[str, ...]:
    from cpmlang.tasks import load_task_skill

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
        Table(
            "table2", "Table 2: novel categories, by held-out function category (task score)", "category", lambda task: BASELINES
        ),
        Table(
            "table3",
            "Table 3: ablations, novel categories, averaged over held-out categories (task score)",
            "category",
            lambda task: ABLATIONS,
            average=True,
        ),
        Table(
            "table4",
            "Table 4: single primitives vs composition, novel categories, averaged (task score)",
            "category",
            _primitives,
            average=True,
        ),
        Table(
            "table1_success",
            "Table 1 (appendix): novel instances (success rate, %)",
            "instance",
            lambda task: BASELINES,
            "success_rate",
        ),
        Table(
            "table2_success",
            "Table 2 (appendix): novel categories (success rate, %)",
            "category",
            lambda task: BASELINES,
            "success_rate",
        ),
    ]
}


def table_splits(table: Table, categories: tuple[str, ...]) -> list[str]:
    """The splits of a table's cells: ``instance``, or one per held-out category."""
    return ["instance"] if table.setting == "instance" else [f"category:{c}" for c in categories]


def _splits(table: Table, scale: Scale, task: str) -> list[str]:
    return table_splits(table, scale.categories[task])


def table_experiments(table: Table, scale: Scale) -> list[Experiment]:
    return [
        Experiment(task, split, method)
        for task in PAPER_TASKS
        for split in _splits(table, scale, task)
        for method in table.methods(task)
    ]


def variance_experiments(scale: Scale) -> list[Experiment]:
    """The second trainings of the scale's training-variance rows (:attr:`Scale.variance`):
    each named method on every held-out category of its task, with training seed 1."""
    return [
        Experiment(task, f"category:{category}", method, train_seed=1)
        for task, methods in scale.variance.items()
        for category in scale.categories[task]
        for method in methods
    ]


def all_experiments(scale: Scale) -> list[Experiment]:
    """Every experiment of every table, and the training-variance rows, once, in a stable order."""
    return sorted({e for table in TABLES.values() for e in table_experiments(table, scale)} | set(variance_experiments(scale)))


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
            raise CpmError(
                f"--only {pattern!r} matches no experiment; tables: {', '.join(TABLES)}; experiments look like {experiments[0].name}"
            )
        chosen.update(matched)
    return sorted(chosen)


# Names this module held before the harness was split by job, and where they live now.
_MOVED = {
    **dict.fromkeys(("SCALES", "Scale", "get_scale"), "scales"),
    **dict.fromkeys(
        (
            "EVALUATION_VERSION",
            "HARNESS_VERSION",
            "Cache",
            "data_fingerprint",
            "file_digest",
            "split_digest",
            "skill_digest",
            "_read_entry",
        ),
        "cache",
    ),
    **dict.fromkeys(("draw_cases", "eval_job", "train_job"), "jobs"),
    "run_jobs": "pool",
}


def __getattr__(name: str):
    if name in _MOVED:
        return getattr(importlib.import_module(f"cpmlang.bench.{_MOVED[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
