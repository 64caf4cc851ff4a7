"""``cpmlang bench perception --setting category``: the benchmark's novel-category CPMs under
predicted masks, depth noise and dropout."""

from __future__ import annotations

import json

import pytest

from cpmlang.bench.experiments import SCALES, Cache, Experiment
from cpmlang.bench.perception import CONDITIONS, run_perception_benchmark
from cpmlang.errors import CpmError

SCALE = SCALES["smoke"]


def test_category_setting_reuses_the_benchmarks_models_and_seed0_cases(smoke_data, smoke_run, tmp_path):
    cache_dir = smoke_run[0]
    data = run_perception_benchmark(str(smoke_data), None, samples=SCALE.samples, setting="category", scale="smoke", cache_dir=cache_dir, out_dir=tmp_path)
    rows = data["rows"]
    splits = {(task, f"category:{c}") for task, categories in SCALE.categories.items() for c in categories}
    assert {(r["task"], r["split"]) for r in rows} == splits
    assert len(rows) == len(splits) * len(CONDITIONS)
    cache = Cache(cache_dir, SCALE, smoke_data)
    for task, split in splits:
        true_masks = next(r for r in rows if (r["task"], r["split"], r["condition"]) == (task, split, "true masks"))
        evaluation = cache.evaluated(Experiment(task, split, "cpm"), SCALE.seeds[0])
        # Same models, cases and sample seeds as the benchmark's seed 0, on scenes re-rendered
        # from their seeds: the true-mask row re-measures that cell.
        assert true_masks["cases"] == evaluation["cases"]
        assert true_masks["score"] == pytest.approx(evaluation["score"], abs=1e-6)
        for row in rows:
            assert 0 <= row["score"] <= 100 and 0 <= row["success_rate"] <= 1
    report = (tmp_path / "perception-category.md").read_text()
    assert "held-out category" in report and "Averages over the held-out categories" in report
    assert json.loads((tmp_path / "perception-category.json").read_text())["setting"] == "category"


def test_category_setting_without_a_benchmark_run_names_the_command(smoke_data, tmp_path):
    with pytest.raises(CpmError, match="bench tables --scale smoke"):
        run_perception_benchmark(str(smoke_data), None, setting="category", scale="smoke", cache_dir=tmp_path / "empty", out_dir=tmp_path)
