"""The one interface every compared method implements, and the registry of methods by name.

CPM itself, its ablations, its single primitives and the paper's baselines are all
:class:`PoseModel` subclasses, so the benchmark harness treats them alike: each trains from the
same dataset folder and split file, saves its artifacts into a folder the harness chooses, and
samples world-frame key poses (K, 2, 4, 4) (docs/formats.md, Conventions) that the same simulator scores.

Usage::

    method = build_method("pc_ddpm", sampler="ddim", sampler_steps=20)
    artifacts = method.train("data", "category:mug", "pour", preset("small"), "runs/x", max_steps=1000)
    method.load(artifacts)              # train() leaves the method loaded too
    poses = method.sample(scene, num_samples=5, seed=0)

Names are the words users type (``cpmlang bench tables --only 'pour/*/pc_ddpm'``). A name may
carry a parameter after a colon: ``primitive:align`` is the primitive ``align`` alone. Built-in
methods are imported only when used (unified-planning's ``engines/factory.py`` pattern), so
listing names never imports torch; third-party methods register with :func:`register_method`.
"""

from __future__ import annotations

import importlib
import json
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from cpmlang.errors import CpmError, did_you_mean
from cpmlang.files import atomic_write_text

__all__ = ["METHOD_INFO", "PoseModel", "build_method", "method_class", "method_names", "register_method"]

METHOD_INFO = "method.json"

# name -> "module:Class", imported on first use.
_BUILTIN: dict[str, str] = {
    "cpm": "cpmlang.baselines.cpm:CPM",
    "primitive": "cpmlang.baselines.cpm:SinglePrimitive",
    "cpm_direct_sum": "cpmlang.baselines.cpm:DirectSumCPM",
    "cpm_6d": "cpmlang.baselines.cpm_6d:CPM6D",
    "cpm_object_frames": "cpmlang.baselines.cpm_6d:CPMObjectFrames",
    "cpm_train_composed": "cpmlang.baselines.train_composed:TrainComposedCPM",
    "pc_ddpm": "cpmlang.baselines.pc_ddpm:PCDDPM",
    "part_aware_pc_ddpm": "cpmlang.baselines.pc_ddpm:PartAwarePCDDPM",
    "transformer_bc": "cpmlang.baselines.transformer_bc:TransformerBC",
    "taxpose": "cpmlang.baselines.taxpose:TaxPose",
    "replay": "cpmlang.baselines.replay:Replay",
    "average_pose": "cpmlang.baselines.average_pose:AveragePose",
}
_REGISTERED: dict[str, type[PoseModel]] = {}


class PoseModel(ABC):
    """A method that predicts the two key poses of a task from a scene.

    Class attributes:
        name: the registered name.
        display_name: how the report's tables print it.
        parametrised: whether the name takes a parameter (``primitive:<relation>``).
        trains_as: another method whose trained artifacts this one uses (``primitive:*`` reuses
            ``cpm``'s primitives), so the harness trains and caches them once.
        code_version: bump when a change to the method's code should invalidate cached models.

    Args:
        sampler: ``ddpm`` or ``ddim`` for the diffusion methods (ignored by the others).
        sampler_steps: denoising steps (``None``: all of them for DDPM, 20 for DDIM).
        parameter: the part of the name after the colon, for parametrised methods.
    """

    name: ClassVar[str] = ""
    display_name: ClassVar[str] = ""
    parametrised: ClassVar[bool] = False
    trains_as: ClassVar[str | None] = None
    code_version: ClassVar[int] = 1

    def __init__(self, sampler: str = "ddim", sampler_steps: int | None = None, parameter: str | None = None) -> None:
        if self.parametrised and not parameter:
            raise CpmError(f"method '{self.name}' needs a parameter: write {self.name}:<{self.parameter_name()}>")
        if not self.parametrised and parameter:
            raise CpmError(f"method '{self.name}' takes no parameter (got '{self.name}:{parameter}')")
        self.sampler = sampler
        self.sampler_steps = sampler_steps
        self.parameter = parameter
        self.task: str | None = None

    @classmethod
    def parameter_name(cls) -> str:
        return "parameter"

    @property
    def full_name(self) -> str:
        """The name with its parameter (``primitive:align``)."""
        return f"{self.name}:{self.parameter}" if self.parameter else self.name

    @property
    def label(self) -> str:
        """The row label of the report's tables."""
        return self.display_name or self.full_name

    # -- the interface ---------------------------------------------------------------------------

    @abstractmethod
    def train(
        self,
        data_dir: str | Path,
        split: str,
        task: str,
        config,
        run_dir: str | Path,
        *,
        max_steps: int | None = None,
        max_time: str | None = None,
    ) -> Path:
        """Train on the split's training demonstrations of ``task`` and save the artifacts.

        Args:
            data_dir: the dataset folder (demonstration shards, ``examples/``, ``splits/``).
            split: ``instance`` or ``category:<name>``.
            task: ``pour`` or ``safe_place`` (the skill ``skills/<task>.cpm``).
            config: a :class:`~cpmlang.models.config.ModelConfig` (every network's sizes and
                optimiser settings).
            run_dir: the experiment's folder; artifacts go to ``run_dir/artifacts``, logs beside.
            max_steps, max_time: the training budget per network (``None``: the config's rule).

        Returns:
            The artifacts folder (holding ``method.json``), already loaded for sampling.
        """

    @abstractmethod
    def load(self, artifacts: str | Path) -> PoseModel:
        """Restore a trained method from its artifacts folder; returns ``self``."""

    @abstractmethod
    def sample(self, scene, num_samples: int, seed: int) -> np.ndarray:
        """World-frame key poses (K, 2, 4, 4) float64 for ``scene`` (a :class:`cpmlang.scene.Scene`)."""

    def applicable(self, scene) -> bool:
        """Whether the method can be asked about this scene (a single primitive needs its parts)."""
        return True

    def reweight(self, weights: dict[str, float]) -> PoseModel:
        """Change the composition weights of a loaded method (``{"facing_up": 0.5}``); returns
        ``self``. Only methods composed at inference have weights."""
        raise CpmError(f"method '{self.full_name}' is not composed at inference, so it has no composition weights")

    # -- helpers for subclasses ------------------------------------------------------------------

    def write_info(self, artifacts: Path, task: str, split: str, config, **extra: Any) -> None:
        """Write ``method.json``: what a later :meth:`load` needs besides the weights."""
        self.task = task
        info = {"method": self.name, "task": task, "split": split, "config": config.to_dict(), **extra}
        atomic_write_text(Path(artifacts) / METHOD_INFO, json.dumps(info, indent=2) + "\n")

    def read_info(self, artifacts: str | Path) -> dict:
        path = Path(artifacts) / METHOD_INFO
        if not path.is_file():
            raise CpmError(f"{path}: missing; {artifacts} is not a trained method's artifacts folder")
        info = json.loads(path.read_text())
        self.task = info["task"]
        return info


# -- the registry --------------------------------------------------------------------------------


def register_method(name: str) -> Callable[[type[PoseModel]], type[PoseModel]]:
    """Class decorator registering a :class:`PoseModel` under ``name`` (third-party methods)."""

    def wrap(cls: type[PoseModel]) -> type[PoseModel]:
        if name in _REGISTERED or name in _BUILTIN:
            raise ValueError(f"method {name!r} registered twice")
        cls.name = name
        _REGISTERED[name] = cls
        return cls

    return wrap


def method_names() -> list[str]:
    """Every registered base name (parametrised ones shown as ``primitive:<relation>``)."""
    return sorted(set(_BUILTIN) | set(_REGISTERED))


def _split_name(name: str) -> tuple[str, str | None]:
    base, _, parameter = name.partition(":")
    return base.strip(), (parameter.strip() or None)


def method_class(name: str) -> type[PoseModel]:
    """The class registered under ``name`` (its base name, before any ``:parameter``).

    Raises:
        CpmError: an unknown name, with the closest known one or the list of names.
    """
    base, _ = _split_name(name)
    if base in _REGISTERED:
        return _REGISTERED[base]
    if base not in _BUILTIN:
        raise CpmError(f"unknown method {name!r}; {did_you_mean(base, method_names(), what='known methods')}")
    module_name, class_name = _BUILTIN[base].split(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    assert cls.name == base, f"{_BUILTIN[base]} must declare name = {base!r}"
    return cls


def build_method(name: str, **options: Any) -> PoseModel:
    """An instance of the method ``name`` (``pc_ddpm``, ``primitive:align``, ...).

    Args:
        name: the method's name, with its parameter after a colon where it takes one.
        options: constructor options (``sampler``, ``sampler_steps``).
    """
    _, parameter = _split_name(name)
    return method_class(name)(parameter=parameter, **options)
