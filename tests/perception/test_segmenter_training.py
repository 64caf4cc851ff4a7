"""Training the segmenter on the cloud dataset, its card and metrics, and the held-out-group benchmark."""

import json

import pytest

from cpmlang.bench.segmenter import load_group_segmenter, run_segmenter_benchmark
from cpmlang.data.clouds import generate_clouds, load_clouds
from cpmlang.errors import CpmError
from cpmlang.objects.catalog import CATEGORIES
from cpmlang.perception.segmenter import SegmenterConfig, load_segmenter
from cpmlang.perception.training import HOLDOUT_GROUPS, evaluate_segmenter, holdout_group, train_segmenter

TINY = SegmenterConfig(num_points=128, neighbours=8, edge_widths=(16, 16), global_width=32, head_widths=(32,))


@pytest.fixture
def data_dir(cloud_data_dir):
    return cloud_data_dir


def test_training_holds_out_categories_and_writes_card_and_metrics(data_dir, tmp_path):
    clouds = load_clouds(data_dir)
    holdout = (str(clouds.categories[0]),)
    result = train_segmenter(str(data_dir), tmp_path / "seg", holdout, max_steps=3, batch_size=4, config=TINY, progress=False)
    assert result["steps"] == 3 and not result["clock_cap_bound"]
    expected_train = int(((clouds.parts != "test") & (clouds.categories != holdout[0])).sum())
    assert result["train_clouds"] == expected_train
    assert set(result["held_out_categories"]) == set(holdout)
    assert holdout[0] not in result["novel_instances"]
    for table in (result["novel_instances"], result["held_out_categories"]):
        for category, parts in table.items():
            assert set(parts) <= set(CATEGORIES[category].parts)
            for entry in parts.values():
                assert entry["iou"] is None or 0 <= entry["iou"] <= 1
                assert 0 <= entry["missed"] <= entry["clouds"]
    metrics = json.loads((tmp_path / "seg" / "metrics.json").read_text())
    assert metrics["mean_iou_holdout"] == result["mean_iou_holdout"]
    card = (tmp_path / "seg" / "README.md").read_text()
    assert f"categories held out: {holdout[0]}" in card and "centroid error" in card
    model = load_segmenter(tmp_path / "seg")
    assert (
        evaluate_segmenter(model, load_clouds(data_dir).select(clouds.categories == holdout[0]), holdout)
        == result["held_out_categories"]
    )


def test_unknown_holdout_is_a_clear_error(data_dir, tmp_path):
    with pytest.raises(CpmError, match="unknown category 'fork-ish'"):
        train_segmenter(str(data_dir), tmp_path, ("fork-ish",), max_steps=1, config=TINY, progress=False)


def test_every_novel_function_category_has_a_group_and_groups_keep_a_handle():
    from cpmlang.bench.experiments import get_scale

    for categories in get_scale("cpu").categories.values():
        for category in categories:
            assert category in HOLDOUT_GROUPS[holdout_group(category)]
    handled = [c for c, info in CATEGORIES.items() if "handle" in info.parts]
    for group in HOLDOUT_GROUPS.values():
        assert set(handled) - set(group), "every segmenter must still see a handle"
    with pytest.raises(CpmError, match="no segmenter holds out 'cup'"):
        holdout_group("cup")


def test_segmenter_benchmark_trains_each_group_once_and_reports(data_dir, tmp_path):
    shipped = tmp_path / "shipped"
    train_segmenter(str(data_dir), shipped, (), max_steps=2, batch_size=4, config=TINY, progress=False)
    cache = tmp_path / "cache"
    data = run_segmenter_benchmark(str(data_dir), cache, max_steps=2, shipped=shipped, out_dir=tmp_path / "out", config=TINY)
    assert set(data["groups"]) == set(HOLDOUT_GROUPS)
    for category, group in data["group_of"].items():
        assert category in HOLDOUT_GROUPS[group]
    stamps = {g: (cache / g / "metrics.json").stat().st_mtime_ns for g in HOLDOUT_GROUPS}
    run_segmenter_benchmark(str(data_dir), cache, max_steps=2, shipped=shipped, out_dir=tmp_path / "out", config=TINY)
    assert stamps == {g: (cache / g / "metrics.json").stat().st_mtime_ns for g in HOLDOUT_GROUPS}  # cached, not retrained
    report = (tmp_path / "out" / "segmenter.md").read_text()
    assert "held-out categories" in report and "Protocol" in report
    load_group_segmenter("fork", cache)
    extra = tmp_path / "wide"
    generate_clouds(4, extra, shard_size=4, progress=False, function_categories=("spatula", "ladle"))
    run_segmenter_benchmark(
        str(data_dir), cache, max_steps=2, shipped=shipped, out_dir=tmp_path / "out", config=TINY, extra_clouds=str(extra)
    )
    for group in HOLDOUT_GROUPS:  # other training data: each group retrained, and says so
        metrics = json.loads((cache / group / "metrics.json").read_text())
        assert metrics["extra_clouds"] == str(extra) and metrics["extra_categories"]
        assert (cache / group / "metrics.json").stat().st_mtime_ns != stamps[group]
    assert f"trained on the clouds of `{extra}`" in (tmp_path / "out" / "segmenter.md").read_text()


def test_recipes_are_compared_on_validation_clouds(data_dir, tmp_path):
    from cpmlang.bench.segmenter import compare_on_validation

    for name, balance in (("a", True), ("b", False)):
        train_segmenter(
            str(data_dir), tmp_path / name, (), max_steps=2, batch_size=4, config=TINY, progress=False, balance=balance
        )
    val = tmp_path / "val"
    generate_clouds(2, val, shard_size=2, base_seed=1, progress=False)
    data = compare_on_validation([tmp_path / "a", tmp_path / "b"], str(val), out_dir=tmp_path / "out")
    assert data["clouds"] == 4
    from cpmlang.bench.segmenter import POST_PROCESSING

    assert [row["recipe"]["balance"] for row in data["segmenters"].values()] == [True] * len(POST_PROCESSING) + [False] * len(
        POST_PROCESSING
    )
    assert [row["rules"] for row in data["segmenters"].values()][: len(POST_PROCESSING)] == list(POST_PROCESSING.values())
    assert "no test cloud is used" in (tmp_path / "out" / "segmenter-val.md").read_text()


def test_the_shipped_held_out_segmenters_are_not_retrained_by_accident(tmp_path):
    from cpmlang.bench.segmenter import DEFAULT_CACHE, ensure_group_segmenter

    before = (DEFAULT_CACHE / "fork-mug" / "model.safetensors").read_bytes()
    with pytest.raises(CpmError, match="pass --force to retrain the shipped weights"):
        ensure_group_segmenter("fork-mug", str(tmp_path), DEFAULT_CACHE, max_steps=3)
    assert (DEFAULT_CACHE / "fork-mug" / "model.safetensors").read_bytes() == before


def test_a_held_out_segmenter_short_of_its_budget_is_retrained(data_dir, tmp_path, monkeypatch):
    import cpmlang.bench.segmenter as bench_segmenter
    from cpmlang.bench.segmenter import ensure_group_segmenter, group_segmenter_folder

    shipped = tmp_path / "shipped"
    folder = group_segmenter_folder("fork-mug", shipped)
    folder.mkdir(parents=True)
    # As the clock cap leaves it: the budget recorded, fewer steps reached.
    (folder / "metrics.json").write_text(json.dumps({"steps": 1, "max_steps": 2, "clock_cap_bound": True, "extra_clouds": None}))
    monkeypatch.setattr(bench_segmenter, "DEFAULT_CACHE", shipped)
    with pytest.raises(CpmError, match="stopped by the clock cap at 1 of its 2 steps"):
        ensure_group_segmenter("fork-mug", str(data_dir), shipped, max_steps=2, config=TINY)
    result = ensure_group_segmenter("fork-mug", str(data_dir), shipped, max_steps=2, config=TINY, force=True)
    assert result["steps"] == 2 and json.loads((folder / "metrics.json").read_text())["steps"] == 2
    # Now it is this budget's segmenter: read back, not trained again.
    (folder / "model.safetensors").unlink()
    assert ensure_group_segmenter("fork-mug", str(data_dir), shipped, max_steps=2, config=TINY)["steps"] == 2
