"""cpmlang: manipulation skills as part-to-part constraints, executed by composing diffusion models.

The Python API (each imported on first use, so ``import cpmlang`` loads no torch or simulator)::

    import cpmlang

    scene = cpmlang.make_scene("mug", "bowl", seed=0)     # or cpmlang.load_scene("scene.npz")
    result = cpmlang.run("pour", scene, samples=5)         # a shipped skill's name or a .cpm path
    trials = cpmlang.evaluate(scene, result)               # one simulated score per sample

``run``, ``evaluate`` (:mod:`cpmlang.api`), ``make_scene`` (:mod:`cpmlang.sim`), ``load_scene``,
``save_scene`` (:mod:`cpmlang.scene`), ``load_skill`` (:mod:`cpmlang.lang`) and
``load_trajectory``, ``save_trajectory`` (:mod:`cpmlang.trajectory`). File formats: docs/formats.md.

The package is laid out by architecture layer (see README, "Layout"):
``lang`` (the .cpm language), ``geometry`` (SE(3)), ``objects`` (procedural part-labelled objects),
``sim`` (PyBullet worlds, rendering, scores), ``data`` (demonstrations and training examples),
``models`` (primitive diffusion models), ``compose`` (the composed sampler), ``perception``
(part segmentation of clouds), ``bench`` (benchmark harness) and ``cli`` (the ``cpmlang`` command).
"""

from __future__ import annotations

import importlib

from cpmlang import numerics as _numerics

# Before anything loads numpy or torch: the same floating-point paths on every x86-64 machine,
# so a dataset rebuilt elsewhere matches bit for bit (cpmlang.numerics says why and how to opt out).
_numerics.pin()

__version__ = "0.1.0"

_API = {
    "run": "cpmlang.api",
    "evaluate": "cpmlang.api",
    "make_scene": "cpmlang.sim",
    "load_scene": "cpmlang.scene",
    "save_scene": "cpmlang.scene",
    "load_skill": "cpmlang.lang",
    "load_trajectory": "cpmlang.trajectory",
    "save_trajectory": "cpmlang.trajectory",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'cpmlang' has no attribute '{name}'")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once imported, a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})
