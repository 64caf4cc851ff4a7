"""Portable numerics: the same floating-point results on every x86-64 machine with AVX2.

numpy, OpenBLAS (numpy's BLAS), and torch (MKL, oneDNN and ATen's own kernels) pick their SIMD
code paths from the CPU they run on. An AVX-512 path and an AVX2 path can round differently in
the last bits (a transcendental function, the order of a sum). A simulation amplifies such a bit
into another outcome now and then: on an AVX-512 machine ``data generate --task pour --num 2400``
kept 896 demonstrations where the earlier machines had kept 897, and the benchmark cache keys the data by
its contents (:func:`cpmlang.bench.cache.data_fingerprint`), so not one archived result could be
reused. Pinned to the AVX2 paths, that AVX-512 machine (an AMD EPYC) rebuilt the earlier machines'
dataset bit for bit: the same data fingerprints and split files for both tasks (2026-12-24). Pinned torch has no native bfloat16 (:func:`cpmlang.training.cpu_has_bf16`), so a
``bf16-mixed`` config trains in float32 there, as on an AVX2 machine.

:func:`pin` sets, for this process and every process it starts, the variables below. Each takes
effect only where its library has not been loaded yet, so ``import cpmlang`` calls it first thing
(the ``cpmlang`` command loads nothing before it). A variable the user has set is kept, and
``CPMLANG_NATIVE_NUMERICS=1`` turns the pinning off (each library's fastest paths; results may
then differ by machine). A process that imported numpy or torch before cpmlang is too late to
pin: it stays native and sets ``CPMLANG_NATIVE_NUMERICS=1`` for the processes it starts, so a
worker computes as its parent does. Only x86-64 machines with AVX2 are pinned: elsewhere there is no
AVX-512/AVX2 choice to make. :func:`mode` says what is in effect; ``data generate`` records it in
the dataset's manifest and refuses to extend a dataset made under the other.
"""

from __future__ import annotations

import os
import platform
import sys

__all__ = ["NATIVE_VARIABLE", "PORTABLE_ENVIRONMENT", "cpu_flags", "mode", "pin"]

NATIVE_VARIABLE = "CPMLANG_NATIVE_NUMERICS"

# What is pinned: numpy's AVX-512 targets disabled, OpenBLAS's AVX2 (Haswell) kernels, ATen's
# AVX2 kernels, MKL's and oneDNN's AVX2 code paths.
PORTABLE_ENVIRONMENT = {
    "NPY_DISABLE_CPU_FEATURES": "",  # filled by _numpy_avx512_targets(): the names depend on numpy's version
    "OPENBLAS_CORETYPE": "Haswell",
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "AVX2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
}


def _numpy_avx512_targets() -> str:
    """numpy's dispatched AVX-512 targets, by its version, read without importing it (a name
    numpy does not dispatch draws an ImportWarning)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        major, minor = (int(part) for part in version("numpy").split(".")[:2])
    except (PackageNotFoundError, ValueError):
        return ""
    if (major, minor) >= (2, 4):  # dispatch by x86-64 level: X86_V3 is AVX2, the rest AVX-512
        return "X86_V4 AVX512_ICL AVX512_SPR"
    return "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR"


def cpu_flags() -> set[str]:
    """The CPU's feature flags (Linux), or none where they cannot be read."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            return next((set(line.split(":", 1)[1].split()) for line in cpuinfo if line.startswith("flags")), set())
    except OSError:
        return set()


def _x86_64() -> bool:
    return platform.machine().lower() in ("x86_64", "amd64")


def _pinnable() -> bool:
    return _x86_64() and "avx2" in cpu_flags()


def pin() -> None:
    """Pin the AVX2 code paths for this process and its children (module docstring); a no-op
    with ``CPMLANG_NATIVE_NUMERICS=1``, off x86-64 or without AVX2."""
    if os.environ.get(NATIVE_VARIABLE, "") not in ("", "0") or not _pinnable():
        return
    if "numpy" in sys.modules or "torch" in sys.modules:
        # Too late for this process (numpy imported before cpmlang): it runs native, and so must
        # the processes it starts, or a worker's results would differ from its parent's.
        os.environ[NATIVE_VARIABLE] = "1"
        return
    for name, value in PORTABLE_ENVIRONMENT.items():
        os.environ.setdefault(name, value or _numpy_avx512_targets())


def mode() -> str:
    """``"portable"`` where numpy and OpenBLAS run their x86-64 AVX2 paths (a CPU without AVX-512
    has no others; on one with it, :func:`pin` must have run before numpy loaded), else
    ``"native"`` (any other machine, or the pinning off). The data depend on these paths, so a dataset's manifest records this."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # numpy 1.x
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    if not _x86_64():
        return "native"
    if "avx512f" not in cpu_flags():
        return "portable"
    numpy_avx512 = any(f.startswith(("AVX512", "X86_V4")) and __cpu_features__.get(f) for f in __cpu_dispatch__)
    openblas = os.environ.get("OPENBLAS_CORETYPE") == PORTABLE_ENVIRONMENT["OPENBLAS_CORETYPE"]
    return "portable" if openblas and not numpy_avx512 else "native"
