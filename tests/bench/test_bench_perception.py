"""``cpmlang bench perception --setting category``: the benchmark's novel-category CPMs under
predicted masks, depth noise and dropout."""

from __future__ import annotations

import json

import pytest

from cpmlang.bench.cache import Cache
from cpmlang.bench.experiments import Experiment
from cpmlang.bench.perception import CONDITIONS, run_perception_benchmark
from cpmlang.bench.scales import SCALES
from cpmlang.errors import CpmError

pytestmark = pytest.mark.slow  # trains and evaluates the perception benchmark end to end; `-m "not slow"` skips it

SCALE = SCALES["smoke"]


@pytest.fixture(scope="module")
def segmenters(tmp_path_factory):
    """A tiny untrained segmenter for each held-out group (the benchmark's segmenter cache)."""
    import torch

    from cpmlang.perception.segmenter import PartSegmenter, SegmenterConfig, save_segmenter
    from cpmlang.perception.training import HOLDOUT_GROUPS

    cache = tmp_path_factory.mktemp("segmenters")
    torch.manual_seed(0)
    for group in HOLDOUT_GROUPS:
        config = SegmenterConfig(num_points=128, neighbours=8, edge_widths=(16,), global_width=16, head_widths=(16,))
        save_segmenter(PartSegmenter(config), cache / group, "# test\n")
    return cache


def test_category_setting_reuses_the_benchmarks_models_and_seed0_cases(smoke_data, smoke_run, segmenters, tmp_path):
    cache_dir = smoke_run[0]
    data = run_perception_benchmark(
        str(smoke_data),
        None,
        samples=SCALE.samples,
        setting="category",
        scale="smoke",
        cache_dir=cache_dir,
        primitives="tables",
        segmenter_cache=segmenters,
        out_dir=tmp_path,
    )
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
    assert "held out (" in report  # each category names the segmenter that never saw it
    assert json.loads((tmp_path / "perception-category.json").read_text())["setting"] == "category"


def test_category_setting_without_a_benchmark_run_names_the_command(smoke_data, segmenters, tmp_path):
    with pytest.raises(CpmError, match="bench tables --scale smoke"):
        run_perception_benchmark(
            str(smoke_data),
            None,
            setting="category",
            scale="smoke",
            cache_dir=tmp_path / "empty",
            primitives="tables",
            segmenter_cache=segmenters,
            out_dir=tmp_path,
        )


def test_category_setting_without_held_out_segmenters_is_a_clear_error(smoke_data, tmp_path):
    with pytest.raises(CpmError, match="run `cpmlang bench segmenter` first"):
        run_perception_benchmark(
            str(smoke_data),
            {"pour": 1, "safe_place": 1},
            setting="category",
            primitives="shipped",
            segmenter_cache=tmp_path / "none",
            out_dir=tmp_path,
        )


def test_instance_setting_runs_the_shipped_models_on_the_sampler_benchmarks_cases(smoke_data, tmp_path):
    from cpmlang.bench.sampler import cases

    data = run_perception_benchmark(str(smoke_data), {"pour": 1, "safe_place": 2}, samples=2, out_dir=tmp_path)
    rows = data["rows"]
    assert {(r["task"], r["condition"]) for r in rows} == {(t, c[0]) for t in ("pour", "safe_place") for c in CONDITIONS}
    for row in rows:
        assert (
            row["cases"] == len(row["case_scores"]) == len(cases(str(smoke_data), row["task"], "test", row["cases"], "instance"))
        )
        assert row["score"] == pytest.approx(sum(row["case_scores"]) / len(row["case_scores"]))
    assert set(data["gaps"]) == {f"{t}: {c[0]}" for t in ("pour", "safe_place") for c in CONDITIONS if c[3]}
    report = (tmp_path / "perception.md").read_text()
    assert "predicted - true" in report and "shipped segmenter" in report


def test_one_task_only_runs_that_task_and_leaves_the_full_report_alone(smoke_data, tmp_path):
    data = run_perception_benchmark(
        str(smoke_data), {"pour": 1, "safe_place": 1}, samples=2, out_dir=tmp_path, tasks=("safe_place",)
    )
    assert {r["task"] for r in data["rows"]} == {"safe_place"}
    assert (tmp_path / "perception-safe_place.md").exists() and not (tmp_path / "perception.md").exists()
    assert "--tasks safe_place" in (tmp_path / "perception-safe_place.md").read_text()


def test_a_handle_rule_ablation_is_named_apart_and_passed_to_the_segmenter(smoke_data, tmp_path, monkeypatch):
    import cpmlang.perception.raw_scene as raw_scene

    seen = []
    relabel = raw_scene.relabel_scene

    def recording(scene, segmenter, **rules):
        seen.append(rules)
        return relabel(scene, segmenter, **rules)

    monkeypatch.setattr(raw_scene, "relabel_scene", recording)
    run_perception_benchmark(
        str(smoke_data), {"pour": 1, "safe_place": 1}, samples=1, out_dir=tmp_path, tasks=("safe_place",), handle_rule=None
    )
    assert seen and all(rules == {"handle_rule": None} for rules in seen)
    report = (tmp_path / "perception-safe_place-handle-network.md").read_text()
    assert "--handle-rule network" in report and "take the handle of the network" in report
    assert not (tmp_path / "perception-safe_place.md").exists()
