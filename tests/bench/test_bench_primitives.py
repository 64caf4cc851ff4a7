"""``cpmlang bench primitives``: each learned primitive sampled alone, its quality in its card."""

from __future__ import annotations

import shutil

import pytest

pytestmark = pytest.mark.slow  # trains a tiny primitive on the smoke dataset


def test_bench_primitives_measures_learned_primitives_only(smoke_data, tmp_path):
    from cpmlang.bench.primitives import run_primitives_benchmark
    from cpmlang.models.train import train_primitive
    from cpmlang.paths import shipped_primitives_dir
    from cpmlang.registry import Registry

    folder = tmp_path / "primitives"
    folder.mkdir()
    shutil.copytree(shipped_primitives_dir() / "above", folder / "above")  # analytic: no model to sample
    train_primitive(
        "contain", data_dir=smoke_data, config="tiny", max_steps=2, run_dir=tmp_path / "run", out_dir=folder / "contain"
    )
    registry = Registry.discover(folder)
    assert registry.get("above").is_trained  # analytic relations count as ready ...
    qualities = run_primitives_benchmark(smoke_data, cases=2, out_dir=tmp_path, log=None, registry=registry)
    assert list(qualities) == ["contain"]  # ... but only the learned one is measured
    card = (folder / "contain" / "README.md").read_text()
    assert "Not measured yet" not in card and "## Quality" in card
    assert "| contain |" in (tmp_path / "primitives.md").read_text()
