"""``cpmlang demo`` end to end on the shipped weights (skipped where they are not trained)."""

import re

import pytest

from cpmlang.cli import main
from cpmlang.registry import Registry


@pytest.mark.slow  # a subprocess or end to end; CI runs it, `-m "not slow"` skips it
def test_demo_runs_and_scores(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("CPMLANG_PRIMITIVES", raising=False)
    registry = Registry.discover()
    if not all(registry.get(name).is_trained for name in ("align", "tilt", "facing_up")):
        pytest.skip("the pour primitives are not trained in this checkout")
    assert main(["demo", "--out-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"score \d+/100", out)
    for name in ("scene.npz", "traj.json", "pour.png"):
        assert (tmp_path / name).stat().st_size > 0
