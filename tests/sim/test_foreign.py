"""Foreign meshes (a scene cpmlang did not make): V-HACD pieces that keep a vessel's cavity, a
cavity measured from the mesh, and scoring with neither category, seed nor pose."""

from __future__ import annotations

import os

import numpy as np
import pybullet_data
import pytest
import trimesh
from scipy.spatial import Delaunay

from cpmlang.scene import ObjectObservation, Scene
from cpmlang.sim import TaskSimulator
from cpmlang.sim.bodies import sample_faces, transform_points
from cpmlang.sim.cavity import Cavity
from cpmlang.sim.convex import cache_dir, decompose
from cpmlang.sim.reference_poses import good_place_poses
from cpmlang.tasks import get_task


@pytest.fixture(scope="module")
def mug_mesh():
    # pybullet_data's mug: a thin-walled, non-watertight surface mesh, handle along +y.
    mesh = trimesh.load(os.path.join(pybullet_data.getDataPath(), "objects", "mug.obj"), force="mesh")
    assert not mesh.is_watertight
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _inside_any(pieces, points) -> np.ndarray:
    return np.any([Delaunay(p).find_simplex(points) >= 0 for p in pieces], axis=0)


@pytest.mark.slow  # a subprocess or end to end; CI runs it, `-m "not slow"` skips it
def test_decomposition_keeps_the_cavity_and_is_cached(mug_mesh):
    pieces = decompose(*mug_mesh)
    assert len(pieces) > 4
    cavity_points = np.array([[0, 0, 0.03], [0, 0, 0.06], [0, 0, 0.09], [0.02, 0, 0.05]])
    wall_and_floor = np.array([[0.039, 0, 0.05], [-0.039, 0, 0.05], [0, 0, 0.004]])
    assert not _inside_any(pieces, cavity_points).any()
    assert _inside_any(pieces, wall_and_floor).all()
    assert len(list(cache_dir().glob("*.npz"))) == 1
    again = decompose(*mug_mesh)
    assert all(np.array_equal(a, b) for a, b in zip(pieces, again))


def test_cavity_measured_from_the_mesh(mug_mesh):
    cavity = Cavity.from_mesh(*mug_mesh)
    assert np.abs(cavity.pose[:2, 3]).max() < 0.003  # on the axis, not pulled towards the handle
    assert cavity.rim_height == pytest.approx(0.1)
    assert 0.004 < cavity.floor_height < 0.015
    assert (0.028 < cavity.radii).all() and (cavity.radii < 0.041).all()
    assert cavity.contains(np.array([[0, 0, 0.05]]))[0] and not cavity.contains(np.array([[0, 0.06, 0.05]]))[0]


def _foreign(vertices, faces, parts: dict[str, np.ndarray]) -> ObjectObservation:
    """An observation with only a mesh and labelled points (no category, seed or pose)."""
    rng = np.random.default_rng(0)
    points, masks = [], []
    for j, (_name, face_mask) in enumerate(parts.items()):
        p = sample_faces(vertices, faces[face_mask], 400, rng)
        m = np.zeros((len(p), len(parts)), bool)
        m[:, j] = True
        points.append(p)
        masks.append(m)
    return ObjectObservation(
        np.concatenate(points).astype(np.float32),
        list(parts),
        np.concatenate(masks),
        mesh_vertices=vertices.astype(np.float32),
        mesh_faces=faces.astype(np.int32),
    )


@pytest.mark.slow  # end to end; CI runs it, `-m "not slow"` skips it
def test_placing_into_a_foreign_mug(mug_mesh, place_scene):
    # The foreign mug stands where the scene's cup stood; the fork becomes foreign too.
    where = np.eye(4)
    where[:2, 3] = place_scene.anchor.pose[:2, 3]
    vertices = transform_points(where, mug_mesh[0])
    anchor = _foreign(vertices, mug_mesh[1], {"body": np.ones(len(mug_mesh[1]), bool)})
    fork = place_scene.function
    from cpmlang.objects import generate

    obj = generate(fork.category, fork.seed)
    function = _foreign(
        transform_points(fork.pose, obj.vertices),
        np.asarray(obj.faces),
        {name: obj.face_parts[name] for name in ("head", "tip", "body")},
    )
    scene = Scene(anchor, function)
    simulator = TaskSimulator(scene)
    assert not simulator.anchor.generated and not simulator.function.generated
    result = get_task("safe_place").score(simulator, good_place_poses(scene, lean=np.radians(5), lean_direction=0.3, yaw=1.0))
    assert result.success and result.score >= 80
