"""The scene file (docs/formats.md, Scene file): round trip, and a clear refusal of every malformed file."""

from __future__ import annotations

import numpy as np
import pytest

from cpmlang.scene import ObjectObservation, Scene, SceneError, load_scene, save_scene


def _observation(n: int, names: list[str], seed: int = 0) -> ObjectObservation:
    rng = np.random.default_rng(seed)
    masks = np.zeros((n, len(names)), bool)
    for j in range(len(names)):
        masks[j :: len(names), j] = True
    pose = np.eye(4)
    pose[:3, 3] = [0.1, 0.2, 0.0]
    return ObjectObservation(
        points=rng.normal(size=(n, 3)).astype(np.float32),
        part_names=list(names),
        part_masks=masks,
        category="mug",
        mesh_vertices=rng.normal(size=(8, 3)).astype(np.float32),
        mesh_faces=np.array([[0, 1, 2], [2, 3, 4], [5, 6, 7]], np.int32),
        seed=3,
        pose=pose,
    )


def _arrays(tmp_path) -> dict:
    path = tmp_path / "good.npz"
    save_scene(Scene(_observation(40, ["rim", "body"]), _observation(30, ["head", "tip", "body"], 1)), path)
    with np.load(path) as data:
        return dict(data)


def test_round_trip(tmp_path):
    scene = Scene(_observation(40, ["rim", "body"]), _observation(30, ["head", "tip", "body"], 1))
    save_scene(scene, tmp_path / "scene.npz")
    loaded = load_scene(tmp_path / "scene.npz")
    for role in ("anchor", "function"):
        a, b = scene.role(role), loaded.role(role)
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_array_equal(a.part_masks, b.part_masks)
        np.testing.assert_array_equal(a.mesh_faces, b.mesh_faces)
        np.testing.assert_array_equal(a.pose, b.pose)
        assert (a.part_names, a.category, a.seed) == (b.part_names, b.category, b.seed)
        assert b.points.dtype == np.float32 and b.part_masks.dtype == bool
    assert loaded.source_path == tmp_path / "scene.npz"
    np.testing.assert_array_equal(loaded.function.part_points("tip"), scene.function.points[scene.function.part_masks[:, 1]])


def test_written_keys_are_the_contract(tmp_path):
    data = _arrays(tmp_path)
    assert int(data["format_version"]) == 1
    assert data["anchor_points"].dtype == np.float32 and data["anchor_part_masks"].dtype == bool
    assert data["anchor_part_names"].dtype.kind == "U" and data["anchor_mesh_faces"].dtype == np.int32
    assert {"anchor_seed", "anchor_pose", "function_seed", "function_pose"} <= set(data)


def test_atomic_write_leaves_no_temporary(tmp_path):
    save_scene(Scene(_observation(10, ["rim"]), _observation(10, ["head"])), tmp_path / "s.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["s.npz"]


def _write(tmp_path, data: dict):
    path = tmp_path / "bad.npz"
    np.savez(path, **data)
    return path


BAD_CASES = {
    "missing points": (lambda d: d.pop("anchor_points"), "anchor_points"),
    "missing masks": (lambda d: d.pop("function_part_masks"), "function_part_masks"),
    "integer points": (lambda d: d.update(anchor_points=d["anchor_points"].astype(np.int64)), "anchor_points"),
    "points (N, 2)": (lambda d: d.update(anchor_points=d["anchor_points"][:, :2]), "anchor_points"),
    "NaN points": (lambda d: d["function_points"].__setitem__((0, 0), np.nan), "function_points"),
    "inf points": (lambda d: d["anchor_points"].__setitem__((3, 2), np.inf), "anchor_points"),
    "empty part": (lambda d: d["anchor_part_masks"].__setitem__((slice(None), 1), False), "anchor_part_masks"),
    "masks rows": (lambda d: d.update(anchor_part_masks=d["anchor_part_masks"][:-1]), "anchor_part_masks"),
    "masks columns": (lambda d: d.update(function_part_masks=d["function_part_masks"][:, :2]), "function_part_masks"),
    "integer masks": (lambda d: d.update(anchor_part_masks=d["anchor_part_masks"].astype(np.int8)), "anchor_part_masks"),
    "numeric names": (lambda d: d.update(anchor_part_names=np.array([1, 2])), "anchor_part_names"),
    "faces out of range": (lambda d: d["anchor_mesh_faces"].__setitem__((0, 0), 99), "anchor_mesh_faces"),
    "only vertices": (lambda d: d.pop("function_mesh_faces"), "function_mesh_faces"),
    "pose not rigid": (lambda d: d["anchor_pose"].__setitem__((0, 0), 2.0), "anchor_pose"),
    "format version": (lambda d: d.update(format_version=np.array(2)), "format_version"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_malformed_files_are_refused_naming_the_key(tmp_path, case):
    data = _arrays(tmp_path)
    breaks, key = BAD_CASES[case]
    breaks(data)
    path = _write(tmp_path, data)
    with pytest.raises(SceneError) as error:
        load_scene(path)
    message = str(error.value)
    assert str(path) in message and f"'{key}'" in message and "expected" in message


def test_not_an_npz_and_missing_file(tmp_path):
    text = tmp_path / "scene.npz"
    text.write_text("hello")
    with pytest.raises(SceneError, match="not a scene file"):
        load_scene(text)
    np.save(tmp_path / "array.npy", np.zeros(3))
    with pytest.raises(SceneError, match="not a scene file"):
        load_scene(tmp_path / "array.npy")
    with pytest.raises(SceneError, match="no such scene file"):
        load_scene(tmp_path / "missing.npz")


def test_parts_optional_only_when_asked(tmp_path):
    data = _arrays(tmp_path)
    for key in ("anchor_part_names", "anchor_part_masks"):
        data.pop(key)
    path = _write(tmp_path, data)
    with pytest.raises(SceneError, match="anchor_part_names"):
        load_scene(path)
    scene = load_scene(path, require_parts=False)
    assert scene.anchor.part_names == [] and scene.anchor.part_masks.shape == (40, 0)
    assert scene.function.part_names == ["head", "tip", "body"]


def test_extra_keys_are_ignored(tmp_path):
    data = _arrays(tmp_path)
    data["my_notes"] = np.array("anything")
    assert load_scene(_write(tmp_path, data)).anchor.category == "mug"


def test_saving_a_bad_scene_is_refused(tmp_path):
    bad = _observation(10, ["rim"])
    bad.part_masks = bad.part_masks[:5]
    with pytest.raises(SceneError, match="anchor_part_masks"):
        save_scene(Scene(bad, _observation(10, ["head"])), tmp_path / "s.npz")
    assert not (tmp_path / "s.npz").exists()


def test_extra_objects_round_trip_and_bind_by_role(tmp_path):
    scene = Scene(_observation(40, ["rim", "body"]), _observation(30, ["head", "tip", "body"], 1))
    scene.extras = {"B": _observation(25, ["body"], 2), "bottle": _observation(20, ["rim", "body"], 3)}
    save_scene(scene, tmp_path / "three.npz")
    with np.load(tmp_path / "three.npz") as data:
        assert list(data["extra_roles"]) == ["B", "bottle"] and "extra_B_points" in data
    loaded = load_scene(tmp_path / "three.npz")
    assert loaded.roles == ("anchor", "function", "B", "bottle")
    np.testing.assert_array_equal(loaded.role("B").points, scene.extras["B"].points)
    assert loaded.extras["bottle"].part_names == ["rim", "body"]
    with pytest.raises(Exception, match="no object for role 'C'"):
        loaded.role("C")
    two = load_scene(_save(tmp_path, _arrays(tmp_path)))  # a two-object scene reads as before
    assert two.extras == {}


def _save(tmp_path, arrays: dict, name: str = "edited.npz"):
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize(
    "change,message",
    [
        (lambda a: a.update(extra_roles=np.array(["B"])), "missing key 'extra_B_points'"),
        (lambda a: a.update(extra_roles=np.array(["anchor"])), "key 'extra_roles': expected distinct role names"),
        (lambda a: a.update(extra_roles=np.array(["B", "B"])), "key 'extra_roles'"),
        (lambda a: a.update(extra_roles=np.array(["1x"])), "key 'extra_roles'"),
        (
            lambda a: a.update(extra_roles=np.array(["B"]), extra_B_points=np.zeros((4, 2), np.float32)),
            "key 'extra_B_points': expected float32 (N, 3)",
        ),
    ],
)
def test_bad_extra_objects_are_refused(tmp_path, change, message):
    arrays = _arrays(tmp_path)
    change(arrays)
    with pytest.raises(SceneError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_scene(_save(tmp_path, arrays), require_parts=False)
