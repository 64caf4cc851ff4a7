"""The benchmark's scales: how big one run of the tables is (data, networks, training budget,
protocol), and where a scale's results and cache go by default."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from cpmlang.errors import CpmError, did_you_mean

__all__ = ["SCALES", "Scale", "default_cache", "default_out", "get_scale", "scales_markdown"]


@dataclass(frozen=True)
class Scale:
    """How big one run of the tables is: data, models, training budget and protocol.

    Attributes:
        name: ``smoke``, ``cpu``, ``cpu-2x`` or ``paper``.
        model: the ModelConfig preset of every network.
        train_steps: optimiser steps per network (``None``: the config's own rule).
        train_time: wall-clock cap per network (``DD:HH:MM:SS``, or None).
        cases: test cases per seed, per task.
        samples: K, samples per case.
        seeds: evaluation seeds (each draws its own cases and samples).
        variance: per task, the methods trained again with another training seed on every
            held-out category (CPM and the task's best baseline in the committed run).
        sampler, sampler_steps: the diffusion methods' sampler.
        categories: held-out function categories of tables 2-4, per task.
        generate: candidates per task to simulate into the cache when no ``--data`` is given
            (None: use the ``data`` folder).
        paper_data: the paper's dataset size in candidates per task (documentation).
        cost: what a full run costs, for the README.
    """

    name: str
    model: str
    train_steps: int | None
    train_time: str | None
    cases: dict[str, int]
    samples: int
    seeds: tuple[int, ...]
    sampler: str
    sampler_steps: int | None
    categories: dict[str, tuple[str, ...]]
    generate: dict[str, int] | None = None
    model_overrides: dict[str, Any] = field(default_factory=dict)
    cost: str = ""
    gates: bool = True  # run the world's gates (cpmlang.bench.gates) before any table
    # Test cases taken from this demonstration attribute's values in turn (bench.jobs.draw_cases);
    # None: in the seeded order alone, as the paper drew them.
    balance: str | None = None
    # Methods trained a second time (training seed 1) on every held-out category, per task:
    # the training-variance rows of the report.
    variance: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def config(self):
        """The ModelConfig every network of this scale uses."""
        from cpmlang.models.config import resolve_config

        return resolve_config(self.model, dict(self.model_overrides) or None)

    def with_changes(self, **changes: Any) -> Scale:
        return replace(self, **changes)

    @property
    def sampler_label(self) -> str:
        """The diffusion sampler as reports name it: ``ddpm-fast``, ``ddim-20``."""
        return self.sampler + (f"-{self.sampler_steps}" if self.sampler_steps else "")


_PAPER_CATEGORIES = {"pour": ("bowl", "wine_glass", "mug", "pan"), "safe_place": ("fork", "pen", "scissors")}

# The one table of sizes. Costs are measured on this project's 2-core CPU machine (see the
# bench README section in the report); "model" = one network's training.
SCALES: dict[str, Scale] = {
    "smoke": Scale(
        name="smoke",
        model="tiny",
        train_steps=20,
        train_time=None,
        cases={"pour": 2, "safe_place": 4},
        samples=2,
        seeds=(0,),
        sampler="ddim",
        sampler_steps=4,
        categories={"pour": ("mug",), "safe_place": ("fork",)},
        generate={"pour": 18, "safe_place": 18},
        gates=False,  # a dozen demonstrations cannot carry the gates' means
        cost="about 2 minutes on 2 loaded cores: ~30 s to simulate 36 candidates, 24 tiny trainings "
        "(~1 s each), 30 experiments x 2-4 cases x 2 samples (pour trials ~1 s each dominate)",
    ),
    "cpu": Scale(
        name="cpu",
        model="small",
        # From the validation-loss curves of 1,500-step primitive trainings (results/budget-curve.md:
        # 95% of the improvement by step 531-1031, median 868; the largest, rounded up).
        train_steps=1100,
        # A safety net only: every network must reach its steps (bench.jobs.budget_shortfalls).
        # TAX-Pose's DGCNN takes ~3.8 s a step on one core (70 min for the budget; slower beside a
        # second worker), the longest of any network.
        train_time="00:03:00:00",
        cases={"pour": 30, "safe_place": 30},  # at least 30 a cell and seed (the paper: 100)
        samples=5,
        seeds=(0, 1, 2),
        sampler="ddpm-fast",
        sampler_steps=None,
        categories=_PAPER_CATEGORIES,
        # Kept pour demonstrations are 72% wide anchors (results/gates.md): balanced, the cells
        # weigh narrow and wide openings alike.
        balance="anchor_category",
        # CPM and the best baseline of each task on novel categories in the committed run.
        variance={"pour": ("cpm", "transformer_bc"), "safe_place": ("cpm", "part_aware_pc_ddpm")},
        cost="about 22 hours with `--workers 2`, so it runs across sessions (the cache resumes it on one machine, the "
        "archive on another); each training's and evaluation's time is in the run's log. Measured with two workers: "
        "a CPM of three primitives ~29 min, PC-DDPM and its part-aware variant 8-12 min, Transformer-BC ~6 min, "
        "replay 1 s, TAX-Pose ~70 min (3.8 s a step alone); 89 trainings ~33 hours of one worker, 351 evaluations of "
        "30 cases x K = 5 ~11 hours (pour ~2.5 min each at ~0.7 s a simulated trial, safe_place ~1 min)",
    ),
    "paper": Scale(
        name="paper",
        model="paper",
        train_steps=None,
        train_time=None,
        cases={"pour": 100, "safe_place": 100},
        samples=5,
        seeds=(0, 1, 2),
        sampler="ddpm",
        sampler_steps=None,
        categories=_PAPER_CATEGORIES,
        balance="anchor_category",
        cost="a GPU job, not run here: the paper's data (`cpmlang data generate --task pour --num 8000`, "
        "`--task safe_place --num 9000`), the `paper` config (PCT, 2000 epochs per network: ~5 samples/s "
        "on this CPU), the 200-step DDPM, 100 cases x 5 samples x 3 seeds (1500 trials per experiment)",
    ),
}


# The training-budget study of issue 7 (README, results/bench-cpu-2x): the `cpu` scale with twice
# the optimiser steps, run for CPM and the best baseline of each task only. The time cap is
# loose so that the step count, not the machine's load, sets the budget.
SCALES["cpu-2x"] = SCALES["cpu"].with_changes(
    name="cpu-2x",
    train_steps=1000,
    train_time="00:00:10:00",
    sampler="ddim",  # the study's protocol when it ran (results/bench-cpu-2x)
    sampler_steps=20,
    cases={"pour": 6, "safe_place": 30},
    balance=None,
    variance={},
    cost="the study's selection (`--only` in README): 15 trainings at 1000 steps, about 75 minutes with `--workers 2`",
)


def get_scale(name: str) -> Scale:
    if name not in SCALES:
        raise CpmError(f"unknown scale {name!r}; {did_you_mean(name, SCALES)}")
    return SCALES[name]


def default_out(scale: str) -> Path:
    """``results/bench`` for the committed ``cpu`` run, ``results/bench-<scale>`` otherwise."""
    from cpmlang.paths import results_dir

    return results_dir() / ("bench" if scale == "cpu" else f"bench-{scale}")


def default_cache(scale: str) -> Path:
    from cpmlang.paths import runs_dir

    return runs_dir() / "bench" / scale


def scales_markdown() -> str:
    """The scales' sizes and costs as a markdown table (for the README)."""
    lines = [
        "| scale | model | steps per network | cases per seed (pour / safe_place) | K | seeds | sampler | held-out categories | cost |",
        "|---|---|---:|---|---:|---:|---|---|---|",
    ]
    for s in SCALES.values():
        categories = "; ".join(f"{t}: {', '.join(c)}" for t, c in s.categories.items())
        lines.append(
            f"| `{s.name}` | `{s.model}` | {s.train_steps or 'config'}{' (≤ ' + s.train_time + ')' if s.train_time else ''} | "
            f"{s.cases['pour']} / {s.cases['safe_place']} | {s.samples} | {len(s.seeds)} | {s.sampler_label} | {categories} | {s.cost} |"
        )
    return "\n".join(lines)
