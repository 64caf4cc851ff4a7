"""The sampler study's bookkeeping: intervals, paired differences, the default's rule."""

import numpy as np
import pytest

from cpmlang.bench.sampler import TEST_VARIANTS, VARIANTS, all_variants, bootstrap_interval, choose_default, summarise
from cpmlang.models.sampling import DEFAULT_SAMPLER, get_sampler


def _result(scores):
    return {"cases": [{"scores": list(s), "successes": [v > 50 for v in s]} for s in scores]}


def test_bootstrap_interval_brackets_the_mean_and_shrinks_with_cases():
    rng = np.random.default_rng(0)
    few, many = rng.normal(50, 10, 10), rng.normal(50, 10, 400)
    low, high = bootstrap_interval(few)
    assert low < few.mean() < high
    low_many, high_many = bootstrap_interval(many)
    assert high_many - low_many < high - low


def test_paired_difference_against_the_reference():
    reference = _result([[100] * 5, [0] * 5, [50] * 5])
    better = _result([[100] * 5, [20] * 5, [60] * 5])
    row = summarise(better, reference)
    assert row["all_diff"] == pytest.approx(10.0)
    assert row["all_diff_ci"][0] >= 0 and row["rank0_diff"] == pytest.approx(10.0)
    assert row["max_score_change_vs_reference"] == pytest.approx(20.0)


def test_the_rule_takes_the_best_within_the_time_budget():
    rows = {
        task: {
            "ddpm-200": {"all": 80.0, "time_vs_ddpm200": 1.0},
            "fast": {"all": 70.0, "time_vs_ddpm200": 0.19},
            "faster": {"all": 60.0, "time_vs_ddpm200": 0.1},
            "slow-good": {"all": 79.0, "time_vs_ddpm200": 0.21},
            "selected": {"all": 90.0, "time_vs_ddpm200": 0.15, "oversample": 2},
        }
        for task in ("safe_place", "pour")
    }
    choice = choose_default(rows)
    assert choice["chosen"] == "fast"
    assert [c["variant"] for c in choice["ranking"]] == ["fast", "faster"]


def test_the_shipped_default_is_a_studied_variant():
    default = get_sampler(DEFAULT_SAMPLER)
    studied = [v for v in VARIANTS if v.spec.to_dict() | {"name": default.name} == default.to_dict()]
    assert studied, "the default sampler must be one of the variants chosen from on validation"
    labels = all_variants(DEFAULT_SAMPLER)
    assert all(label.replace("DEFAULT", DEFAULT_SAMPLER) in labels for label in TEST_VARIANTS)
