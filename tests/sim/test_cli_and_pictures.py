"""``cpmlang objects``, ``scene make|show`` and ``eval``, and the pictures."""

from __future__ import annotations

import json

import numpy as np

from cpmlang.cli import main
from cpmlang.geometry.se3 import interpolate
from cpmlang.objects.catalog import CATEGORIES
from cpmlang.sim import draw_scene, draw_trajectory
from cpmlang.sim.pictures import trajectory_title
from cpmlang.sim.reference_poses import good_place_poses
from cpmlang.trajectory import TrajectoryFile, TrajectorySample, save_trajectory


def test_objects_lists_the_catalogue(capfd):
    assert main(["objects"]) == 0
    out = capfd.readouterr().out
    assert all(name in out for name in CATEGORIES) and "handle" in out
    assert main(["objects", "--json"]) == 0
    assert json.loads(capfd.readouterr().out)["knife"]["parts"] == ["head", "tip", "body"]


def test_objects_measures_the_size_ranges(capfd):
    from cpmlang.objects import generate

    assert main(["objects", "--sizes", "2", "--json"]) == 0
    listed = json.loads(capfd.readouterr().out)
    widths = [200 * generate("mug", seed).info["max_radius"] for seed in range(2)]
    assert listed["mug"]["sizes_cm"]["width"] == [round(min(widths), 1), round(max(widths), 1)]
    assert set(listed["knife"]["sizes_cm"]) == {"length"}
    assert main(["objects", "--sizes", "2"]) == 0
    assert "opening" in capfd.readouterr().out


def test_make_show_and_eval(tmp_path, capfd):
    scene_path, picture = tmp_path / "scene.npz", tmp_path / "scene.png"
    assert main(["scene", "make", "--function", "fork", "--anchor", "cup", "--seed", "0", "-o", str(scene_path)]) == 0
    assert main(["scene", "show", str(scene_path), "-o", str(picture)]) == 0
    assert picture.stat().st_size > 10_000
    capfd.readouterr()

    from cpmlang.scene import load_scene

    scene = load_scene(scene_path)
    good = good_place_poses(scene)
    bad = good.copy()
    bad[:, 0, 3] += 0.2  # beside the cup: the head ends outside it
    samples = [
        TrajectorySample(k, p, interpolate(p[0], p[1], np.linspace(0, 1, 6), center=scene.function.centroid))
        for k, p in enumerate([good, bad])
    ]
    save_trajectory(TrajectoryFile("place_tool", samples, scene=str(scene_path)), tmp_path / "traj.json")

    args = ["eval", "--scene", str(scene_path), "--traj", str(tmp_path / "traj.json")]
    assert main(args) == 0  # task from the categories: fork in cup -> safe_place
    out = capfd.readouterr().out
    assert "rank 0: score 100.0  success" in out and "rank 1: score   0.0  failure" in out
    assert main(args + ["--json", "--task", "safe_place"]) == 0
    report = json.loads(capfd.readouterr().out)  # nothing but JSON on stdout, all of it serialisable
    assert report["task"] == "safe_place" and [s["success"] for s in report["samples"]] == [True, False]


def test_errors_exit_1_without_traceback(tmp_path, capfd):
    assert main(["eval", "--scene", str(tmp_path / "none.npz"), "--traj", "t.json"]) == 1
    err = capfd.readouterr().err
    assert "no such scene file" in err and "Traceback" not in err
    assert main(["scene", "make", "--function", "mugg", "--anchor", "bowl", "-o", str(tmp_path / "s.npz")]) == 1
    assert "did you mean 'mug'" in capfd.readouterr().err


def test_pictures(tmp_path, pour_scene):
    draw_scene(pour_scene, tmp_path / "scene.png")
    poses = np.stack([np.eye(4), np.eye(4)])
    poses[1, :3, 3] = [0.0, 0.0, 0.1]
    draw_trajectory(pour_scene, poses, tmp_path / "traj.png")
    assert (tmp_path / "scene.png").stat().st_size > 10_000 and (tmp_path / "traj.png").stat().st_size > 10_000


def test_trajectory_picture_with_rank_and_score(tmp_path, pour_scene):
    end = np.eye(4)
    end[:3, 3] = [0.05, 0.0, 0.1]
    waypoints = interpolate(np.eye(4), end, np.linspace(0, 1, 20), center=pour_scene.function.centroid)
    draw_trajectory(pour_scene, waypoints, tmp_path / "ranked.png", rank=0, score=97.2, skill="pour")
    draw_trajectory(pour_scene, waypoints, tmp_path / "rank-only.png", num_shown=3, rank=2)
    assert (tmp_path / "ranked.png").stat().st_size > 10_000 and (tmp_path / "rank-only.png").stat().st_size > 10_000
    assert trajectory_title(pour_scene, "pour", 0, 97.2).splitlines() == [
        "pour, sample rank 0, score 97/100",
        "F (mug) moving relative to A (bowl)",
    ]
    assert trajectory_title(pour_scene) == "F (mug) moving relative to A (bowl)"
