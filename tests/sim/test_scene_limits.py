"""Scene files that are too big, pickled, out of range or degenerate (docs/formats.md, Scene file:
"What is refused", "Warnings"), and empty meshes where the simulator needs one."""

from __future__ import annotations

import logging
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from cpmlang.cli import main
from cpmlang.errors import CpmError
from cpmlang.scene import MAX_SCENE_BYTES, ObjectObservation, Scene, SceneError, load_scene, save_scene
from cpmlang.sim.bodies import object_model


def _observation(n: int, offset: float, seed: int) -> ObjectObservation:
    points = (np.random.default_rng(seed).uniform(-0.04, 0.04, (n, 3)) + [offset, 0, 0.05]).astype(np.float32)
    return ObjectObservation(points, ["body"], np.ones((n, 1), bool))


def _arrays(tmp_path) -> dict:
    path = tmp_path / "good.npz"
    save_scene(Scene(_observation(200, 0.0, 0), _observation(100, 0.2, 1)), path)
    with np.load(path) as data:
        return dict(data)


def _write(tmp_path, data: dict, name="scene.npz", compressed=False):
    path = tmp_path / name
    (np.savez_compressed if compressed else np.savez)(path, **data)
    return path


# -- size -----------------------------------------------------------------------------------


def _npy_header(shape, dtype="<f4") -> bytes:
    """A .npy header declaring ``shape`` (version 1.0), padded as numpy pads it."""
    header = repr({"descr": dtype, "fortran_order": False, "shape": tuple(shape)}).encode()
    header += b" " * (-(10 + len(header) + 1) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header


def test_a_header_declaring_terabytes_is_refused_unread(tmp_path):
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for key, value in _arrays(tmp_path).items():
            with archive.open(f"{key}.npy", "w") as member:
                np.lib.format.write_array(member, value)
        # 10^12 float32 points (4 TB) declared; the data is not even there
        archive.writestr("anchor_points.npy", _npy_header((10**12, 3)) + bytes(1000))
    with pytest.raises(
        SceneError, match=r"declare \d+ bytes in all \('anchor_points' 12000000000000\), more than the limit of 1073741824"
    ):
        load_scene(path)


def test_a_zip_bomb_is_refused_before_it_is_inflated(tmp_path, monkeypatch):
    data = _arrays(tmp_path)
    data["anchor_points"] = np.zeros((2_000_000, 3), np.float32)  # 24 MB of zeros, ~25 kB compressed
    data["anchor_part_masks"] = np.ones((2_000_000, 1), bool)
    path = _write(tmp_path, data, compressed=True)
    assert path.stat().st_size < 200_000
    with pytest.raises(SceneError, match=r"more than the limit of 4000000 bytes; set \$CPMLANG_MAX_SCENE_BYTES"):
        load_scene(path, max_bytes=4_000_000)
    monkeypatch.setenv("CPMLANG_MAX_SCENE_BYTES", "4000000")
    with pytest.raises(SceneError, match="limit of 4000000 bytes"):
        load_scene(path)
    monkeypatch.setenv("CPMLANG_MAX_SCENE_BYTES", "lots")
    with pytest.raises(CpmError, match=r"\$CPMLANG_MAX_SCENE_BYTES: expected a positive number of bytes, got 'lots'"):
        load_scene(path)
    monkeypatch.delenv("CPMLANG_MAX_SCENE_BYTES")
    assert MAX_SCENE_BYTES == 1 << 30
    with pytest.raises(SceneError, match="copies of one point"):  # within the default limit: read, then checked
        load_scene(path)


def test_scene_show_refuses_the_bomb_with_exit_1(tmp_path, monkeypatch, capsys):
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("anchor_points.npy", _npy_header((10**12, 3)))
    assert main(["scene", "show", str(path), "-o", str(tmp_path / "s.png")]) == 1
    err = capsys.readouterr().err
    assert "more than the limit" in err and "Traceback" not in err


# -- pickles and extra keys -----------------------------------------------------------------


def test_object_arrays_are_refused_for_keys_of_the_format(tmp_path):
    data = _arrays(tmp_path)
    data["function_part_names"] = np.array(["body", None], dtype=object)
    with pytest.raises(
        SceneError, match=r"key 'function_part_names': expected an array of numbers, bools or strings, got dtype object"
    ):
        load_scene(_write(tmp_path, data))


def test_extra_keys_are_ignored_whatever_they_hold(tmp_path):
    data = _arrays(tmp_path)
    data["my_notes"] = np.array([{"camera": 1}, None], dtype=object)  # pickled: never unpickled
    data["my_big"] = np.zeros((2_000_000, 3), np.float32)  # not counted towards the limit
    path = _write(tmp_path, data, compressed=True)
    with zipfile.ZipFile(path, "a") as archive:
        archive.writestr("README.txt", "not an array")
    scene = load_scene(path, max_bytes=1_000_000)
    assert len(scene.anchor.points) == 200 and len(scene.function.points) == 100


def test_a_truncated_archive_is_unreadable(tmp_path):
    path = tmp_path / "cut.npz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("anchor_points.npy", _npy_header((1000, 3)) + bytes(100))
    with pytest.raises(SceneError, match="not a readable .npz archive"):
        load_scene(path)


# -- values ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "key,value",
    [
        ("anchor_points", 1e30),
        ("function_points", -2e3),
        ("anchor_mesh_vertices", 1e30),
        ("function_pose", 5e3),
    ],
)
def test_coordinates_beyond_1_km_are_refused(tmp_path, key, value):
    data = _arrays(tmp_path)
    data["anchor_mesh_vertices"] = np.zeros((3, 3), np.float32) + np.eye(3, dtype=np.float32)
    data["anchor_mesh_faces"] = np.array([[0, 1, 2]], np.int32)
    data["function_pose"] = np.eye(4)
    target = data[key].astype(np.float64)  # float64: 1e39 would not even fit float32
    if key.endswith("pose"):
        target[0, 3] = value
    else:
        target[0, 0] = value
    data[key] = target
    with pytest.raises(
        SceneError, match=rf"key '{key}': expected .* within \+-1000 m of the world origin .*, got a coordinate of magnitude"
    ):
        load_scene(_write(tmp_path, data))


def test_999_m_is_still_a_scene(tmp_path):
    data = _arrays(tmp_path)
    data["anchor_points"] = data["anchor_points"] + np.float32(999.0 - 0.1)
    load_scene(_write(tmp_path, data))


def test_all_points_identical_is_an_error(tmp_path):
    data = _arrays(tmp_path)
    data["function_points"] = np.zeros_like(data["function_points"]) + np.float32(0.5)
    with pytest.raises(
        SceneError,
        match=r"key 'function_points': expected points of an object with an extent, got 100 copies of one point \(0.5, 0.5, 0.5\)",
    ):
        load_scene(_write(tmp_path, data))


def test_few_points_and_overlapping_objects_are_warnings_logged_once(tmp_path, caplog):
    data = _arrays(tmp_path)
    data["function_points"] = data["function_points"][:1]
    data["function_part_masks"] = data["function_part_masks"][:1]
    one = _write(tmp_path, data, "one.npz")
    with caplog.at_level(logging.WARNING, logger="cpmlang.scene"):
        assert len(load_scene(one).function.points) == 1
        load_scene(one)  # the same file again: no second warning
    assert [r.getMessage() for r in caplog.records] == [
        f"warning: {one}: key 'function_points': only 1 point (fewer than 10); part frames and the primitives' inputs are built from them"
    ]
    caplog.clear()
    data = _arrays(tmp_path)
    data["function_points"], data["function_part_masks"] = data["anchor_points"], data["anchor_part_masks"]
    twice = _write(tmp_path, data, "twice.npz")
    with caplog.at_level(logging.WARNING, logger="cpmlang.scene"):
        load_scene(twice)
    (record,) = caplog.records
    assert "100% of function_points lie within 2 mm of anchor_points: F and A overlap" in record.getMessage()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="cpmlang.scene"):
        load_scene(_write(tmp_path, _arrays(tmp_path), "fine.npz"))
    assert not caplog.records


@pytest.mark.slow  # a subprocess or end to end; CI runs it, `-m "not slow"` skips it
def test_the_warning_is_one_line_on_stderr(tmp_path):
    data = _arrays(tmp_path)
    data["function_points"], data["function_part_masks"] = data["anchor_points"], data["anchor_part_masks"]
    path = _write(tmp_path, data)
    done = subprocess.run(
        [sys.executable, "-m", "cpmlang", "scene", "show", str(path), "-o", str(tmp_path / "s.png")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr.count("warning: ") == 1 and "F and A overlap" in done.stderr and "Traceback" not in done.stderr


# -- meshes ---------------------------------------------------------------------------------


def test_an_empty_mesh_is_an_error_where_the_simulator_needs_it(tmp_path, capsys):
    anchor = _observation(200, 0.0, 0)
    anchor.mesh_vertices, anchor.mesh_faces = np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32)
    scene = Scene(anchor, _observation(100, 0.2, 1))
    save_scene(scene, tmp_path / "scene.npz")
    loaded = load_scene(tmp_path / "scene.npz")  # `cpmlang run` does not need the mesh
    with pytest.raises(
        CpmError, match=r"anchor object has an empty mesh \(0 vertices, 0 faces\).*anchor_mesh_vertices and anchor_mesh_faces"
    ):
        object_model(loaded.anchor, "anchor")
    flat = loaded.anchor
    flat.mesh_vertices, flat.mesh_faces = np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.int32)
    with pytest.raises(CpmError, match="mesh has no area"):
        object_model(flat, "anchor")

    from cpmlang.trajectory import TrajectoryFile, TrajectorySample, save_trajectory

    poses = np.stack([np.eye(4), np.eye(4)])
    save_trajectory(TrajectoryFile("safe_place", [TrajectorySample(0, poses, poses)]), tmp_path / "t.json")
    assert main(["eval", "--scene", str(tmp_path / "scene.npz"), "--traj", str(tmp_path / "t.json"), "--task", "safe_place"]) == 1
    err = capsys.readouterr().err
    assert "empty mesh" in err and "Traceback" not in err
