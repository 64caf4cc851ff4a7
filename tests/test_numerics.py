"""Portable numerics (cpmlang.numerics): pinned on import, recorded in a dataset's manifest."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

from cpmlang import numerics
from cpmlang.data.shards import start_or_resume
from cpmlang.errors import CpmError

AVX512 = platform.machine() == "x86_64" and "avx512f" in numerics._cpu_flags()
PROBE = (
    "import cpmlang, numpy, torch, os; from cpmlang.numerics import mode; print(mode(), torch.backends.cpu.get_cpu_capability())"
)


def _probe(**environment) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k not in numerics.PORTABLE_ENVIRONMENT}
    env.update(environment)
    return subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True).stdout.split()


@pytest.mark.skipif(not AVX512, reason="the choice exists only on an x86-64 CPU with AVX-512")
def test_importing_cpmlang_first_pins_numpy_and_torch_to_their_avx2_paths():
    assert _probe() == ["portable", "AVX2"]
    # Opted out: each library's fastest paths, and the manifest would say so.
    native = _probe(CPMLANG_NATIVE_NUMERICS="1")
    assert native[0] == "native" and native[1] != "AVX2"


def test_a_dataset_is_not_extended_under_other_numerics(tmp_path, monkeypatch):
    manifest = {"task": "pour", "shard_size": 20, "base_seed": 0, "format_version": 1}
    monkeypatch.setattr(numerics, "mode", lambda: "native")
    start_or_resume(tmp_path, manifest, "dataset")
    assert json.loads((tmp_path / "manifest.json").read_text())["numerics"] == "native"
    start_or_resume(tmp_path, manifest, "dataset")  # the same numerics: resumed
    monkeypatch.setattr(numerics, "mode", lambda: "portable")
    with pytest.raises(
        CpmError, match=r"manifest.json: the existing dataset was made with native numerics.*set CPMLANG_NATIVE_NUMERICS=1"
    ):
        start_or_resume(tmp_path, manifest, "dataset")
    # A manifest written before numerics were recorded is resumed under either.
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    start_or_resume(tmp_path, manifest, "dataset")
