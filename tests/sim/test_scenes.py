"""Procedural scenes: determinism, the contract, exact part labels, noise and dropout."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cpmlang.errors import CpmError
from cpmlang.objects import generate
from cpmlang.scene import load_scene, save_scene
from cpmlang.sim import make_scene
from cpmlang.sim.bodies import transform_points
from cpmlang.sim.scenes import MAX_POINTS


def test_same_seed_same_scene(pour_scene):
    again = make_scene("mug", "bowl", 0)
    for role in ("anchor", "function"):
        np.testing.assert_array_equal(pour_scene.role(role).points, again.role(role).points)
        np.testing.assert_array_equal(pour_scene.role(role).part_masks, again.role(role).part_masks)
    other = make_scene("mug", "bowl", 1)
    assert not np.array_equal(other.anchor.pose, pour_scene.anchor.pose)


def test_scene_follows_the_contract(pour_scene, tmp_path):
    save_scene(pour_scene, tmp_path / "s.npz")
    scene = load_scene(tmp_path / "s.npz")
    for role, category in (("anchor", "bowl"), ("function", "mug")):
        o = scene.role(role)
        assert o.category == category and 100 < len(o.points) <= MAX_POINTS
        assert o.part_masks.any(axis=0).all()  # every listed part has points
        assert {"rim", "body"} <= set(o.part_names)
        # Points lie on the table or above it, and on the object's world-frame mesh.
        assert o.points[:, 2].min() > -1e-3
        mesh = trimesh.Trimesh(o.mesh_vertices, o.mesh_faces, process=False)
        _, distance, _ = trimesh.proximity.closest_point(mesh, o.points[:300])
        assert np.median(distance) < 1e-5
    # Objects stand on the table, apart from each other.
    gap = np.linalg.norm(scene.anchor.pose[:2, 3] - scene.function.pose[:2, 3])
    assert gap > 0.1 and abs(scene.anchor.mesh_vertices[:, 2].min()) < 1e-6


def test_part_labels_are_those_of_the_nearest_face(pour_scene):
    o = pour_scene.function
    obj = generate(o.category, o.seed)
    local = transform_points(np.linalg.inv(o.pose), o.points)
    _, _, face = trimesh.proximity.closest_point(trimesh.Trimesh(obj.vertices, obj.faces, process=False), local)
    expected = np.stack([obj.face_parts[name][face] for name in o.part_names], axis=1)
    # Pixels on an edge between two faces may go either way.
    assert (expected == o.part_masks).all(axis=1).mean() > 0.97


def test_overlapping_parts_of_tools(place_scene):
    o = place_scene.function
    head, tip = (o.part_masks[:, o.part_names.index(n)] for n in ("head", "tip"))
    assert tip.any() and (head | ~tip).all()  # every tip point is also a head point


def test_noise_and_dropout(pour_scene):
    noisy = make_scene("mug", "bowl", 0, noise=0.003, dropout=0.5)
    assert abs(len(noisy.anchor.points) - 0.5 * len(pour_scene.anchor.points)) < 0.1 * len(pour_scene.anchor.points)
    mesh = trimesh.Trimesh(noisy.anchor.mesh_vertices, noisy.anchor.mesh_faces, process=False)
    clean = np.median(trimesh.proximity.closest_point(mesh, pour_scene.anchor.points[:300])[1])
    noisy_distance = np.median(trimesh.proximity.closest_point(mesh, noisy.anchor.points[:300])[1])
    # Off the surface by a fraction of the 3 mm noise along the ray (less at grazing angles).
    assert clean < 1e-5 and 5e-4 < noisy_distance < 3e-3
    with pytest.raises(CpmError, match="dropout"):
        make_scene("mug", "bowl", 0, dropout=1.0)


def test_unknown_category_is_a_user_error():
    with pytest.raises(CpmError, match="unknown object category"):
        make_scene("teapot", "bowl", 0)
