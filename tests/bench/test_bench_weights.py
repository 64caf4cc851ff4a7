"""Evaluation-only variants of the benchmark: composition weights chosen on validation
demonstrations (``bench weights``) and another sampler for the cached trainings (``--sampler``)."""

from __future__ import annotations

import json
import shutil

import pytest

from cpmlang.baselines import build_method
from cpmlang.bench.cache import Cache
from cpmlang.bench.experiments import Experiment
from cpmlang.bench.scales import SCALES
from cpmlang.bench.tables import run_tables
from cpmlang.bench.weights import CANDIDATES, WeightedCache, run_weight_study
from cpmlang.data.splits import load_split
from cpmlang.errors import CpmError
from cpmlang.tasks import load_task_skill

pytestmark = pytest.mark.slow  # runs the weight study end to end; `-m "not slow"` skips it

SCALE = SCALES["smoke"]


def test_reweighted_changes_only_the_named_relations():
    graph = load_task_skill("pour")
    changed = graph.reweighted({"facing_up": 0.5})
    assert [c.weight for c in changed.constraints] == [1.0, 1.0, 0.5]
    assert [c.weight for c in graph.constraints] == [1.0, 1.0, 1.0]
    with pytest.raises(CpmError, match="no constraint with relation 'contain'"):
        graph.reweighted({"contain": 2.0})
    with pytest.raises(CpmError, match="finite and >= 0"):
        graph.reweighted({"tilt": -1.0})


def test_only_composed_methods_take_weights():
    with pytest.raises(CpmError, match="not composed at inference"):
        build_method("transformer_bc").reweight({"align": 2.0})


def test_weight_study_chooses_on_validation_and_reuses_the_tables_cell(smoke_data, smoke_run, tmp_path):
    cache = tmp_path / "cache"
    shutil.copytree(smoke_run[0], cache)
    data = run_weight_study(
        "smoke", smoke_data, cache_dir=cache, out_dir=tmp_path, validation_cases={"safe_place": 3}, tasks=("safe_place",)
    )
    rows = data["rows"]
    assert {r["split"] for r in rows} == {"instance", "category:fork"}
    plain = Cache(cache, SCALE, smoke_data)
    for row in rows:
        assert row["chosen"] in CANDIDATES["safe_place"] and len(row["validation"]) == len(CANDIDATES["safe_place"])
        experiment = Experiment("safe_place", row["split"], "cpm")
        assert row["test_score_skill_weights"] == pytest.approx(plain.evaluated(experiment, 0)["score"])
        if not row["chosen"]:
            assert row["test_score_chosen"] == row["test_score_skill_weights"]
        # The choice saw validation demonstrations only.
        split = load_split(smoke_data, row["split"])
        for weights in CANDIDATES["safe_place"]:
            scale = SCALE.with_changes(cases={**SCALE.cases, "safe_place": 3})
            record = WeightedCache(cache, scale, smoke_data, weights=weights, part="val").evaluated(experiment, 0)
            assert record is not None and record["inputs"]["part"] == "val"
            assert {r["demo_id"] for r in record["records"]} <= set(split["val"])
    report = (tmp_path / "weights.md").read_text()
    assert "validation" in report and "No test number was used to choose" in report
    assert json.loads((tmp_path / "weights.json").read_text())["rows"] == json.loads(json.dumps(rows))


def test_another_sampler_reuses_the_trainings(smoke_data, smoke_run, tmp_path):
    cache = tmp_path / "cache"
    shutil.copytree(smoke_run[0], cache)
    only = ["safe_place/instance/cpm"]
    summary = run_tables(
        "smoke",
        data_dir=smoke_data,
        cache_dir=cache,
        out_dir=tmp_path / "out",
        only=only,
        sampler="ddim",
        sampler_steps=2,
        log=None,
    )
    assert summary["trained"] == [] and summary["evaluated"] == ["safe_place/instance/cpm@0"]
    assert "ddim-2" in (tmp_path / "out" / "REPORT.md").read_text()
    with pytest.raises(CpmError, match="unknown sampler 'euler'.*expected one of"):
        run_tables("smoke", data_dir=smoke_data, cache_dir=cache, only=only, sampler="euler", log=None)
