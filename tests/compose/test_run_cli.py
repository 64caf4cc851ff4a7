"""``cpmlang run``: a valid trajectory file from trained primitives, and each error as a clean exit 1.

The primitives here are tiny untrained models written into a temporary registry, so the test
checks the pipeline and the file contract, not the shipped weights' quality.
"""

import json
import shutil

import numpy as np
import pytest
import torch

from cpmlang.cli import main
from cpmlang.geometry import se3_exp
from cpmlang.models.config import preset
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.io import save_primitive
from cpmlang.models.sampling import DEFAULT_SAMPLER, SAMPLERS
from cpmlang.models.normalization import TangentNormalizer
from cpmlang.paths import REPO_ROOT
from cpmlang.scene import load_scene, save_scene
from cpmlang.sim import make_scene
from cpmlang.trajectory import load_trajectory


@pytest.fixture(scope="module")
def registry(tmp_path_factory):
    """A registry with the shipped specs and tiny weights for the pour primitives only."""
    root = tmp_path_factory.mktemp("primitives")
    for spec in (REPO_ROOT / "primitives").iterdir():
        (root / spec.name).mkdir()
        shutil.copy(spec / "spec.yaml", root / spec.name / "spec.yaml")
    torch.manual_seed(0)
    config = preset("tiny")
    for name in ("align", "tilt", "facing_up"):
        normalizer = TangentNormalizer.from_poses(se3_exp(0.2 * torch.randn(32, 2, 6, dtype=torch.float64)))
        save_primitive(root / name, PrimitiveDenoiser(config), normalizer, config, {"relation": name})
    return root


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("scenes")
    save_scene(make_scene("bowl", "pot", 1), folder / "bowl.npz")
    save_scene(make_scene("knife", "cup", 2), folder / "knife.npz")
    return folder


def run(capsys, monkeypatch, registry, *args):
    monkeypatch.setenv("CPMLANG_PRIMITIVES", str(registry))
    status = main(["run", *map(str, args)])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return status, captured


def test_run_writes_the_trajectory_contract(capsys, monkeypatch, registry, scenes, tmp_path):
    out = tmp_path / "traj.json"
    status, captured = run(capsys, monkeypatch, registry, REPO_ROOT / "skills/pour.cpm", "--scene", scenes / "bowl.npz",
                           "--samples", 3, "--seed", 1, "--out", out)
    assert status == 0, captured.err
    assert "dropped optional constraint facing_up" in captured.err  # a bowl has no handle
    document = json.loads(out.read_text())
    assert document["format_version"] == 1 and document["skill"] == "pour"
    assert [c["used"] for c in document["constraints"]] == [True, True, False]
    assert document["constraints"][2]["reason"] == "function object has no part 'handle'"
    default = SAMPLERS[DEFAULT_SAMPLER]
    assert document["sampler"] == {"name": DEFAULT_SAMPLER, "steps": default.steps or 200, "seed": 1}
    assert "3 samples in " in captured.out and f"({DEFAULT_SAMPLER}, {default.steps or 200} steps)" in captured.out
    trajectory = load_trajectory(out)  # the validating reader accepts it
    assert [s.rank for s in trajectory.samples] == [0, 1, 2]
    for sample in trajectory.samples:
        poses, waypoints = np.asarray(sample.poses), np.asarray(sample.waypoints)
        np.testing.assert_allclose(waypoints[0], poses[0], atol=1e-12)
        np.testing.assert_allclose(waypoints[-1], poses[1], atol=1e-12)
        rotation = poses[:, :3, :3]
        np.testing.assert_allclose(rotation @ rotation.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rotation.shape), atol=1e-9)


def test_same_seed_same_file(capsys, monkeypatch, registry, scenes, tmp_path):
    outputs = []
    for name in ("a.json", "b.json"):
        run(capsys, monkeypatch, registry, REPO_ROOT / "skills/pour.cpm", "--scene", scenes / "bowl.npz", "--samples", 2, "--out", tmp_path / name)
        outputs.append(json.loads((tmp_path / name).read_text())["samples"])
    assert outputs[0] == outputs[1]


def test_untrained_primitive_is_a_clear_error(capsys, monkeypatch, registry, scenes, tmp_path):
    status, captured = run(capsys, monkeypatch, registry, REPO_ROOT / "skills/safe_place.cpm", "--scene", scenes / "knife.npz", "--out", tmp_path / "t.json")
    assert status == 1
    assert "is not trained" in captured.err and "cpmlang train primitive" in captured.err


def test_missing_required_part_is_a_clear_error(capsys, monkeypatch, registry, scenes, tmp_path):
    # pour needs rim(F): a knife has none
    status, captured = run(capsys, monkeypatch, registry, REPO_ROOT / "skills/pour.cpm", "--scene", scenes / "knife.npz", "--out", tmp_path / "t.json")
    assert status == 1
    assert "rim" in captured.err and "pour.cpm" in captured.err


def test_invalid_scene_is_a_clear_error(capsys, monkeypatch, registry, tmp_path):
    np.savez(tmp_path / "bad.npz", anchor_points=np.zeros((3, 3), np.float32))
    status, captured = run(capsys, monkeypatch, registry, REPO_ROOT / "skills/pour.cpm", "--scene", tmp_path / "bad.npz")
    assert status == 1 and "function_points" in captured.err


def test_unknown_sampler_is_a_clear_error(capsys, monkeypatch, registry, scenes, tmp_path):
    status, captured = run(capsys, monkeypatch, registry, REPO_ROOT / "skills/pour.cpm", "--scene", scenes / "bowl.npz",
                           "--sampler", "ddmp", "--out", tmp_path / "t.json")
    assert status == 1 and "unknown sampler 'ddmp'" in captured.err and "expected one of ddim-eta, ddpm, ddim" in captured.err


def test_named_samplers_run(capsys, monkeypatch, registry, scenes, tmp_path):
    for name in ("ddpm", "dpmpp-2m"):
        status, captured = run(capsys, monkeypatch, registry, REPO_ROOT / "skills/pour.cpm", "--scene", scenes / "bowl.npz",
                               "--samples", 2, "--sampler", name, "--steps", 4, "--out", tmp_path / f"{name}.json")
        assert status == 0, captured.err
        assert json.loads((tmp_path / f"{name}.json").read_text())["sampler"] == {"name": name, "steps": 4, "seed": 0}


def test_skill_with_errors_is_a_clear_error(capsys, monkeypatch, registry, scenes, tmp_path):
    skill = tmp_path / "broken.cpm"
    skill.write_text("skill broken(F, A) {\n    algn(rim(F), rim(A))\n}\n")
    status, captured = run(capsys, monkeypatch, registry, skill, "--scene", scenes / "bowl.npz")
    assert status == 1 and "did you mean 'align'" in captured.err


def test_scene_from_another_source_with_other_point_counts(capsys, monkeypatch, registry, scenes, tmp_path):
    """A scene cpmlang did not make: fewer points, no meshes, no seeds, no categories."""
    scene = load_scene(scenes / "bowl.npz")
    keep_a = np.arange(0, len(scene.anchor.points), 7)
    keep_f = np.arange(0, len(scene.function.points), 5)
    np.savez(
        tmp_path / "foreign.npz",
        anchor_points=scene.anchor.points[keep_a], function_points=scene.function.points[keep_f],
        anchor_part_names=np.array(scene.anchor.part_names), anchor_part_masks=scene.anchor.part_masks[keep_a],
        function_part_names=np.array(scene.function.part_names), function_part_masks=scene.function.part_masks[keep_f],
    )
    status, captured = run(capsys, monkeypatch, registry, REPO_ROOT / "skills/pour_no_handle.cpm", "--scene", tmp_path / "foreign.npz",
                           "--out", tmp_path / "t.json", "--sampler", "ddpm")
    assert status == 0, captured.err
    assert json.loads((tmp_path / "t.json").read_text())["sampler"]["steps"] == 200
