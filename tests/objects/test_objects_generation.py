"""Every category gives watertight, part-labelled, deterministic and varied instances."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from objects_testkit import CONTAINERS, SEED_GROUPS, TOOLS, inside_on_line, instance, instances, vertical_hits

from cpmlang.errors import CpmError
from cpmlang.objects import CATEGORIES, CONTAINER_INFO, GENERATORS, TOOL_INFO, generate, sample_points
from cpmlang.objects.timing import benchmark_generation
from cpmlang.tasks import get_task

ALL = list(CATEGORIES)

# Size ranges (metres) per category: (quantity, low, high), with a little slack.
SIZES = {
    "mug": [("diameter", 0.058, 0.112), ("height", 0.068, 0.132)],
    "cup": [("diameter", 0.058, 0.102), ("height", 0.088, 0.152)],
    "bowl": [("diameter", 0.105, 0.225), ("height", 0.038, 0.102)],
    "pan": [("diameter", 0.158, 0.302), ("height", 0.028, 0.082)],
    "pot": [("diameter", 0.158, 0.282), ("height", 0.088, 0.162)],
    "wine_glass": [("diameter", 0.052, 0.125), ("height", 0.09, 0.29)],
    "knife": [("length", 0.18, 0.30)],
    "fork": [("length", 0.15, 0.22)],
    "spoon": [("length", 0.15, 0.22)],
    "pen": [("length", 0.12, 0.15)],
    "marker": [("length", 0.12, 0.15)],
    "screwdriver": [("length", 0.15, 0.25)],
    "flashlight": [("length", 0.12, 0.25)],
    "scissors": [("length", 0.15, 0.22)],
    "can_opener": [("length", 0.15, 0.20)],
    "spatula": [("length", 0.22, 0.32)],
    "ladle": [("length", 0.24, 0.34)],
}


def _size(obj, quantity: str) -> float:
    if quantity == "diameter":
        return 2 * obj.info["max_radius"]
    if quantity == "height":
        return obj.info["rim_height"]
    return obj.info["length"]


def test_registry_matches_catalogue():
    assert set(GENERATORS) == set(CATEGORIES)


def test_unknown_category_suggests_close_names():
    with pytest.raises(CpmError, match="did you mean 'mug'"):
        generate("mugg", 0)
    with pytest.raises(CpmError, match="known: mug, pan"):
        generate("teapot_xyz", 0)


@pytest.mark.parametrize("category", ALL)
@pytest.mark.parametrize("seeds", SEED_GROUPS)
def test_watertight_labelled_meshes(category, seeds):
    parts = CATEGORIES[category].parts
    for obj in instances(category, seeds):
        assert obj.category == category
        assert obj.vertices.dtype == np.float64 and obj.faces.dtype == np.int64
        assert np.isfinite(obj.vertices).all()
        mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent, (category, obj.seed)
        assert mesh.volume > 0, (category, obj.seed)
        assert tuple(obj.face_parts) == parts
        for name, mask in obj.face_parts.items():
            assert mask.dtype == bool and mask.shape == (len(obj.faces),)
            assert mask.any(), (category, obj.seed, name)


@pytest.mark.parametrize("category", ALL)
def test_info_keys(category):
    keys = CONTAINER_INFO if CATEGORIES[category].kind == "container" else TOOL_INFO
    for obj in instances(category, range(5)):
        assert set(obj.info) == set(keys)
        assert all(isinstance(v, float) and np.isfinite(v) for v in obj.info.values())


@pytest.mark.parametrize("category", ALL)
@pytest.mark.parametrize("seeds", SEED_GROUPS)
def test_sizes_are_realistic(category, seeds):
    for obj in instances(category, seeds):
        for quantity, low, high in SIZES[category]:
            assert low <= _size(obj, quantity) <= high, (category, obj.seed, quantity, _size(obj, quantity))


def test_deterministic():
    for category in ["mug", "pan", "fork", "scissors"]:
        a, b = generate(category, 7), instance(category, 7)
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)
        for name in a.face_parts:
            np.testing.assert_array_equal(a.face_parts[name], b.face_parts[name])
        assert a.info == b.info
        assert len(a.convex_pieces) == len(b.convex_pieces)
        assert all(np.array_equal(p, q) for p, q in zip(a.convex_pieces, b.convex_pieces))


def _fingerprint(obj) -> str:
    digest = hashlib.sha1(obj.vertices.tobytes() + obj.faces.tobytes())
    for mask in obj.face_parts.values():
        digest.update(mask.tobytes())
    return digest.hexdigest()


@pytest.mark.slow  # a subprocess or end to end; CI runs it, `-m "not slow"` skips it
def test_deterministic_across_processes():
    """Data workers in other processes must build the very same objects."""
    code = (
        "from cpmlang.objects import generate; import sys; sys.path.insert(0, sys.argv[1]);"
        "from test_objects_generation import _fingerprint; print(_fingerprint(generate('mug', 3)))"
    )
    out = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)], capture_output=True, text=True)
    assert out.stdout.strip() == _fingerprint(instance("mug", 3)), out.stderr


@pytest.mark.parametrize("category", ALL)
@pytest.mark.parametrize("seeds", SEED_GROUPS)
def test_seeds_give_different_shapes_not_rescalings(category, seeds):
    objs = instances(category, seeds)
    extent = np.array([np.ptp(o.vertices, axis=0) for o in objs])
    volume = np.array([trimesh.Trimesh(o.vertices, o.faces, process=False).volume for o in objs])
    assert len(np.unique(volume.round(9))) == len(objs)
    # Pure rescaling would keep the proportions; they must vary across seeds.
    if CATEGORIES[category].kind == "container":
        floor_share = np.array([o.info["inner_radius_bottom"] / o.info["rim_radius"] for o in objs])
        ratios = [extent[:, 2] / extent[:, 1], floor_share]
    else:
        head_share = np.array([o.info["head_length"] / o.info["length"] for o in objs])
        ratios = [extent[:, 1] / extent[:, 0], head_share]
    for ratio in ratios:
        assert np.std(ratio) / np.mean(ratio) > 0.04, (category, ratio)


@pytest.mark.parametrize("category", CONTAINERS)
@pytest.mark.parametrize("seeds", SEED_GROUPS)
def test_container_frame(category, seeds):
    for obj in instances(category, seeds):
        v, info = obj.vertices, obj.info
        assert abs(v[:, 2].min()) < 1e-9
        body = v[np.unique(obj.faces[obj.face_parts["body"]])]
        # Upright about the z axis: the body is centred on it.
        assert np.allclose((body[:, :2].max(axis=0) + body[:, :2].min(axis=0)) / 2, 0, atol=2e-3)
        assert np.isclose(body[:, 2].max(), info["rim_height"])
        assert np.isclose(np.hypot(body[:, 0], body[:, 1]).max(), info["max_radius"], rtol=1e-6)
        assert 0 < info["floor_height"] < info["rim_height"]
        assert 0 < info["inner_radius_bottom"]
        assert 0 < info["inner_radius_top"] < info["rim_radius"] <= info["max_radius"]
        # Opening up: near the axis, open from the floor to above the rim, solid under the floor.
        hits = vertical_hits(obj, 3e-4, 2e-4)
        assert np.isclose(hits.max(), info["floor_height"], atol=1e-6)
        assert inside_on_line(obj, 3e-4, 2e-4, np.array([info["floor_height"] - 1e-3])).all()
        centre = lambda part: v[obj.faces[obj.face_parts[part]]].mean(axis=(0, 1))  # noqa: E731
        assert centre("rim")[2] > info["rim_height"] - 0.0101
        assert centre("bottom")[2] < info["floor_height"] + 0.005
        if "handle" in obj.face_parts:
            handle = v[np.unique(obj.faces[obj.face_parts["handle"]])]
            assert handle[:, 0].min() > 0 and abs(handle[:, 1].mean()) < 1e-3  # along +x
            assert np.isclose(handle[:, 0].max(), info["handle_reach"])
            assert info["handle_reach"] > info["max_radius"]
        else:
            assert info["handle_reach"] == 0.0


@pytest.mark.parametrize("category", CONTAINERS)
def test_info_frustum_is_free(category):
    """The frustum named by the cavity keys lies in the cavity: vertical lines through it cross
    no surface between the frustum's bottom and the rim, and run outside the solid there."""
    rng = np.random.default_rng(0)
    for obj in instances(category, range(6)):
        i = obj.info
        slope = (i["inner_radius_top"] - i["inner_radius_bottom"]) / (i["rim_height"] - i["floor_height"])
        for _ in range(25):
            rho = (i["inner_radius_top"] - 2e-4) * np.sqrt(rng.random())
            a = rng.uniform(0, 2 * np.pi)
            # The frustum covers this line from where its radius reaches rho up to the rim.
            z_low = i["floor_height"]
            if slope > 0:
                z_low += max(0.0, (rho + 2e-4 - i["inner_radius_bottom"]) / slope)
            hits = vertical_hits(obj, rho * np.cos(a), rho * np.sin(a))
            assert not ((hits > z_low + 1e-7) & (hits < i["rim_height"])).any(), (obj.seed, rho)
            assert not inside_on_line(obj, rho * np.cos(a), rho * np.sin(a), np.array([i["rim_height"]])).any()


@pytest.mark.parametrize("category", [c for c in CONTAINERS if c in get_task("pour").function_categories])
@pytest.mark.parametrize("seeds", SEED_GROUPS)
def test_poured_containers_hold_enough_particles(category, seeds):
    """Below pour's fill limit every container poured from holds at least 15 of the 60 particles
    (a score in steps of at most 7 points), and the widest hold all 60."""
    from cpmlang.sim import TaskSimulator, make_scene
    from cpmlang.tasks.pour import NUM_PARTICLES, PourPhysics, _particle_starts

    counts = [len(_particle_starts(TaskSimulator(make_scene(category, "bowl", seed)), PourPhysics())) for seed in seeds]
    assert min(counts) >= 15, (category, counts)
    assert max(counts) == NUM_PARTICLES, (category, counts)


@pytest.mark.parametrize("category", TOOLS)
@pytest.mark.parametrize("seeds", SEED_GROUPS)
def test_tool_frame(category, seeds):
    for obj in instances(category, seeds):
        v, info = obj.vertices, obj.info
        assert abs(v[:, 2].min()) < 1e-9
        assert np.isclose(v[:, 0].max(), info["tip_x"]) and np.isclose(v[:, 0].min(), info["back_x"])
        assert np.isclose(info["length"], info["tip_x"] - info["back_x"])
        assert np.isclose(info["max_width"], np.ptp(v[:, 1]))
        assert np.isclose(info["max_thickness"], np.ptp(v[:, 2]))
        assert 0 < info["head_length"] < info["length"]
        head, tip, body = (obj.face_parts[p] for p in ("head", "tip", "body"))
        assert not (tip & ~head).any()  # the tip is part of the head
        assert not (head & body).any()
        x = v[obj.faces][:, :, 0].mean(axis=1)
        assert x[tip].min() >= info["tip_x"] - 0.0151
        assert x[head].mean() > x[body].mean()  # the head towards +x
        assert v[obj.faces[tip]][..., 0].max() == info["tip_x"]


def test_sample_points():
    obj = instance("mug", 0)
    pts, masks = sample_points(obj, 5000, 3)
    assert pts.shape == (5000, 3) and set(masks) == set(obj.face_parts)
    again, _ = sample_points(obj, 5000, np.random.default_rng(3))
    np.testing.assert_array_equal(pts, again)
    assert all(m.shape == (5000,) and m.dtype == bool for m in masks.values())
    assert not (masks["handle"] & masks["body"]).any() and (masks["handle"] | masks["body"]).all()
    # On the surface: every point within a hair of the mesh.
    mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    assert np.abs(trimesh.proximity.signed_distance(mesh, pts[:200])).max() < 1e-6
    # Masks follow the parts' areas.
    area = mesh.area_faces
    for name, mask in masks.items():
        expected = area[obj.face_parts[name]].sum() / area.sum()
        assert abs(mask.mean() - expected) < 0.03, name


def test_benchmark_generation():
    times = benchmark_generation(seeds=1, categories=["bowl", "pen"])
    assert set(times) == {"bowl", "pen"} and all(t > 0 for t in times.values())
