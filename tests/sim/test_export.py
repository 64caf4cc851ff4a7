"""The 3-D export of a scene and its sampled trajectories (``cpmlang run --export``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from cpmlang.errors import CpmError
from cpmlang.geometry.se3 import interpolate
from cpmlang.sim.export import export_trajectories


def _trajectories(scene, count=3):
    """``count`` waypoint arrays lifting F by 5-15 cm and sliding it towards A."""
    shift = scene.anchor.centroid - scene.function.centroid
    out = []
    for k in range(count):
        end = np.eye(4)
        end[:3, 3] = [0.5 * shift[0], 0.5 * shift[1], 0.05 * (k + 1)]
        out.append(interpolate(np.eye(4), end, np.linspace(0, 1, 8), center=scene.function.centroid))
    return out


def _moved_bounds(scene, trajectories):
    clouds = [scene.anchor.points] + [scene.function.points @ t[i, :3, :3].T + t[i, :3, 3] for t in trajectories for i in (0, -1)]
    everything = np.concatenate(clouds)
    return everything.min(0), everything.max(0)


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_export_loads_back_with_every_geometry(tmp_path, pour_scene, suffix):
    trajectories = _trajectories(pour_scene)
    path = export_trajectories(pour_scene, trajectories, tmp_path / f"traj{suffix}")
    loaded = trimesh.load(path)
    assert isinstance(loaded, trimesh.Scene)
    # A, per sample F at start, F at end and the path of F's centre, and the table.
    assert len(loaded.geometry) == 1 + 3 * len(trajectories) + 1
    names = set(loaded.geometry)
    assert {"A", "table", "F start rank 0", "F end rank 2", "path rank 1"} <= names
    assert isinstance(loaded.geometry["A"], trimesh.Trimesh)  # the scene has meshes: they are used
    assert isinstance(loaded.geometry["path rank 0"], trimesh.path.Path3D)
    low, high = _moved_bounds(pour_scene, trajectories)
    assert (loaded.bounds[0] <= low + 1e-3).all() and (loaded.bounds[1] >= high - 1e-3).all()
    # Rank 0 is the most saturated end pose.
    first = loaded.geometry["F end rank 0"].visual.vertex_colors[0, :3].astype(int)
    last = loaded.geometry["F end rank 2"].visual.vertex_colors[0, :3].astype(int)
    assert np.ptp(first) > np.ptp(last)
    assert not list(tmp_path.glob(".*.tmp"))  # written atomically: no temporary left


def test_export_without_meshes_writes_point_clouds_and_key_poses(tmp_path, pour_scene):
    bare = dataclasses.replace(
        pour_scene,
        anchor=dataclasses.replace(pour_scene.anchor, mesh_vertices=None, mesh_faces=None),
        function=dataclasses.replace(pour_scene.function, mesh_vertices=None, mesh_faces=None),
    )
    trajectories = [t[[0, -1]] for t in _trajectories(bare, 2)]  # key poses (2, 4, 4)
    loaded = trimesh.load(export_trajectories(bare, trajectories, tmp_path / "traj.glb", table=False))
    assert len(loaded.geometry) == 1 + 3 * 2
    assert isinstance(loaded.geometry["A"], trimesh.PointCloud)
    assert isinstance(loaded.geometry["F end rank 1"], trimesh.PointCloud)
    low, high = _moved_bounds(bare, trajectories)
    assert (loaded.bounds[0] <= low + 1e-3).all() and (loaded.bounds[1] >= high - 1e-3).all()


@pytest.mark.parametrize("name", ["traj.obj", "traj.png", "traj"])
def test_export_refuses_another_suffix(tmp_path, pour_scene, name):
    with pytest.raises(CpmError) as error:
        export_trajectories(pour_scene, _trajectories(pour_scene, 1), tmp_path / name)
    message = str(error.value)
    assert str(tmp_path / name) in message and ".glb" in message and ".gltf" in message
    assert not (tmp_path / name).exists()


def test_export_refuses_malformed_trajectories(tmp_path, pour_scene):
    with pytest.raises(CpmError, match=r"sample 0: expected poses of shape"):
        export_trajectories(pour_scene, [np.eye(4)], tmp_path / "traj.glb")
