"""``cpmlang bench robot`` end to end on one case: files, summary, resume from the cache."""

import json

import pytest


@pytest.mark.slow
def test_bench_robot_writes_its_report_and_resumes(tmp_path):
    from cpmlang.bench.robot import run_robot_benchmark

    out, cache = tmp_path / "results", tmp_path / "cache"
    data = run_robot_benchmark({"pour": 1}, samples=1, out_dir=out, cache=cache)
    summary = data["tasks"]["pour"]["summary"]
    assert summary["cases"] == 1 and summary["executions"] == 1
    assert sum(summary["outcomes"].values()) == 1
    assert 0.0 <= summary["executable"] <= 1.0
    report = json.loads((out / "robot.json").read_text())
    assert (
        report["provenance"]["command"]
        == f"cpmlang bench robot --pour-cases 1 --safe-place-cases 0 --samples 1 --cache {cache} --out {out}"
    )
    assert "| pour | 1 | 1 |" in (out / "robot.md").read_text()
    assert len(list(cache.glob("pour-*.json"))) == 1
    # A rerun reads the cached case instead of executing it again.
    (cache / "pour-0000.json").write_text(
        (cache / "pour-0000.json").read_text().replace('"rank": 0', '"rank": 0, "marker": 1', 1)
    )
    again = run_robot_benchmark({"pour": 1}, samples=1, out_dir=out, cache=cache)
    assert again["tasks"]["pour"]["summary"] == summary


def test_bench_robot_command_names_only_non_default_folders():
    from cpmlang.bench.robot import DEFAULT_CACHE, _command

    cases = {"pour": 20, "safe_place": 20}
    base = "cpmlang bench robot --pour-cases 20 --safe-place-cases 20 --samples 5"
    assert _command(cases, 5, None, DEFAULT_CACHE, "friction") == base
    assert _command(cases, 5, "res", "c", "constraint") == base + " --hold constraint --cache c --out res"
