"""The world-sensitivity benchmark: perturbations do what they say, and a run resumes from its cache."""

import json

import numpy as np
import pytest

from cpmlang.bench import sensitivity
from cpmlang.geometry.poses import rotation_angle, transform_points


def _poses(rng):
    from scipy.spatial.transform import Rotation

    poses = np.tile(np.eye(4), (2, 1, 1))
    for pose in poses:
        pose[:3, :3] = Rotation.random(random_state=rng).as_matrix()
        pose[:3, 3] = rng.normal(size=3) * 0.1
    return poses


@pytest.mark.parametrize("seed", range(3))
def test_a_shift_moves_the_end_pose_horizontally_and_a_turn_keeps_the_centroid(seed):
    rng = np.random.default_rng(seed)
    poses, centre = _poses(rng), rng.normal(size=3) * 0.1
    moved = sensitivity.perturb_end(poses, centre, "shift_cm", 2.0, 0.3, 0.0)
    assert np.array_equal(moved[0], poses[0]) and np.allclose(moved[1][:3, :3], poses[1][:3, :3])
    step = moved[1][:3, 3] - poses[1][:3, 3]
    assert np.isclose(np.linalg.norm(step), 0.02) and step[2] == 0.0
    turned = sensitivity.perturb_end(poses, centre, "tilt_deg", 20.0, 0.0, 1.1)
    assert np.array_equal(turned[0], poses[0])
    assert np.allclose(transform_points(turned[1], centre[None]), transform_points(poses[1], centre[None]))
    assert np.isclose(np.degrees(rotation_angle(turned[1][:3, :3], poses[1][:3, :3])), 20.0)
    assert np.array_equal(sensitivity.perturb_end(poses, centre, "none", 0.0, 0.0, 0.0), poses)
    with pytest.raises(ValueError, match="unknown perturbation"):
        sensitivity.perturb_end(poses, centre, "spin", 1.0, 0.0, 0.0)


def test_a_run_scores_every_perturbation_and_resumes(tmp_path, monkeypatch):
    monkeypatch.setattr(sensitivity, "GROUPS", {("safe_place", "holders"): [("fork", "cup")]})
    data = sensitivity.run_sensitivity(tmp_path / "out", seeds=1, cache=tmp_path / "cache", log=lambda _: None)
    group = data["groups"]["safe_place/holders"]
    (case,) = group["cases"]
    assert group["kept"] == 1 and len(case["scores"]) == len(sensitivity.perturbations())
    assert case["successes"][0] and case["scores"][0] >= 70  # the expert's own trajectory succeeds
    assert [r["kind"] for r in group["rows"]] == [k for k, _ in sensitivity.perturbations()]
    assert group["rows"][0]["drop"] == 0.0
    report = (tmp_path / "out" / "world-sensitivity.md").read_text()
    assert "moved 4 cm" in report and "turned 40 deg" in report
    # Resume: the cached case is read back, not simulated again.
    cached = tmp_path / "cache" / "safe_place-fork-cup-0.json"
    saved = json.loads(cached.read_text())
    saved["scores"] = [50.0] * len(saved["scores"])
    cached.write_text(json.dumps(saved))
    monkeypatch.setattr(sensitivity, "run_case", lambda *a: pytest.fail("simulated a cached case"))
    again = sensitivity.run_sensitivity(tmp_path / "out", seeds=1, cache=tmp_path / "cache", log=lambda _: None)
    assert again["groups"]["safe_place/holders"]["rows"][0]["score"] == 50.0
