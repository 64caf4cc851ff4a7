"""``cpmlang bench keyposes``: its two trainings of tilt (the same budget, found again when done)
and its report from per-scene rows."""

import json

import numpy as np

from cpmlang.bench import keyposes
from cpmlang.geometry import keypose_path
from cpmlang.models.io import load_primitive


def _three_pose_data(root, demos: int = 12, points: int = 64):
    rng = np.random.default_rng(0)
    poses = []
    for _ in range(demos):
        start, end = np.eye(4), np.eye(4)
        start[:3, 3] = rng.uniform(-0.1, 0.1, 3)
        angle = rng.uniform(1.0, 2.0)
        end[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
        poses.append(keypose_path(np.stack([start, end]), [0.0, 0.5, 1.0]))
    ids = [f"pour-{i:06d}" for i in range(demos)]
    (root / "examples").mkdir(parents=True)
    (root / "splits").mkdir()
    np.savez(
        root / "examples" / "tilt.npz",
        anchor_points=rng.normal(0, 0.03, (demos, points, 3)).astype(np.float32),
        function_points=rng.normal(0, 0.03, (demos, points, 3)).astype(np.float32),
        poses=np.stack(poses),
        demo_ids=np.array(ids),
    )
    split = {"name": "instance", "train": ids[:8], "val": ids[8:10], "test": ids[10:]}
    (root / "splits" / "instance.json").write_text(json.dumps(split))
    return root


def test_both_tilt_models_train_alike_and_are_found_when_done(tmp_path, monkeypatch):
    data = _three_pose_data(tmp_path / "data")
    monkeypatch.setattr(keyposes, "STEPS", 2)
    done = keyposes.train_tilt_models(data, tmp_path / "models")
    assert {count: entry["steps"] for count, entry in done.items()} == {2: 2, 3: 2}
    for count in (2, 3):
        assert load_primitive(tmp_path / "models" / f"tilt-keyposes-{count}").config.num_poses == count
    weights = tmp_path / "models" / "tilt-keyposes-3" / "model.safetensors"
    before = weights.stat().st_mtime_ns
    assert keyposes.train_tilt_models(data, tmp_path / "models") == done and weights.stat().st_mtime_ns == before


def test_the_report_pairs_the_skills_per_scene():
    rows = [
        {"pour": {"scores": [50.0, 70.0], "success": [False, True], "seconds": 1.0},
         "pour_carry": {"scores": [80.0, 0.0], "success": [True, False], "seconds": 2.0}},
        {"pour": {"scores": [10.0, 30.0], "success": [False, False], "seconds": 1.0},
         "pour_carry": {"scores": [40.0, 40.0], "success": [False, False], "seconds": 2.0}},
    ]  # fmt: skip
    summary = keyposes._summary(rows)
    assert summary["pour_scores"] == 40.0 and summary["pour_carry_scores"] == 40.0
    assert summary["rank0_scores_difference"] == 30.0  # (80 - 50 + 40 - 10) / 2
    assert summary["rank0_scores_difference_verdict"] == "ahead"  # both scenes +30
    assert summary["scores_difference_verdict"] == "tie"
    data = {"samples": 2, "training": {"2": {"steps": 3, "clock_cap_bound": False, "train_seconds": 1.0, "best_val_loss": 0.5}}}
    report = keyposes._markdown(data | {"summary": summary})
    assert "+30.0 [+30.0, +30.0] (ahead)" in report and "| 2 | 3 | no | 1.0 | 0.5000 |" in report
