"""The probe suite (``cpmlang/bench/robustness.py``) in the default test run: every generated bad
input, fault and kill must end as a clear error (or succeed where it should), never as a
traceback, a hang, a crash or lost data. ``cpmlang bench robustness`` runs the same probes and
writes ``results/robustness.md``."""

from __future__ import annotations

import pytest

from cpmlang.bench.robustness import OUTCOMES, all_probes, run_probes

pytestmark = pytest.mark.slow  # every probe is its own process: about 3 minutes; `-m "not slow"` skips it

PROBES = all_probes()


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """Every probe, run once (two at a time), by name."""
    return {r.name: r for r in run_probes(PROBES, tmp_path_factory.mktemp("probes"), workers=2)}


def test_the_suite_covers_every_class_with_at_least_200_probes():
    kinds = {p.kind for p in PROBES}
    assert {"skill", "scene", "trajectory", "weights", "cloud", "arguments", "signals", "writers"} <= kinds
    assert len(PROBES) >= 200


@pytest.mark.parametrize("probe", PROBES, ids=[p.name for p in PROBES])
def test_probe(results, probe):
    result = results[probe.name]
    assert result.outcome in OUTCOMES
    assert result.outcome in ("ok", "clear error"), f"{result.outcome} (exit {result.status}): {result.detail}"
