"""Demonstration datasets: tiny end-to-end generation, resume, frame conventions, splits."""

import shutil

import numpy as np
import pytest

from cpmlang.compose.frames import part_to_world
from cpmlang.data.examples import build_examples, skill_graphs
from cpmlang.data.generate import dataset_statistics, generate_dataset, load_demonstrations
from cpmlang.data.splits import make_splits
from cpmlang.paths import skills_dir

SHARD = 2


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    """Two shards of safe_place and one of pour (6 candidates), generated once for the module."""
    root = tmp_path_factory.mktemp("data")
    generate_dataset("safe_place", 2 * SHARD, root, workers=1, shard_size=SHARD, progress=False)
    generate_dataset("pour", SHARD, root, workers=1, shard_size=SHARD, progress=False)
    return root


def _same_shards(a, b):
    files_a = sorted(p.relative_to(a) for p in a.rglob("shard-*.npz"))
    files_b = sorted(p.relative_to(b) for p in b.rglob("shard-*.npz"))
    assert files_a == files_b and files_a
    for name in files_a:
        x, y = np.load(a / name), np.load(b / name)
        assert sorted(x.files) == sorted(y.files)
        for key in x.files:
            np.testing.assert_array_equal(x[key], y[key], err_msg=f"{name}:{key}")


def test_statistics_count_every_candidate(tiny_dataset):
    stats = dataset_statistics(tiny_dataset)
    assert stats["safe_place"]["simulated"] == 2 * SHARD
    assert stats["pour"]["simulated"] == SHARD
    demos = load_demonstrations(tiny_dataset)
    assert len(demos) == stats["safe_place"]["kept"] + stats["pour"]["kept"]


def test_killed_run_resumes_to_the_same_dataset(tiny_dataset, tmp_path):
    """A run that lost its second shard (killed mid-way) and was resumed equals the full run."""
    resumed = tmp_path / "resumed"
    shutil.copytree(tiny_dataset / "safe_place", resumed / "safe_place")
    (resumed / "safe_place" / "shard-00001.npz").unlink()
    summary = generate_dataset("safe_place", 2 * SHARD, resumed, workers=1, shard_size=SHARD, progress=False)
    assert summary["new_shards"] == 1
    full = tmp_path / "full"
    shutil.copytree(tiny_dataset / "safe_place", full / "safe_place")
    _same_shards(full, resumed)


def test_stored_poses_reproduce_the_demonstration(tiny_dataset):
    """Applying a kept demonstration's end pose to F's stored cloud puts its head inside A."""
    from cpmlang.tasks import score_trajectory

    demos = [d for d in load_demonstrations(tiny_dataset) if d.task == "safe_place"]
    assert demos, "no safe_place demonstration kept"
    for demo in demos:
        assert score_trajectory(demo.to_scene(), "safe_place", demo.poses).success


def test_part_frame_poses_map_back_to_world(tiny_dataset):
    demos = load_demonstrations(tiny_dataset)
    out = tiny_dataset / "built"
    counts = build_examples(demos, skill_graphs(skills_dir()), out)
    assert counts, "no examples built"
    import torch

    by_id = {d.demo_id: d for d in demos}
    for relation in counts:
        data = np.load(out / "examples" / f"{relation}.npz")
        for i, demo_id in enumerate(data["demo_ids"]):
            demo = by_id[str(demo_id)]
            anchor = demo.part_points("A", str(data["anchor_part"][i])).astype(np.float64).mean(0)
            function = demo.part_points("F", str(data["function_part"][i])).astype(np.float64).mean(0)
            world = part_to_world(torch.from_numpy(data["poses"][i]), torch.from_numpy(anchor), torch.from_numpy(function))
            np.testing.assert_allclose(world.numpy(), demo.poses, atol=1e-9)
            assert np.abs(data["function_points"][i].mean(0)).max() < 0.03  # centred on the part frame


def test_splits_hold_out_instances_and_categories(tiny_dataset):
    demos = load_demonstrations(tiny_dataset)
    splits = make_splits(demos)
    instance = splits["instance"]
    assert sorted(instance["train"] + instance["val"] + instance["test"]) == sorted(d.demo_id for d in demos)
    for category in {d.function_category for d in demos}:
        split = splits[f"category-{category}"]
        held = {d.demo_id for d in demos if d.function_category == category}
        assert set(split["test"]) == held
        assert not held & set(split["train"] + split["val"])


def test_a_process_pool_writes_the_same_shards(tiny_dataset, tmp_path):
    """The local backend's forked pool (``--workers 2``) writes what the in-process run wrote."""
    pooled = tmp_path / "pooled"
    summary = generate_dataset("safe_place", 2 * SHARD, pooled, workers=2, shard_size=SHARD, progress=False, backend="local")
    assert summary["new_shards"] == 2
    full = tmp_path / "full"
    shutil.copytree(tiny_dataset / "safe_place", full / "safe_place")
    _same_shards(full, pooled)
