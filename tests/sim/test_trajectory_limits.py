"""Trajectory files that are too big, too deep or not files (docs/formats.md, Trajectory file, "Limits")."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from cpmlang.cli import main
from cpmlang.errors import CpmError
from cpmlang.trajectory import (
    MAX_TRAJECTORY_BYTES,
    TrajectoryError,
    TrajectoryFile,
    TrajectorySample,
    load_trajectory,
    save_trajectory,
)


def _good(tmp_path):
    poses = np.stack([np.eye(4), np.eye(4)])
    path = tmp_path / "traj.json"
    save_trajectory(TrajectoryFile("pour", [TrajectorySample(0, poses, poses)]), path)
    return path


@pytest.mark.parametrize("depth", [100_000, 500])
def test_deeply_nested_json_is_a_clear_error(tmp_path, depth):
    path = tmp_path / "deep.json"
    path.write_text('{"format_version": 2, "skill": ' + "[" * depth + "]" * depth + "}")
    with pytest.raises(TrajectoryError, match="JSON nested more than 64 levels deep"):
        load_trajectory(path)


def test_deep_json_through_eval_exits_1_without_traceback(tmp_path, capsys):
    from cpmlang.scene import save_scene
    from cpmlang.sim import make_scene

    save_scene(make_scene("fork", "cup", 0), tmp_path / "scene.npz")
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    assert main(["eval", "--scene", str(tmp_path / "scene.npz"), "--traj", str(path)]) == 1
    err = capsys.readouterr().err
    assert "nested more than 64 levels" in err and "Traceback" not in err and "RecursionError" not in err


def test_the_size_limit_comes_before_parsing(tmp_path, monkeypatch):
    path = _good(tmp_path)
    size = path.stat().st_size
    load_trajectory(path, max_bytes=size)
    monkeypatch.setattr(json, "loads", lambda *a, **k: pytest.fail("parsed a file over the limit"))
    with pytest.raises(TrajectoryError, match=rf"larger than the limit of {size - 1} bytes .*CPMLANG_MAX_TRAJECTORY_BYTES"):
        load_trajectory(path, max_bytes=size - 1)
    monkeypatch.setenv("CPMLANG_MAX_TRAJECTORY_BYTES", "100")
    with pytest.raises(TrajectoryError, match="larger than the limit of 100 bytes"):
        load_trajectory(path)
    monkeypatch.setenv("CPMLANG_MAX_TRAJECTORY_BYTES", "-5")
    with pytest.raises(CpmError, match=r"\$CPMLANG_MAX_TRAJECTORY_BYTES: expected a positive number of bytes"):
        load_trajectory(path)
    assert MAX_TRAJECTORY_BYTES == 64 << 20


def test_a_huge_file_is_refused_without_reading_it_all(tmp_path):
    path = tmp_path / "huge.json"
    with open(path, "wb") as file:
        file.truncate(MAX_TRAJECTORY_BYTES + 1)  # sparse: 64 MiB of zeros on disk for free
    with pytest.raises(TrajectoryError, match="larger than the limit of 67108864 bytes"):
        load_trajectory(path)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_or_device_is_not_a_trajectory_file(tmp_path):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    with pytest.raises(TrajectoryError, match="not a regular file"):
        load_trajectory(fifo)  # refused without opening it (which would wait for a writer)
    if os.path.exists("/dev/zero"):
        with pytest.raises(TrajectoryError, match="not a regular file"):
            load_trajectory("/dev/zero")
    with pytest.raises(TrajectoryError, match="a directory"):
        load_trajectory(tmp_path)


def test_json_null_is_still_not_an_object(tmp_path):
    path = tmp_path / "null.json"
    path.write_text("null")
    with pytest.raises(TrajectoryError, match="expected a JSON object"):
        load_trajectory(path)
