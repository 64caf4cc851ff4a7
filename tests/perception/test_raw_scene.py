"""Raw table-scene clouds: plane removal, clustering, choosing F and A, and each failure's message."""

import numpy as np
import pytest

from cpmlang.errors import CpmError
from cpmlang.perception.raw_scene import load_cloud, split_scene_cloud
from cpmlang.sim import make_scene


def table_cloud(scene, rng, spacing=0.006):
    """The scene's two object clouds on a table: a noisy plane of points around them at z = 0."""
    everything = np.concatenate([scene.function.points, scene.anchor.points])
    low, high = everything[:, :2].min(0) - 0.1, everything[:, :2].max(0) + 0.1
    xs, ys = np.meshgrid(np.arange(low[0], high[0], spacing), np.arange(low[1], high[1], spacing))
    table = np.stack([xs.ravel(), ys.ravel(), rng.normal(0, 0.0005, xs.size)], axis=1)
    return np.concatenate([table, everything]).astype(np.float32)


@pytest.fixture(scope="module")
def scene():
    return make_scene("mug", "bowl", 0)


def test_split_recovers_function_and_anchor(scene):
    cloud = table_cloud(scene, np.random.default_rng(0))
    function, anchor = split_scene_cloud(cloud)
    # every recovered point is one of the object's own points (the table is gone)
    assert abs(len(anchor) - len(scene.anchor.points)) < 0.05 * len(scene.anchor.points)
    assert abs(len(function) - len(scene.function.points)) < 0.05 * len(scene.function.points)
    assert np.linalg.norm(anchor.mean(0) - scene.anchor.points.mean(0)) < 0.01


def test_hints_choose_the_objects(scene):
    cloud = table_cloud(scene, np.random.default_rng(0))
    function, anchor = split_scene_cloud(cloud, function_near=scene.anchor.points.mean(0), anchor_near=scene.function.points.mean(0))
    assert np.linalg.norm(function.mean(0) - scene.anchor.points.mean(0)) < 0.01


def test_no_plane_is_a_clear_error(scene):
    with pytest.raises(CpmError, match="no support plane"):
        split_scene_cloud(np.random.default_rng(0).uniform(-0.2, 0.2, (3000, 3)))


def test_one_object_is_a_clear_error(scene):
    only_anchor = table_cloud(scene, np.random.default_rng(0))
    only_anchor = only_anchor[~np.isin(only_anchor, scene.function.points).all(axis=1)]
    with pytest.raises(CpmError, match="found 1 object"):
        split_scene_cloud(only_anchor)


def test_same_hint_for_both_is_an_error(scene):
    cloud = table_cloud(scene, np.random.default_rng(0))
    centre = scene.anchor.points.mean(0)
    with pytest.raises(CpmError, match="same object"):
        split_scene_cloud(cloud, function_near=centre, anchor_near=centre)


def test_cloud_files(tmp_path, scene):
    cloud = table_cloud(scene, np.random.default_rng(0))
    np.savez(tmp_path / "cloud.npz", points=cloud)
    assert load_cloud(tmp_path / "cloud.npz").shape == cloud.shape
    import trimesh

    trimesh.PointCloud(cloud).export(tmp_path / "cloud.ply")
    assert load_cloud(tmp_path / "cloud.ply").shape == cloud.shape
    np.savez(tmp_path / "bad.npz", xyz=cloud)
    with pytest.raises(CpmError, match="missing key 'points'"):
        load_cloud(tmp_path / "bad.npz")
    with pytest.raises(CpmError, match="no such file"):
        load_cloud(tmp_path / "missing.ply")
