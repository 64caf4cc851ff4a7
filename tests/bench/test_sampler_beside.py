"""A second sampler's table 2 beside the report's own: cells, pairing on the same cases, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpmlang.bench.experiments import Experiment
from cpmlang.bench.render import load_beside, sampler_beside_lines
from cpmlang.bench.scales import SCALES
from cpmlang.errors import CpmError

SCALE = SCALES["smoke"]  # held out: pour mug, safe_place fork


def _result(values: dict[str, float]) -> dict:
    mean = float(np.mean(list(values.values())))
    return {"score": mean, "score_std": None, "score_per_seed": [mean], "score_per_case": values}


def test_the_other_sampler_is_paired_with_this_one_on_the_same_cases():
    rng = np.random.default_rng(0)
    base = {f"0/fork-{i}": float(v) for i, v in enumerate(rng.uniform(20, 60, size=20))}
    cpm, pc_ddpm = (
        Experiment("safe_place", "category:fork", "cpm").name,
        Experiment("safe_place", "category:fork", "pc_ddpm").name,
    )
    this = {cpm: _result(base), pc_ddpm: _result({k: v - 5 for k, v in base.items()})}
    other = {cpm: _result({k: v + 10 for k, v in base.items() if k != "0/fork-0"})}  # one case not evaluated there
    lines, data = sampler_beside_lines(this, SCALE, {"sampler": "ddpm", "experiments": other, "folder": "elsewhere"})
    text = "\n".join(lines)
    assert "### Table 2 with ddpm beside ddim-4" in text and "`elsewhere`" in text
    (fork,) = [c for c in data["cells"] if c["method"] == "cpm" and c["category"] == "fork"]
    assert fork["paired"]["cases"] == 19 and fork["paired"]["difference"] == pytest.approx(10.0)
    assert fork["paired"]["verdict"] == "ahead"
    # Only the methods the other run evaluated get a row; PC-DDPM was not evaluated there.
    assert [c["method"] for c in data["cells"]] == ["cpm", "cpm"]  # pour: mug (n/a), safe_place: fork
    assert "n/a" in text
    assert sampler_beside_lines(this, SCALE, {"sampler": "ddpm", "experiments": {}, "folder": "x"}) == ([], {})


def test_a_folder_without_a_sampler_report_is_a_clear_error(tmp_path):
    with pytest.raises(CpmError, match="REPORT.json of a `bench tables --sampler"):
        load_beside(tmp_path)
    (tmp_path / "REPORT.json").write_text(json.dumps({"scale": "cpu", "experiments": {}}))
    with pytest.raises(CpmError, match="names no sampler"):
        load_beside(tmp_path)
    (tmp_path / "REPORT.json").write_text(json.dumps({"scale": "cpu", "sampler": "ddpm", "experiments": {}}))
    assert load_beside(tmp_path)["sampler"] == "ddpm"
