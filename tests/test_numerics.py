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

AVX512 = platform.machine() == "x86_64" and "avx512f" in numerics.cpu_flags()
PROBE = (
    "import cpmlang, numpy, torch, os; from cpmlang.numerics import mode; print(mode(), torch.backends.cpu.get_cpu_capability())"
)


def _probe(**environment) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k not in numerics.PORTABLE_ENVIRONMENT and k != numerics.NATIVE_VARIABLE}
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


@pytest.mark.skipif(not AVX512 or "avx512_bf16" not in numerics.cpu_flags(), reason="needs a CPU with native bfloat16")
def test_pinned_torch_trains_bf16_configs_in_float32_as_an_avx2_machine_does():
    """The ``small`` config asks for bf16-mixed; an AVX2 machine trains it in float32, and so
    must a bfloat16 CPU whose torch is pinned to AVX2 (emulated bf16 is ~7x slower, and the
    training would differ from the AVX2 machine's under the same cache key)."""
    code = "import cpmlang; from cpmlang.training import cpu_has_bf16; print(cpu_has_bf16())"
    env = {k: v for k, v in os.environ.items() if k not in numerics.PORTABLE_ENVIRONMENT and k != numerics.NATIVE_VARIABLE}
    run = lambda **extra: subprocess.run(
        [sys.executable, "-c", code], env={**env, **extra}, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert run() == "False"
    assert run(CPMLANG_NATIVE_NUMERICS="1") == "True"


def test_a_process_too_late_to_pin_stays_native_and_so_do_its_children():
    code = (
        "import numpy, os, subprocess, sys; import cpmlang; from cpmlang.numerics import mode;"
        "child = subprocess.run([sys.executable, '-c', 'import cpmlang, numpy; from cpmlang.numerics import mode; print(mode())'],"
        " capture_output=True, text=True, check=True).stdout.strip(); print(mode(), child)"
    )
    env = {k: v for k, v in os.environ.items() if k not in numerics.PORTABLE_ENVIRONMENT and k != numerics.NATIVE_VARIABLE}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout.split()
    parent, child = out
    assert parent == child  # a worker computes as its parent does
    if AVX512:
        assert parent == "native"
