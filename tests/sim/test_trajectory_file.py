"""The trajectory file (docs/formats.md, Trajectory file): round trip, older versions and validation."""

from __future__ import annotations

import json

import numpy as np
import pytest

import cpmlang
from cpmlang.geometry.se3 import interpolate
from cpmlang.trajectory import (
    ConstraintRecord,
    PrimitiveRecord,
    TrajectoryError,
    TrajectoryFile,
    TrajectorySample,
    load_trajectory,
    save_trajectory,
    save_trajectory_document,
)


def _pose(angle: float, shift: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    pose = np.eye(4)
    pose[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    pose[:3, 3] = [shift, 0.0, 0.1]
    return pose


def _trajectory(samples: int = 2) -> TrajectoryFile:
    out = []
    for k in range(samples):
        poses = np.stack([_pose(0.0, 0.01 * k), _pose(2.0, 0.1)])
        out.append(
            TrajectorySample(k, poses, interpolate(poses[0], poses[1], np.linspace(0, 1, 5), center=np.array([0.1, 0, 0])))
        )
    constraints = [
        ConstraintRecord("align", "rim", "rim"),
        ConstraintRecord("facing_up", "handle", "body", 0.5, False, "function object has no part 'handle'"),
    ]
    primitives = [
        PrimitiveRecord("align", "ab" * 32, "/somewhere/primitives/align"),
        PrimitiveRecord("tilt", "0123456789abcdef" * 4, "/somewhere/primitives/tilt"),
    ]
    return TrajectoryFile(
        "pour", out, "skills/pour.cpm", "scene.npz", constraints, {"name": "ddpm", "steps": 200, "seed": 0}, primitives=primitives
    )


def test_round_trip(tmp_path):
    trajectory = _trajectory()
    save_trajectory(trajectory, tmp_path / "t.json")
    loaded = load_trajectory(tmp_path / "t.json")
    assert loaded.skill == "pour" and loaded.sampler == {"name": "ddpm", "steps": 200, "seed": 0}
    assert loaded.constraints == trajectory.constraints
    for a, b in zip(trajectory.samples, loaded.samples):
        np.testing.assert_array_equal(a.poses, b.poses)
        np.testing.assert_array_equal(a.waypoints, b.waypoints)
    assert loaded.format_version == 2 and loaded.cpmlang_version == cpmlang.__version__
    assert loaded.primitives == trajectory.primitives
    document = json.loads((tmp_path / "t.json").read_text())
    assert document["format_version"] == 2 and "reason" not in document["constraints"][0]
    assert document["cpmlang_version"] == cpmlang.__version__
    assert document["primitives"][1] == {
        "name": "tilt",
        "sha256": "0123456789abcdef" * 4,
        "directory": "/somewhere/primitives/tilt",
    }
    assert [p.name for p in tmp_path.iterdir()] == ["t.json"]


def _version_1(document: dict) -> dict:
    """A document as cpmlang wrote it before provenance: format_version 1, no new keys."""
    document = {k: v for k, v in document.items() if k not in ("cpmlang_version", "primitives")}
    document["format_version"] = 1
    return document


def test_a_version_1_file_still_loads(tmp_path):
    trajectory = _trajectory()
    path = tmp_path / "v1.json"
    path.write_text(json.dumps(_version_1(trajectory.to_document())))
    loaded = load_trajectory(path)
    assert loaded.format_version == 1 and loaded.cpmlang_version is None and loaded.primitives == []
    assert loaded.skill == "pour" and loaded.constraints == trajectory.constraints
    np.testing.assert_array_equal(loaded.samples[1].waypoints, trajectory.samples[1].waypoints)
    save_trajectory(loaded, tmp_path / "again.json")  # written back in its own version
    assert json.loads((tmp_path / "again.json").read_text()) == json.loads(path.read_text())


def test_a_future_version_is_refused_naming_the_file_and_the_versions_read(tmp_path):
    document = _trajectory().to_document()
    document["format_version"] = 3
    path = tmp_path / "future.json"
    path.write_text(json.dumps(document))
    with pytest.raises(TrajectoryError) as error:
        load_trajectory(path)
    message = str(error.value)
    assert str(path) in message and "'format_version'" in message
    assert "expected 1 or 2" in message and "got 3" in message and "newer cpmlang" in message


def test_document_writer_checks_first(tmp_path):
    document = _trajectory().to_document()
    save_trajectory_document(document, tmp_path / "t.json")
    assert load_trajectory(tmp_path / "t.json").samples[1].rank == 1
    document["samples"][0]["poses"][0][0][0] = 3.0
    with pytest.raises(TrajectoryError, match=r"samples\[0\]\.poses"):
        save_trajectory_document(document, tmp_path / "u.json")
    assert not (tmp_path / "u.json").exists()


BAD = {
    "no samples key": (lambda d: d.pop("samples"), "samples"),
    "empty samples": (lambda d: d.update(samples=[]), "samples"),
    "version": (lambda d: d.update(format_version=3), "format_version"),
    "version 0": (lambda d: d.update(format_version=0), "format_version"),
    "v2 without cpmlang_version": (lambda d: d.pop("cpmlang_version"), "cpmlang_version"),
    "v2 without primitives": (lambda d: d.pop("primitives"), "primitives"),
    "primitive not an object": (lambda d: d["primitives"].__setitem__(0, "align"), "primitives[0]"),
    "primitive sha256 not hex": (lambda d: d["primitives"][0].update(sha256="not a hash"), "primitives[0].sha256"),
    "primitive without directory": (lambda d: d["primitives"][1].pop("directory"), "primitives[1].directory"),
    "skill not str": (lambda d: d.update(skill=3), "skill"),
    "one pose": (lambda d: d["samples"][0]["poses"].pop(), "samples[0].poses"),
    "key poses differ": (lambda d: d["samples"][1]["poses"].insert(1, d["samples"][1]["poses"][0]), "samples[1].poses"),
    "nan pose": (lambda d: d["samples"][1]["poses"][1][0].__setitem__(3, float("nan")), "samples[1].poses"),
    "not rigid": (lambda d: d["samples"][0]["poses"][1][0].__setitem__(0, 5.0), "samples[0].poses[1]"),
    "ragged": (lambda d: d["samples"][0]["poses"][0].pop(), "samples[0].poses"),
    "rank order": (lambda d: d["samples"][1].update(rank=5), "samples[1].rank"),
    "waypoint start": (lambda d: d["samples"][0]["waypoints"].reverse(), "samples[0].waypoints"),
    "used not bool": (lambda d: d["constraints"][0].update(used="yes"), "constraints[0].used"),
    "missing relation": (lambda d: d["constraints"][1].pop("relation"), "constraints[1].relation"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_files_are_refused_naming_the_key(tmp_path, case):
    document = _trajectory().to_document()
    breaks, key = BAD[case]
    breaks(document)
    path = tmp_path / "t.json"
    path.write_text(json.dumps(document))
    with pytest.raises(TrajectoryError) as error:
        load_trajectory(path)
    assert str(path) in str(error.value) and f"'{key}'" in str(error.value) and "expected" in str(error.value)


def test_not_json_and_missing(tmp_path):
    (tmp_path / "t.json").write_text("{not json")
    with pytest.raises(TrajectoryError, match="not a JSON trajectory file"):
        load_trajectory(tmp_path / "t.json")
    with pytest.raises(TrajectoryError, match="no such trajectory file"):
        load_trajectory(tmp_path / "none.json")
