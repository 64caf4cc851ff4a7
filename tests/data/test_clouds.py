"""The segmenter's cloud dataset: deterministic plans, resumable shards, instance-split parts."""

import numpy as np
import pytest

from cpmlang.data.clouds import SEED_OFFSET, generate_clouds, load_clouds, plan_view
from cpmlang.data.splits import instance_part
from cpmlang.errors import CpmError
from cpmlang.objects.catalog import CATEGORIES, PART_NAMES
from cpmlang.tasks import get_task


def test_plans_are_deterministic_and_cover_both_tasks():
    plans = [plan_view(i) for i in range(200)]
    assert plans == [plan_view(i) for i in range(200)]
    assert {p.task for p in plans} == {"pour", "safe_place"}
    for plan in plans:
        assert plan.function_category in get_task(plan.task).function_categories
        assert plan.anchor_category in get_task(plan.task).anchor_categories
        assert plan.scene_seed >= SEED_OFFSET and plan.num_cameras in (1, 2, 3)
        assert 0 <= plan.noise <= 0.004 and 0 <= plan.dropout <= 0.3
    assert plan_view(0, base_seed=1) != plan_view(0)


def test_instance_part_is_the_instance_split():
    parts = [instance_part("mug", seed) for seed in range(2000)]
    assert parts == [instance_part("mug", seed) for seed in range(2000)]
    assert 0.15 < parts.count("test") / len(parts) < 0.25 and "val" in parts


@pytest.fixture(scope="module")
def clouds_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("clouds")
    generate_clouds(6, out, shard_size=3, progress=False)
    return out


def test_clouds_round_trip_with_catalogue_masks(clouds_dir):
    clouds = load_clouds(clouds_dir)
    assert len(clouds) == 12  # two objects a scene
    assert clouds.masks.shape == (len(clouds.points), len(PART_NAMES))
    for c in range(len(clouds)):
        points, masks = clouds.cloud(c)
        category = str(clouds.categories[c])
        assert len(points) > 0 and np.isfinite(points).all()
        defined = [PART_NAMES.index(p) for p in CATEGORIES[category].parts]
        assert not masks[:, [j for j in range(len(PART_NAMES)) if j not in defined]].any()
        assert clouds.parts[c] == instance_part(category, int(clouds.seeds[c]))
    subset = clouds.select(clouds.roles == "function")
    assert len(subset) == 6 and set(subset.roles) == {"function"}
    np.testing.assert_array_equal(subset.cloud(0)[0], clouds.cloud(0)[0])


def test_a_killed_run_resumes_to_the_same_files(clouds_dir):
    first = (clouds_dir / "clouds" / "shard-00001.npz").read_bytes()
    (clouds_dir / "clouds" / "shard-00001.npz").unlink()
    summary = generate_clouds(6, clouds_dir, shard_size=3, progress=False)
    assert summary["new_shards"] == 1
    again = load_clouds(clouds_dir)
    assert len(again) == 12
    assert (clouds_dir / "clouds" / "shard-00001.npz").read_bytes() == first
    with pytest.raises(CpmError, match="shard_size"):
        generate_clouds(6, clouds_dir, shard_size=4, progress=False)


def test_no_clouds_is_a_clear_error(tmp_path):
    with pytest.raises(CpmError, match="cpmlang data clouds"):
        load_clouds(tmp_path)


def test_clouds_beside_demonstrations_are_not_taken_for_a_task(clouds_dir):
    from cpmlang.data.generate import dataset_statistics, load_demonstrations

    with pytest.raises(CpmError, match="no demonstrations found"):
        load_demonstrations(clouds_dir)
    with pytest.raises(CpmError, match="no dataset here"):
        dataset_statistics(clouds_dir)


def test_function_categories_replace_the_tasks_and_are_kept_in_the_manifest(tmp_path):
    plans = [plan_view(i, function_categories=("spatula", "ladle")) for i in range(40)]
    assert {p.function_category for p in plans} == {"spatula", "ladle"}
    assert all(p.anchor_category in get_task(p.task).anchor_categories for p in plans)
    generate_clouds(2, tmp_path, shard_size=2, progress=False, function_categories=("spatula",))
    clouds = load_clouds(tmp_path)
    assert set(clouds.categories[clouds.roles == "function"]) == {"spatula"}
    with pytest.raises(CpmError, match="function_categories"):
        generate_clouds(2, tmp_path, shard_size=2, progress=False)
    with pytest.raises(CpmError, match="unknown object category 'spatulaa'"):
        generate_clouds(2, tmp_path / "other", shard_size=2, progress=False, function_categories=("spatulaa",))
