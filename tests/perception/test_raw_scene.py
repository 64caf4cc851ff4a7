"""Raw table-scene clouds: plane removal, clustering, choosing F and A, and each failure's message."""

import numpy as np
import pytest

from cpmlang.errors import CpmError
from cpmlang.perception.raw_scene import (
    clean_cloud,
    load_cloud,
    remove_outliers,
    save_cloud,
    split_scene_cloud,
    split_touching,
    table_cloud,
    voxel_downsample,
)
from cpmlang.sim import make_scene


@pytest.fixture(scope="module")
def scene():
    return make_scene("mug", "bowl", 0)


def test_split_recovers_function_and_anchor(scene):
    cloud = table_cloud(scene, seed=0)
    function, anchor = split_scene_cloud(cloud)
    # the table is gone and the objects are whole (voxel merging keeps most of the renderer's points)
    assert 0.6 * len(scene.anchor.points) < len(anchor) <= len(scene.anchor.points)
    assert 0.6 * len(scene.function.points) < len(function) <= len(scene.function.points)
    assert np.linalg.norm(anchor.mean(0) - scene.anchor.points.mean(0)) < 0.01
    assert np.linalg.norm(function.mean(0) - scene.function.points.mean(0)) < 0.01


def test_hints_choose_the_objects(scene):
    cloud = table_cloud(scene, seed=0)
    function, anchor = split_scene_cloud(
        cloud, function_near=scene.anchor.points.mean(0), anchor_near=scene.function.points.mean(0)
    )
    assert np.linalg.norm(function.mean(0) - scene.anchor.points.mean(0)) < 0.01


def test_no_plane_is_a_clear_error(scene):
    with pytest.raises(CpmError, match="no support plane"):
        split_scene_cloud(np.random.default_rng(0).uniform(-0.2, 0.2, (3000, 3)))


def test_one_object_is_a_clear_error(scene):
    only_anchor = table_cloud(scene, seed=0)
    only_anchor = only_anchor[~np.isin(only_anchor, scene.function.points).all(axis=1)]  # one object: not split in two
    with pytest.raises(CpmError, match="found 1 object"):
        split_scene_cloud(only_anchor)


def test_same_hint_for_both_is_an_error(scene):
    cloud = table_cloud(scene, seed=0)
    centre = scene.anchor.points.mean(0)
    with pytest.raises(CpmError, match="same object"):
        split_scene_cloud(cloud, function_near=centre, anchor_near=centre)


def test_cloud_files(tmp_path, scene):
    cloud = table_cloud(scene, seed=0)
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


@pytest.mark.parametrize("category, seed", [("fork", 0), ("fork", 2), ("pen", 4), ("knife", 3)])
def test_a_tool_lying_flat_on_the_table_is_kept(category, seed):
    """A fork is ~3 mm thick: the plane tolerance must not take it for the table."""
    scene = make_scene(category, "cup", seed)
    function, anchor = split_scene_cloud(table_cloud(scene, seed=seed))
    assert np.linalg.norm(function.mean(0) - scene.function.points.mean(0)) < 0.015
    assert np.linalg.norm(anchor.mean(0) - scene.anchor.points.mean(0)) < 0.01


def _touching(scene, gap=0.003):
    """F's points slid towards A until they are ``gap`` from A's points."""
    from scipy.spatial import cKDTree

    f, a = scene.function.points.astype(np.float64), scene.anchor.points.astype(np.float64)
    direction = a.mean(0) - f.mean(0)
    direction[2] = 0
    direction /= np.linalg.norm(direction)
    low, high, tree = 0.0, 1.0, cKDTree(a)
    for _ in range(40):
        middle = (low + high) / 2
        low, high = (middle, high) if tree.query(f + middle * direction)[0].min() > gap else (low, middle)
    return f + low * direction, a


@pytest.mark.parametrize("function_category, anchor_category, seed", [("mug", "bowl", 0), ("bowl", "pot", 2), ("fork", "mug", 6)])
def test_objects_touching_are_split_and_single_objects_are_not(function_category, anchor_category, seed):
    scene = make_scene(function_category, anchor_category, seed)
    f, a = _touching(scene)
    up = np.array([0.0, 0.0, 1.0])
    both = np.concatenate([f, a])
    halves = split_touching(both, up)
    assert halves is not None
    truth = np.r_[np.zeros(len(f), bool), np.ones(len(a), bool)]
    agreement = max(np.mean(truth[halves[0]]), 1 - np.mean(truth[halves[0]]))
    assert agreement > 0.95
    for single in (f, a):
        assert split_touching(single, up) is None
    # the whole pipeline, on a table
    scene.function.points, scene.anchor.points = f.astype(np.float32), a.astype(np.float32)
    function, anchor = split_scene_cloud(table_cloud(scene, seed=seed), function_near=f.mean(0))
    assert np.linalg.norm(function.mean(0) - f.mean(0)) < 0.015


def test_voxels_and_outliers():
    rng = np.random.default_rng(0)
    dense = rng.uniform(0, 0.01, (5000, 3))  # a 1 cm cube, many points per voxel
    merged = voxel_downsample(dense, 0.002)
    assert len(merged) <= 125 and np.allclose(merged.mean(0), dense.mean(0), atol=1e-3)
    surface = rng.uniform(-0.05, 0.05, (2000, 3)) * [1, 1, 0]
    far = np.array([[0.3, 0.3, 0.3], [-0.4, 0.2, 0.1]])
    kept = remove_outliers(np.concatenate([surface, far]))
    assert len(kept) >= 0.97 * len(surface) and not np.isin(far, kept).all(axis=1).any()
    assert len(clean_cloud(np.concatenate([dense, far]))) < len(dense)


def test_saved_raw_clouds_load_back(tmp_path, scene):
    cloud = table_cloud(scene, seed=1)
    for name in ("t.ply", "t.npz"):
        save_cloud(cloud, tmp_path / name)
        np.testing.assert_allclose(load_cloud(tmp_path / name), cloud, atol=1e-6)
    with pytest.raises(CpmError, match=".ply or .npz"):
        save_cloud(cloud, tmp_path / "t.xyz")


@pytest.mark.slow  # renders a three-object scene
def test_a_further_role_takes_the_object_nearest_its_hint_or_the_largest_left():
    from cpmlang.perception.raw_scene import split_scene_objects

    scene = make_scene("mug", "bowl", 3, obstacle="wine_glass")
    cloud = table_cloud(scene, seed=0)
    centre = {role: scene.role(role).points.mean(0) for role in scene.roles}
    hints = {"function_near": centre["function"], "anchor_near": centre["anchor"]}
    for extra_near in ({"B": centre["B"]}, None):  # by its hint, and as the only object left
        objects = split_scene_objects(cloud, **hints, extra_roles=("B",), extra_near=extra_near)
        for role in ("function", "anchor", "B"):
            assert np.linalg.norm(objects[role].mean(0) - centre[role]) < 0.03, role
    two = make_scene("mug", "bowl", 0)  # two objects only
    with pytest.raises(CpmError, match="the skill's roles need 3"):
        split_scene_objects(table_cloud(two, seed=0), extra_roles=("B",))
    with pytest.raises(CpmError, match="a hint for role 'C', which the skill does not declare"):
        split_scene_objects(cloud, **hints, extra_roles=("B",), extra_near={"C": centre["B"]})
