"""The sampler study's bookkeeping: intervals, paired differences, the default's rule."""

import numpy as np
import pytest

from cpmlang.bench.intervals import bootstrap_interval
from cpmlang.bench.sampler import TEST_VARIANTS, VARIANTS, all_variants, choose_default, summarise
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


def test_timing_rows_give_ratios_to_ddpm200_and_the_naive_speed_up():
    from cpmlang.bench.sampler_timing import timing_markdown, timing_rows

    timing = {
        "pour": {
            "ref": {"label": "ddpm-200", "median": 1.0},
            "naive": {"label": "ddpm-200 naive", "median": 9.0},
            "fast": {"label": "default", "median": 0.18},
        },
        "load_average": {"before": [2.0, 2.0, 2.0], "after": [3.0, 2.5, 2.0]},
    }
    rows = timing_rows(timing, "ref", "naive")
    assert list(rows) == ["pour"]
    by_label = {row["label"]: row for row in rows["pour"]}
    assert [row["label"] for row in rows["pour"]] == ["default", "ddpm-200", "ddpm-200 naive"]
    assert by_label["ddpm-200"]["naive_over_this"] == pytest.approx(9.0)
    assert by_label["default"]["vs_ddpm200"] == pytest.approx(0.18)
    text = timing_markdown(rows, timing, 10, 5)
    assert "| default | 0.180 | 0.180 | yes | 50.0x |" in text and "| ddpm-200 naive | 9.000 | 9.000 | no | 1.0x |" in text
    assert "before the pass: 2.00, 2.00, 2.00" in text


def test_the_rule_is_applied_again_with_new_times(tmp_path):
    """A faster timing pass can let a slower, better variant into the budget: the timing report
    says so from the validation report's scores, without re-scoring a case."""
    import json

    from cpmlang.bench.sampler import _rechoose
    from cpmlang.bench.sampler_timing import timing_key

    known = all_variants()
    labels = ["ddpm-200", "ddpm-30-clip3-s1.5", "ddpm-36-clip3-s1.5"]
    rows = {
        task: {
            "ddpm-200": {"all": 80.0, "time_vs_ddpm200": 1.0},
            "ddpm-30-clip3-s1.5": {"all": 81.0, "time_vs_ddpm200": 0.18},
            "ddpm-36-clip3-s1.5": {"all": 83.0, "time_vs_ddpm200": 0.21},
        }
        for task in ("safe_place", "pour")
    }
    (tmp_path / "sampler-val.json").write_text(json.dumps({"rows": rows, "choice": {"chosen": "ddpm-30-clip3-s1.5"}}))
    medians = {"ddpm-200": 1.0, "ddpm-30-clip3-s1.5": 0.16, "ddpm-36-clip3-s1.5": 0.19}
    timing = {
        task: {timing_key(known[label]): {"label": label, "median": medians[label]} for label in labels}
        for task in ("safe_place", "pour")
    }
    rechosen = _rechoose(timing, known, tmp_path)
    assert rechosen["was"] == "ddpm-30-clip3-s1.5" and rechosen["chosen"] == "ddpm-36-clip3-s1.5"
    assert _rechoose(timing, known, tmp_path / "missing") is None
