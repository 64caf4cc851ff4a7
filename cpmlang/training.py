"""The Lightning pieces every training of cpmlang shares: primitives, baselines and the segmenter.

At the package's top level, beside :mod:`cpmlang.files`, because three layers that may not import
one another (:mod:`cpmlang.models.train`, :mod:`cpmlang.baselines.training`,
:mod:`cpmlang.perception.training`) build their Trainers here:

* :func:`build_trainer`: the one Trainer builder (accelerator, quiet defaults, CSV logs);
* :class:`BestWeights`: the weights at the lowest validation loss, the export rule of all three;
* :func:`quiet_lightning`: the logging and warnings set-up of a training run;
* :func:`parse_max_time` and :func:`format_duration`: ``--max-time`` values;
* :func:`trainer_accelerator`: which accelerator training uses;
* resuming safely: :func:`load_checkpoint_safely` and :class:`SafeCheckpointIO` (tensors and
  plain values only, never an arbitrary pickle), :class:`FinalCheckpoint`.

Length (~340 lines, a little over the project's ~300): the safe resume moved here from
:mod:`cpmlang.models.train` when the baselines' trainings became resumable, since the three
training layers may not import one another and both need one implementation of it.
"""

from __future__ import annotations

import datetime as dt
import inspect
import logging
import os
import pickle
import re
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO

from cpmlang.errors import CpmError

__all__ = [
    "build_trainer",
    "BestWeights",
    "quiet_lightning",
    "parse_max_time",
    "format_duration",
    "trainer_accelerator",
    "load_checkpoint_safely",
    "SafeCheckpointIO",
    "FinalCheckpoint",
    "fit_accepts_weights_only",
    "checkpoint_mismatch",
    "LAST_CHECKPOINT",
    "ACCELERATOR_VARIABLE",
    "ACCELERATORS",
]

ACCELERATOR_VARIABLE = "CPMLANG_ACCELERATOR"
ACCELERATORS = ("cpu", "gpu", "cuda", "mps", "auto")


def trainer_accelerator(requested: str | None = None) -> str:
    """Lightning's ``accelerator`` for every training of cpmlang (primitives, baselines, segmenter).

    ``cpu`` unless the environment variable ``CPMLANG_ACCELERATOR`` says otherwise (``gpu`` or
    ``auto`` on a GPU machine, for the ``paper`` scale). CPU is the default so that a machine
    with a GPU reproduces the committed CPU numbers unless asked. Exported weights are always
    moved to the CPU, and sampling runs on the CPU. ``requested`` (``--accelerator``) wins over
    the variable.
    """
    value = (requested or os.environ.get(ACCELERATOR_VARIABLE, "cpu")).strip() or "cpu"
    if value not in ACCELERATORS:
        source = "--accelerator" if requested else ACCELERATOR_VARIABLE
        raise CpmError(f"{source}={value!r}: expected one of {', '.join(ACCELERATORS)}")
    return value


def parse_max_time(text: str | None) -> dt.timedelta | None:
    """``DD:HH:MM:SS``, ``HH:MM:SS``, a number of minutes (``15``, ``2.5``) or ``90s``/``10m``/``2h``."""
    if text is None:
        return None
    text = str(text).strip()
    try:
        if re.fullmatch(r"\d+(\.\d+)?", text):
            return dt.timedelta(minutes=float(text))
        match = re.fullmatch(r"(\d+(?:\.\d+)?)\s*([smhd])", text)
        if match:
            unit = {"s": "seconds", "m": "minutes", "h": "hours", "d": "days"}[match.group(2)]
            return dt.timedelta(**{unit: float(match.group(1))})
        parts = [int(p) for p in text.split(":")]
        if len(parts) in (3, 4):
            d, h, m, s = ([0] + parts)[-4:]
            return dt.timedelta(days=d, hours=h, minutes=m, seconds=s)
    except ValueError:
        pass
    raise CpmError(f"--max-time {text!r}: expected DD:HH:MM:SS, HH:MM:SS, minutes (e.g. 15) or 90s/10m/2h")


def format_duration(delta: dt.timedelta) -> str:
    """``DD:HH:MM:SS``, Lightning's own format for ``max_time``."""
    seconds = int(round(delta.total_seconds()))
    return f"{seconds // 86400:02d}:{seconds // 3600 % 24:02d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


def quiet_lightning() -> None:
    """Silence what only adds noise to training logs: Lightning's info lines ("GPU available:
    False", the litmodels/litlogger tips) and warnings that are expected here (CPU data loading
    in-process, short epochs)."""
    logging.getLogger("lightning.pytorch.utilities.rank_zero").setLevel(logging.WARNING)
    logging.getLogger("lightning.fabric.utilities.rank_zero").setLevel(logging.WARNING)
    for pattern in (
        r".*does not have many workers.*",
        r".*The number of training batches .* is smaller than the logging interval.*",
        r".*Checkpoint directory .* exists and is not empty.*",
        r".*is supported for historical reasons but its usage is discouraged.*",
        r".*that has `shuffle=True`, it is strongly recommended.*",
        r".*isinstance\(treespec, LeafSpec\)` is deprecated.*",
    ):
        warnings.filterwarnings("ignore", message=pattern)


class BestWeights(pl.Callback):
    """Keeps a copy of the weights at the lowest ``val_loss`` seen (also across ``--resume``,
    through the checkpoint's callback state).

    Args:
        attribute: the submodule whose weights are kept (``"denoiser"`` for a primitive), or
            None for the whole LightningModule.
    """

    def __init__(self, attribute: str | None = None) -> None:
        self.attribute = attribute
        self.best: float | None = None
        self.best_step: int | None = None
        self.weights: dict[str, torch.Tensor] | None = None
        self.last_val: float | None = None
        self.history: list[tuple[int, float]] = []  # (step, val_loss) of every validation

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.sanity_checking or "val_loss" not in trainer.callback_metrics:
            return
        value = float(trainer.callback_metrics["val_loss"])
        self.last_val = value
        self.history.append((int(trainer.global_step), value))
        if self.best is None or value < self.best:
            self.best, self.best_step = value, int(trainer.global_step)
            module = getattr(pl_module, self.attribute) if self.attribute else pl_module
            self.weights = {k: v.detach().clone() for k, v in module.state_dict().items()}

    def state_dict(self) -> dict:
        return {
            "best": self.best,
            "best_step": self.best_step,
            "weights": self.weights,
            "last_val": self.last_val,
            "history": self.history,
        }

    def load_state_dict(self, state: dict) -> None:
        self.best, self.best_step = state.get("best"), state.get("best_step")
        self.weights, self.last_val = state.get("weights"), state.get("last_val")
        self.history = [tuple(h) for h in state.get("history", [])]

    def plateau_step(self, share: float = 0.95) -> int | None:
        """The first validated step by which the loss made ``share`` of its whole improvement
        (first validation to best), or None before two validations."""
        if len(self.history) < 2:
            return None
        first, best = self.history[0][1], min(v for _, v in self.history)
        target = first - share * (first - best)
        return next(step for step, value in self.history if value <= target)

    def curve(self, points: int = 12) -> list[list[float]]:
        """About ``points`` (step, val_loss) pairs of the history, evenly spaced, last included."""
        if not self.history:
            return []
        picked = sorted({int(round(i)) for i in np.linspace(0, len(self.history) - 1, min(points, len(self.history)))})
        return [[self.history[i][0], round(self.history[i][1], 6)] for i in picked]


def build_trainer(
    run_dir: str | Path | None = None,
    *,
    accelerator: str | None = None,
    max_steps: int = -1,
    max_epochs: int | None = None,
    max_time: str | dt.timedelta | dict | None = None,
    callbacks: Iterable[pl.Callback] = (),
    progress: bool = False,
    validation: bool | None = None,
    batches_per_epoch: int | None = None,
    **options: Any,
) -> pl.Trainer:
    """A Lightning Trainer as every training of cpmlang wants one.

    Args:
        run_dir: where the CSV logs (``<run_dir>/logs``) go; None: no logger.
        accelerator: ``--accelerator``; default :func:`trainer_accelerator`.
        max_steps, max_epochs, max_time: the stopping rule (``max_time`` as
            :func:`parse_max_time` reads it, a timedelta or Lightning's dict).
        callbacks: the run's callbacks.
        progress: show Lightning's progress bar.
        validation: when given, validate on the whole validation set if True, never if False,
            and skip the sanity check.
        batches_per_epoch: when given, log every ``min(50, batches_per_epoch)`` steps.
        options: any other Trainer argument (``devices``, ``strategy``, ``precision``,
            ``gradient_clip_val``, ``plugins``...); None values are left to Lightning.
    """
    if isinstance(max_time, str):
        max_time = parse_max_time(max_time)
    settings: dict[str, Any] = {
        "accelerator": trainer_accelerator(accelerator),
        "max_steps": max_steps,
        "max_epochs": max_epochs,
        "max_time": max_time,
        "callbacks": list(callbacks),
        "enable_progress_bar": progress,
        "enable_model_summary": False,
        "logger": False,
    }
    if run_dir is not None:
        from lightning.pytorch.loggers import CSVLogger

        settings.update(logger=CSVLogger(save_dir=str(run_dir), name="logs"), default_root_dir=str(run_dir))
    if validation is not None:
        settings.update(limit_val_batches=1.0 if validation else 0, num_sanity_val_steps=0)
    if batches_per_epoch is not None:
        settings["log_every_n_steps"] = max(1, min(50, batches_per_epoch))
    settings.update(options)
    if str(settings.get("precision", "")).startswith("bf16") and settings["accelerator"] == "cpu":
        settings["precision"] = cpu_precision(settings["precision"])
    return pl.Trainer(**{k: v for k, v in settings.items() if v is not None})


def cpu_has_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (x86 ``avx512_bf16`` or ``amx_bf16``, or an
    ARM CPU with ``bf16``); elsewhere torch emulates it, about 7x slower than float32 (measured
    on an AVX2 AMD EPYC: a 32768x128x256 linear layer 0.38 s in bf16 autocast, 0.05 s in float32)."""
    from cpmlang.numerics import cpu_flags

    flags = cpu_flags()
    if not flags:  # not Linux: no flags to read
        return "AVX512" in torch.backends.cpu.get_cpu_capability()
    if "avx2" in flags and "AVX512" not in torch.backends.cpu.get_cpu_capability():
        # An x86 CPU whose torch runs its AVX2 kernels (cpmlang.numerics pins them) emulates
        # bfloat16 whatever the CPU could do, and trains as an AVX2 machine does: in float32.
        return False
    return bool({"avx512_bf16", "amx_bf16", "bf16"} & set(flags))


def cpu_precision(precision: str) -> str:
    """``precision`` for a CPU training: a bf16 precision becomes ``32-true`` on a CPU without
    native bfloat16 (:func:`cpu_has_bf16`), with a warning; anything else is kept."""
    if not str(precision).startswith("bf16") or cpu_has_bf16():
        return precision
    warnings.warn(
        f"precision {precision}: no native bfloat16 here (not on this CPU, or torch runs its AVX2 kernels as "
        "cpmlang.numerics pins them; torch would emulate it, ~7x slower); training in 32-true",
        stacklevel=3,
    )
    return "32-true"


def load_checkpoint_safely(path: str | Path, advice: str = "delete it, or start a new run without --resume") -> dict[str, Any]:
    """A Lightning checkpoint, read with ``torch.load(path, weights_only=True)`` onto the CPU.

    ``weights_only=True`` is passed explicitly, so torch's environment variable
    ``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD`` (which only overrides an unset ``weights_only``) cannot
    turn it off, and ``TORCH_FORCE_WEIGHTS_ONLY_LOAD`` only forces what is already asked. The
    unpickler then builds tensors, containers and plain values only: what ``cpmlang train``
    writes. Lightning's own classes that some of its versions store (``AttributeDict``) are
    allowed for this one load, not process-wide.

    Raises:
        CpmError: naming the checkpoint, when it holds any other object (a pickle that would run
            code), or is not a readable checkpoint; its last words are ``advice``.
    """
    path = Path(path)
    try:
        with torch.serialization.safe_globals(_checkpoint_safe_globals()):
            checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        detail = next((line.strip() for line in str(error).splitlines() if "Unsupported" in line or "global" in line.lower()), "")
        raise CpmError(
            f"{path}: refused to load this checkpoint: it holds Python objects other than tensors and plain "
            "values, which could run code when unpickled (a checkpoint written by `cpmlang train` never does"
            + (f"; {detail}" if detail else "")
            + f"). {advice[:1].upper()}{advice[1:]}"
        ) from None
    except Exception as error:  # noqa: BLE001 - zip, EOF, storage errors: all one user-facing problem
        raise CpmError(
            f"{path}: not a readable checkpoint ({type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}); "
            + advice
        ) from None
    if not isinstance(checkpoint, dict) or not isinstance(checkpoint.get("state_dict"), dict):
        raise CpmError(f"{path}: not a Lightning checkpoint (no state_dict); {advice}")
    return checkpoint


def _checkpoint_safe_globals() -> list:
    """Classes Lightning may store in a checkpoint that are safe to rebuild (plain dict subclasses)."""
    classes = []
    try:
        from lightning.fabric.utilities.data import AttributeDict

        classes.append(AttributeDict)
    except ImportError:  # pragma: no cover - other Lightning layouts
        pass
    return classes


class SafeCheckpointIO(TorchCheckpointIO):
    """Lightning's checkpoint IO whose loading is always :func:`load_checkpoint_safely`,
    whatever ``weights_only`` Lightning passes (it defaults to unpickling everything in some
    versions). ``preloaded`` maps a checkpoint path to the dict already read from it, so the
    file is read (and checked) once, before the Trainer starts."""

    def __init__(self, preloaded: dict[str, dict] | None = None) -> None:
        super().__init__()
        self._preloaded = {os.path.abspath(k): v for k, v in (preloaded or {}).items()}

    def load_checkpoint(self, path, map_location=None, weights_only=None, **kwargs) -> dict[str, Any]:  # noqa: ARG002
        preloaded = self._preloaded.pop(os.path.abspath(os.fspath(path)), None)
        return preloaded if preloaded is not None else load_checkpoint_safely(path)


LAST_CHECKPOINT = "last.ckpt"  # the resume checkpoint's name in a run's checkpoints folder


def checkpoint_mismatch(error: RuntimeError) -> bool:
    """Whether ``error``, raised by ``Trainer.fit`` on a resume, says the checkpoint's tensors do
    not fit the network (torch's ``load_state_dict`` wording)."""
    return any(words in str(error) for words in ("size mismatch", "Missing key", "Unexpected key"))


def fit_accepts_weights_only() -> bool:
    """Whether this Lightning's ``Trainer.fit`` takes ``weights_only``."""
    return "weights_only" in inspect.signature(pl.Trainer.fit).parameters


class FinalCheckpoint(pl.Callback):
    """Writes ``last.ckpt`` when training ends, whatever stopped it (steps, epochs, time), so
    ``--resume`` continues from the very end."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        trainer.save_checkpoint(self.path, weights_only=False)
