"""``cpmlang bench obstacles`` on one scene: the protocol end to end, its report and its cache."""

import json

import pytest

from cpmlang.bench import obstacles
from cpmlang.bench.cache import code_commit


@pytest.mark.slow  # real sampling and scoring of 1 + 4 validation runs and 2 test runs (~20 s)
def test_obstacle_benchmark_reports_all_samples_rank0_and_paired_differences(tmp_path):
    cache = tmp_path / "cache"
    data = obstacles.run_obstacle_benchmark(
        ("safe_place",), cases=1, validation_cases=1, samples=2, out_dir=tmp_path, cache=cache
    )
    summary = data["tasks"]["safe_place"]["summary"]
    for key in ("plain_rank0_contact", "past_rank0_success", "contact_difference", "rank0_success_difference"):
        assert key in summary
    assert summary["contact_difference_verdict"] in ("ahead", "tie", "behind")
    report = (tmp_path / "obstacles-safe_place.md").read_text()
    assert "The rank-0 sample" in report and "paired per scene" in report
    rows = sorted(cache.glob("safe_place-test-*.json"))
    assert len(rows) == 2 and all(json.loads(r.read_text())["commit"] == code_commit() for r in rows)
    # a row written by other code is recomputed, never reused
    stale = json.loads(rows[0].read_text()) | {"commit": "other", "scores": [-1.0, -1.0]}
    rows[0].write_text(json.dumps(stale))
    again = obstacles.run_obstacle_benchmark(
        ("safe_place",), cases=1, validation_cases=1, samples=2, out_dir=tmp_path, cache=cache
    )
    assert (
        -1.0
        not in again["tasks"]["safe_place"]["per_scene"][0]["plain"]["scores"]
        + again["tasks"]["safe_place"]["per_scene"][0]["past"]["scores"]
    )
