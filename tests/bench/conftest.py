"""Fixtures of the benchmark tests: one small simulated dataset and one smoke run per session.

Everything is tiny (the ``smoke`` scale: the ``tiny`` config, 20 training steps, 2-4 test
cases x 2 samples) so the whole harness runs for real on a loaded 2-core CPU in a few minutes.
"""

from __future__ import annotations

import time

import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def smoke_data(tmp_path_factory):
    """The smoke scale's dataset (18 pour + 18 safe_place candidates), simulated once."""
    from cpmlang.bench.scales import SCALES
    from cpmlang.bench.tables import ensure_smoke_data

    return ensure_smoke_data(tmp_path_factory.mktemp("bench-data"), SCALES["smoke"].generate)


@pytest.fixture(scope="session")
def smoke_run(smoke_data, tmp_path_factory):
    """The full smoke scale, run once: (cache folder, results folder, summary, seconds)."""
    from cpmlang.bench.tables import run_tables

    cache, out = tmp_path_factory.mktemp("bench-cache"), tmp_path_factory.mktemp("bench-out")
    start = time.perf_counter()
    summary = run_tables("smoke", data_dir=smoke_data, out_dir=out, cache_dir=cache, log=None)
    return cache, out, summary, time.perf_counter() - start
