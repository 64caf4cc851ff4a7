"""The trajectory file (DESIGN section 4): round trip and validation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpmlang.geometry.se3 import interpolate
from cpmlang.trajectory import (
    ConstraintRecord,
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
        out.append(TrajectorySample(k, poses, interpolate(poses[0], poses[1], np.linspace(0, 1, 5), center=np.array([0.1, 0, 0]))))
    constraints = [
        ConstraintRecord("align", "rim", "rim"),
        ConstraintRecord("facing_up", "handle", "body", 0.5, False, "function object has no part 'handle'"),
    ]
    return TrajectoryFile("pour", out, "skills/pour.cpm", "scene.npz", constraints, {"name": "ddpm", "steps": 200, "seed": 0})


def test_round_trip(tmp_path):
    trajectory = _trajectory()
    save_trajectory(trajectory, tmp_path / "t.json")
    loaded = load_trajectory(tmp_path / "t.json")
    assert loaded.skill == "pour" and loaded.sampler == {"name": "ddpm", "steps": 200, "seed": 0}
    assert loaded.constraints == trajectory.constraints
    for a, b in zip(trajectory.samples, loaded.samples):
        np.testing.assert_array_equal(a.poses, b.poses)
        np.testing.assert_array_equal(a.waypoints, b.waypoints)
    document = json.loads((tmp_path / "t.json").read_text())
    assert document["format_version"] == 1 and "reason" not in document["constraints"][0]
    assert [p.name for p in tmp_path.iterdir()] == ["t.json"]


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
    "version": (lambda d: d.update(format_version=2), "format_version"),
    "skill not str": (lambda d: d.update(skill=3), "skill"),
    "three poses": (lambda d: d["samples"][0]["poses"].append(d["samples"][0]["poses"][0]), "samples[0].poses"),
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
