"""The world's gates: the references are scored for real and the verdict follows the numbers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpmlang.baselines.average_pose import mean_pose

pytestmark = pytest.mark.slow  # simulates the smoke dataset and scores its pour cases


def test_mean_pose_of_rigid_poses():
    from scipy.spatial.transform import Rotation

    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, :3, :3] = Rotation.from_euler("z", [[-20], [0], [20]], degrees=True).as_matrix()
    poses[:, :3, 3] = [[0, 0, 0], [1, 0, 0], [2, 3, 0]]
    mean = mean_pose(poses)
    np.testing.assert_allclose(mean[:3, :3], np.eye(3), atol=1e-12)  # symmetric turns cancel
    np.testing.assert_allclose(mean[:3, 3], [1, 1, 0])


def test_gates_score_the_references_and_report_them(smoke_data, tmp_path):
    from cpmlang.bench.gates import GateFailure, check_gates, run_gates
    from cpmlang.data.generate import load_demonstrations

    data = run_gates(smoke_data, tmp_path, cases=2, samples=2)
    rows = {split: row for split, row in data["splits"].items() if row["cases"]}
    assert rows, data
    stored = {d.demo_id: d.score for d in load_demonstrations(smoke_data, "pour")}
    assert min(stored.values()) >= 70  # only successes are kept ...
    for row in rows.values():
        assert 0 <= row["replay"] <= 100 and 0 <= row["average_pose"] <= 100
        assert row["expert"] >= 70  # ... and the scorer, deterministic, still rewards them
    assert data["passed"] == (not data["failures"])
    assert sum(e["cases"] for e in data["by_anchor"].values()) == sum(row["cases"] for row in rows.values())
    for row in rows.values():  # every case is narrow or wide
        assert row["narrow"]["cases"] + row["wide"]["cases"] == row["cases"]
    for split, row in rows.items():  # the verdict follows the numbers of all cases
        assert (f"{split}: replay scores" in " ".join(data["failures"])) == (row["replay"] > 20)
    report = (tmp_path / "gates.md").read_text()
    assert "Narrow openings:" in report and "Wide openings:" in report
    assert "| split | cases | replay | average pose | expert |" in report
    assert json.loads((tmp_path / "gates.json").read_text())["splits"].keys() == data["splits"].keys()
    if not data["passed"]:  # a dozen candidates rarely pass; the failure names the numbers
        with pytest.raises(GateFailure, match="fails its gates"):
            check_gates(smoke_data, tmp_path, cases=2, samples=2)


def test_an_opening_is_narrow_when_no_wider_than_the_pourers():
    from types import SimpleNamespace

    from cpmlang.tasks.pour import opening_is_narrow

    cup, mug, pot = (SimpleNamespace(info={"inner_radius_top": r}) for r in (0.03, 0.04, 0.11))
    assert opening_is_narrow(cup, mug) and opening_is_narrow(mug, mug)
    assert not opening_is_narrow(pot, mug)


def test_data_report_splits_pour_into_narrow_and_wide_openings(smoke_data, tmp_path):
    from cpmlang.bench.demonstrations import pour_openings, run_data_benchmark

    openings = pour_openings(smoke_data)
    assert openings["candidates"] == 18 and 0 < openings["narrow_share"] < 1
    assert sum(row["simulated"] for row in openings["anchors"].values()) == 18
    assert "Pour into narrow openings" in run_data_benchmark(smoke_data, tmp_path)


def test_tables_stop_at_failing_gates_unless_told_not_to(smoke_data, tmp_path):
    from cpmlang.bench.gates import GateFailure
    from cpmlang.bench.scales import SCALES
    from cpmlang.bench.tables import run_tables

    gated = SCALES["smoke"].with_changes(gates=True)
    options = dict(data_dir=smoke_data, out_dir=tmp_path / "out", cache_dir=tmp_path / "cache", only=["pour/category:mug/replay"])
    messages = []
    with pytest.raises(GateFailure, match="fails its gates"):
        run_tables(gated, log=messages.append, **options)
    assert (tmp_path / "out" / "gates.md").is_file() and not (tmp_path / "out" / "REPORT.md").exists()
    summary = run_tables(gated, log=messages.append, gates=False, **options)
    assert summary["evaluated"] and any("gates skipped" in m for m in messages)
