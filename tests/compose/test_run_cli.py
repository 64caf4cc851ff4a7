"""``cpmlang run``: a valid trajectory file from trained primitives, and each error as a clean exit 1.

The primitives here are tiny untrained models written into a temporary registry, so the test
checks the pipeline and the file contract, not the shipped weights' quality.
"""

import hashlib
import json
import re
import shutil

import numpy as np
import pytest
import torch

import cpmlang
from cpmlang.cli import main
from cpmlang.compose.pipeline import primitive_provenance
from cpmlang.geometry import se3_exp
from cpmlang.models.config import preset
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.io import load_primitive, save_primitive
from cpmlang.models.normalization import TangentNormalizer
from cpmlang.models.sampling import DEFAULT_SAMPLER, SAMPLERS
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
    status, captured = run(
        capsys,
        monkeypatch,
        registry,
        REPO_ROOT / "skills/pour.cpm",
        "--scene",
        scenes / "bowl.npz",
        "--samples",
        3,
        "--seed",
        1,
        "--out",
        out,
    )
    assert status == 0, captured.err
    assert "dropped optional constraint facing_up" in captured.err  # a bowl has no handle
    document = json.loads(out.read_text())
    assert document["format_version"] == 2 and document["skill"] == "pour"
    assert document["cpmlang_version"] == cpmlang.__version__
    # provenance: the primitives the run used (facing_up was dropped), their weights' sha256
    assert [p["name"] for p in document["primitives"]] == ["align", "tilt"]
    for entry in document["primitives"]:
        folder = registry / entry["name"]
        assert entry["directory"] == str(folder.resolve())
        assert entry["sha256"] == json.loads((folder / "config.json").read_text())["weights"]["sha256"]
        assert entry["sha256"] == hashlib.sha256((folder / "model.safetensors").read_bytes()).hexdigest()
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


def test_provenance_without_a_recorded_hash_hashes_the_weights_file(registry):
    primitive = load_primitive(registry / "align")
    expected = hashlib.sha256((registry / "align" / "model.safetensors").read_bytes()).hexdigest()
    assert primitive_provenance(primitive)["sha256"] == expected
    primitive.info = {k: v for k, v in primitive.info.items() if k != "weights"}  # a config without it
    assert primitive_provenance(primitive) == {
        "name": "align",
        "sha256": expected,
        "directory": str((registry / "align").resolve()),
    }


def test_same_seed_same_file(capsys, monkeypatch, registry, scenes, tmp_path):
    outputs = []
    for name in ("a.json", "b.json"):
        run(
            capsys,
            monkeypatch,
            registry,
            REPO_ROOT / "skills/pour.cpm",
            "--scene",
            scenes / "bowl.npz",
            "--samples",
            2,
            "--out",
            tmp_path / name,
        )
        outputs.append(json.loads((tmp_path / name).read_text())["samples"])
    assert outputs[0] == outputs[1]


def test_untrained_primitive_is_a_clear_error(capsys, monkeypatch, registry, scenes, tmp_path):
    status, captured = run(
        capsys,
        monkeypatch,
        registry,
        REPO_ROOT / "skills/safe_place.cpm",
        "--scene",
        scenes / "knife.npz",
        "--out",
        tmp_path / "t.json",
    )
    assert status == 1
    assert "is not trained" in captured.err and "cpmlang train primitive" in captured.err


def test_missing_required_part_is_a_clear_error(capsys, monkeypatch, registry, scenes, tmp_path):
    # pour needs rim(F): a knife has none
    status, captured = run(
        capsys,
        monkeypatch,
        registry,
        REPO_ROOT / "skills/pour.cpm",
        "--scene",
        scenes / "knife.npz",
        "--out",
        tmp_path / "t.json",
    )
    assert status == 1
    assert "rim" in captured.err and "pour.cpm" in captured.err


def test_invalid_scene_is_a_clear_error(capsys, monkeypatch, registry, tmp_path):
    np.savez(tmp_path / "bad.npz", anchor_points=np.zeros((3, 3), np.float32))
    status, captured = run(capsys, monkeypatch, registry, REPO_ROOT / "skills/pour.cpm", "--scene", tmp_path / "bad.npz")
    assert status == 1 and "function_points" in captured.err


def test_unknown_sampler_is_a_clear_error(capsys, monkeypatch, registry, scenes, tmp_path):
    status, captured = run(
        capsys,
        monkeypatch,
        registry,
        REPO_ROOT / "skills/pour.cpm",
        "--scene",
        scenes / "bowl.npz",
        "--sampler",
        "ddmp",
        "--out",
        tmp_path / "t.json",
    )
    assert (
        status == 1
        and "unknown sampler 'ddmp'" in captured.err
        and "expected one of ddpm-fast, ddpm, ddpm-clip, ddim-eta, ddim" in captured.err
    )


def test_named_samplers_run(capsys, monkeypatch, registry, scenes, tmp_path):
    for name in ("ddpm", "dpmpp-2m"):
        status, captured = run(
            capsys,
            monkeypatch,
            registry,
            REPO_ROOT / "skills/pour.cpm",
            "--scene",
            scenes / "bowl.npz",
            "--samples",
            2,
            "--sampler",
            name,
            "--steps",
            4,
            "--out",
            tmp_path / f"{name}.json",
        )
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
        anchor_points=scene.anchor.points[keep_a],
        function_points=scene.function.points[keep_f],
        anchor_part_names=np.array(scene.anchor.part_names),
        anchor_part_masks=scene.anchor.part_masks[keep_a],
        function_part_names=np.array(scene.function.part_names),
        function_part_masks=scene.function.part_masks[keep_f],
    )
    status, captured = run(
        capsys,
        monkeypatch,
        registry,
        REPO_ROOT / "skills/pour_no_handle.cpm",
        "--scene",
        tmp_path / "foreign.npz",
        "--out",
        tmp_path / "t.json",
        "--sampler",
        "ddpm",
    )
    assert status == 0, captured.err
    assert json.loads((tmp_path / "t.json").read_text())["sampler"]["steps"] == 200


def _segmenter_without(tmp_path, part):
    """A tiny segmenter folder that never predicts ``part`` (its logit bias is -1000)."""
    from cpmlang.perception.segmenter import PartSegmenter, SegmenterConfig, save_segmenter

    torch.manual_seed(0)
    model = PartSegmenter(SegmenterConfig(num_points=128, neighbours=8, edge_widths=(16,), global_width=16, head_widths=(16,)))
    with torch.no_grad():
        final = model.head[-1]
        final.weight.zero_()
        final.bias.fill_(5.0)  # every other part on every point
        final.bias[model.config.part_names.index(part)] = -1000.0
    save_segmenter(model, tmp_path / f"no-{part}", "# test segmenter\n")
    return tmp_path / f"no-{part}"


def _unlabelled(scene_path, out):
    scene = load_scene(scene_path)
    np.savez(out, anchor_points=scene.anchor.points, function_points=scene.function.points)
    return out


def test_a_part_the_segmenter_did_not_find_names_the_part_and_the_object(capsys, monkeypatch, registry, scenes, tmp_path):
    segmenter = _segmenter_without(tmp_path, "head")
    unlabelled = _unlabelled(scenes / "knife.npz", tmp_path / "knife-unlabelled.npz")
    status, captured = run(
        capsys,
        monkeypatch,
        registry,
        REPO_ROOT / "skills/safe_place.cpm",
        "--scene",
        unlabelled,
        "--segmenter",
        segmenter,
        "--out",
        tmp_path / "t.json",
    )
    assert status == 1
    assert "function object has no part 'head'" in captured.err
    assert "the part masks are the segmenter's" in captured.err
    assert "function object F:" in captured.out and "parts (points, mean confidence):" in captured.out  # what it did find


def test_save_scene_round_trips_the_segmented_scene(capsys, monkeypatch, registry, scenes, tmp_path):
    segmenter = _segmenter_without(tmp_path, "tip")
    unlabelled = _unlabelled(scenes / "bowl.npz", tmp_path / "bowl-unlabelled.npz")
    status, captured = run(
        capsys,
        monkeypatch,
        registry,
        REPO_ROOT / "skills/pour.cpm",
        "--scene",
        unlabelled,
        "--segmenter",
        segmenter,
        "--samples",
        2,
        "--save-scene",
        tmp_path / "seen.npz",
        "--out",
        tmp_path / "t.json",
    )
    assert status == 0, captured.err
    seen = load_scene(tmp_path / "seen.npz")
    original = load_scene(scenes / "bowl.npz")
    np.testing.assert_array_equal(seen.function.points, original.function.points)
    assert "tip" not in seen.function.part_names and "rim" in seen.function.part_names
    assert seen.function.part_masks.shape == (len(seen.function.points), len(seen.function.part_names))


@pytest.mark.slow  # end to end; CI runs it, `-m "not slow"` skips it
def test_a_raw_table_cloud_made_from_a_scene_runs_and_scores(capsys, monkeypatch, registry, tmp_path):
    """`scene make --raw` -> `run --cloud --save-scene` -> `eval` against the original scene."""
    segmenter = _segmenter_without(tmp_path, "tip")
    assert (
        main(
            [
                "scene",
                "make",
                "--function",
                "mug",
                "--anchor",
                "bowl",
                "--seed",
                "4",
                "-o",
                str(tmp_path / "s.npz"),
                "--raw",
                str(tmp_path / "table.ply"),
            ]
        )
        == 0
    )
    status, captured = run(
        capsys,
        monkeypatch,
        registry,
        REPO_ROOT / "skills/pour.cpm",
        "--cloud",
        tmp_path / "table.ply",
        "--segmenter",
        segmenter,
        "--samples",
        2,
        "--save-scene",
        tmp_path / "seen.npz",
        "--out",
        tmp_path / "t.json",
    )
    assert status == 0, captured.err
    assert "segmented" in captured.out and "anchor A:" in captured.out
    original, seen = load_scene(tmp_path / "s.npz"), load_scene(tmp_path / "seen.npz")
    # the cloud's objects are the scene's objects (the table removed, voxels merged)
    assert np.linalg.norm(seen.function.centroid - original.function.centroid) < 0.01
    assert np.linalg.norm(seen.anchor.centroid - original.anchor.centroid) < 0.01
    assert main(["eval", "--scene", str(tmp_path / "s.npz"), "--traj", str(tmp_path / "t.json"), "--json"]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert scores["task"] == "pour" and len(scores["samples"]) == 2


@pytest.mark.slow  # renders a three-object scene
def test_a_three_object_skill_runs_records_its_analytic_constraint_and_explains(capsys, monkeypatch, registry, tmp_path):
    scene = tmp_path / "three.npz"
    save_scene(make_scene("mug", "bowl", 3, obstacle="wine_glass"), scene)
    out, picture = tmp_path / "traj.json", tmp_path / "explain.png"
    status, captured = run(
        capsys,
        monkeypatch,
        registry,
        REPO_ROOT / "skills/pour_past.cpm",
        "--scene",
        scene,
        "--samples",
        2,
        "--out",
        out,
        "--explain",
        picture,
    )
    assert status == 0, captured.err
    clear = json.loads(out.read_text())["constraints"][-1]
    assert clear == {
        "relation": "clear", "function_part": "*", "anchor_part": "*", "weight": 1.0, "used": True,
        "kind": "analytic", "object_role": "B", "phase": "path", "options": {"margin": 0.02},
    }  # fmt: skip
    assert picture.stat().st_size > 0 and len(load_trajectory(out).samples) == 2
    assert re.search(r"^clear: [0-2] of 2 samples keep it", captured.out, re.M), captured.out
    two = tmp_path / "two.npz"
    save_scene(make_scene("mug", "bowl", 3), two)
    status, captured = run(
        capsys, monkeypatch, registry, REPO_ROOT / "skills/pour_past.cpm", "--scene", two, "--out", tmp_path / "t2.json"
    )
    assert status == 1 and "the scene has no object for role 'B'" in captured.err


def test_a_three_pose_skill_of_two_pose_primitives_keeps_their_start_and_end(capsys, monkeypatch, registry, scenes, tmp_path):
    files = {}
    for skill in ("pour", "pour_carry"):
        files[skill] = tmp_path / f"{skill}.json"
        args = [REPO_ROOT / f"skills/{skill}.cpm", "--scene", scenes / "bowl.npz", "--samples", 3, "--seed", 2]
        status, captured = run(capsys, monkeypatch, registry, *args, "--out", files[skill])
        assert status == 0, captured.err
    two, three = load_trajectory(files["pour"]), load_trajectory(files["pour_carry"])
    for plain, carried in zip(two.samples, three.samples):
        poses = np.asarray(carried.poses)
        assert poses.shape == (3, 4, 4) and len(carried.waypoints) == 39
        np.testing.assert_array_equal(poses[[0, 2]], plain.poses)  # the same samples, in the same order
        np.testing.assert_allclose(np.asarray(carried.waypoints)[19], poses[1], atol=1e-12)  # the middle is a waypoint
