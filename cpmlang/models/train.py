"""Training one primitive with Lightning and exporting it where the registry finds it.

``train_primitive`` builds the data module (examples of one relation under one split), the
``PrimitiveModule`` and a CPU ``Trainer`` (CSV logs, ``last.ckpt`` for ``--resume``, a progress
bar fit for non-interactive logs), fits, and on rank 0 exports the weights with the best
validation loss through :func:`~cpmlang.models.io.save_primitive`.

Resuming never unpickles arbitrary objects: ``last.ckpt`` is read by
:func:`load_checkpoint_safely` with ``torch.load(..., weights_only=True)`` passed explicitly
(torch's ``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD`` only overrides an *unset* ``weights_only``), and the
Trainer's own checkpoint loader is :class:`SafeCheckpointIO`, which does the same whatever
Lightning asks for. A checkpoint holding anything but tensors and plain values is refused with a
:class:`~cpmlang.errors.CpmError` naming it, before the Trainer exists (so nothing overwrites it).

Distributed training: ``devices=2, strategy="ddp"`` runs two processes (gloo on CPU). Lightning's
``ddp`` re-launches the current command (``sys.argv``) for the other ranks, so this function must
be reached the same way in every process: call it from a script or the ``cpmlang`` command, not
from an interactive session (use ``ddp_spawn`` there).

Length (~550 lines, over the project's ~300): `train_primitive` is one function on purpose (data,
resume, trainer, export, card: their order is the contract of a resumable run), and the Lightning
callbacks, the safe checkpoint loading and the output resolution beside it are used by it alone.
"""

from __future__ import annotations

import copy
import datetime as dt
import functools
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import ModelCheckpoint, TQDMProgressBar
from lightning.pytorch.callbacks.progress.tqdm_progress import Tqdm

from cpmlang.errors import CpmError
from cpmlang.models.config import ModelConfig, resolve_config
from cpmlang.models.data import split_file_name
from cpmlang.models.io import WEIGHTS_NAME, save_primitive
from cpmlang.models.module import PrimitiveDataModule, PrimitiveModule
from cpmlang.provenance import git_commit, machine
from cpmlang.training import (
    LAST_CHECKPOINT,
    BestWeights,
    FinalCheckpoint,
    SafeCheckpointIO,
    build_trainer,
    checkpoint_mismatch,
    fit_accepts_weights_only,
    format_duration,
    load_checkpoint_safely,
    parse_max_time,
    quiet_lightning,
    trainer_accelerator,
)

# parse_max_time, trainer_accelerator and the safe checkpoint loading are cpmlang.training's,
# re-exported here for the CLI and older imports.
__all__ = [
    "TrainResult",
    "train_primitive",
    "parse_max_time",
    "default_run_dir",
    "trainer_accelerator",
    "load_checkpoint_safely",
    "SafeCheckpointIO",
]

RUN_CONFIG = "model_config.json"


@dataclass
class TrainResult:
    """What a training run produced (``weights_path`` is None on ranks other than 0)."""

    relation: str
    run_dir: Path
    out_dir: Path
    weights_path: Path | None
    steps: int
    epochs: int
    seconds: float
    samples_per_second: float
    final_val_loss: float | None
    best_val_loss: float | None
    is_global_zero: bool = True
    card: dict[str, Any] = field(default_factory=dict)


def default_run_dir(relation: str, split: str) -> Path:
    """``runs/<relation>-<split>`` (``category:mug`` -> ``category-mug``)."""
    return Path("runs") / f"{relation}-{split_file_name(split)}"


def _check_checkpoint_fits(path: Path, checkpoint: dict, model: pl.LightningModule) -> None:
    """Refuse a checkpoint whose tensors do not fit ``model``, before the Trainer starts (a
    failure inside ``fit`` can make ``ModelCheckpoint(save_on_exception=True)`` write a fresh
    ``last.ckpt`` over the run's own on the way out)."""
    expected = model.state_dict()
    saved = checkpoint["state_dict"]
    missing = sorted(set(expected) - set(saved))
    unexpected = sorted(set(saved) - set(expected))
    wrong = sorted(
        k
        for k in set(expected) & set(saved)
        if not isinstance(saved[k], torch.Tensor) or tuple(saved[k].shape) != tuple(expected[k].shape)
    )
    if missing or unexpected or wrong:
        raise CpmError(
            f"{path}: the checkpoint was trained with a different model config; "
            "resume with the run's own config (omit --config) or start a new run"
        )


class Timing(pl.Callback):
    """Wall time and examples seen while training (this process), for the card."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self.samples = 0
        self._start: float | None = None

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._start = time.perf_counter()

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self.samples += int(batch["xi"].shape[0])

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if self._start is not None:
            self.seconds = time.perf_counter() - self._start


class RunProgressBar(TQDMProgressBar):
    """One bar over the whole run (steps, not epochs), refreshed every ``refresh_rate`` steps,
    without a validation bar: epochs here are a few batches long, and a bar per epoch floods
    non-interactive logs."""

    def init_validation_tqdm(self):
        return Tqdm(disable=True)

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self.train_progress_bar = self.init_train_tqdm()
        total = trainer.max_steps if trainer.max_steps and trainer.max_steps > 0 else None
        if total is None and trainer.max_epochs and trainer.max_epochs > 0:
            batches = trainer.num_training_batches
            total = trainer.max_epochs * batches if batches != float("inf") else None
        self.train_progress_bar.reset(total=total)
        self.train_progress_bar.n = trainer.global_step
        self.train_progress_bar.set_description("train")

    def on_train_epoch_start(self, trainer, *_) -> None:
        pass

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if step % self.refresh_rate == 0 or step == self.train_progress_bar.total:
            self.train_progress_bar.n = step
            self.train_progress_bar.set_postfix(self._metrics(trainer, pl_module))

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        pass

    def on_validation_end(self, trainer, pl_module) -> None:
        self.val_progress_bar.close()
        self.reset_dataloader_idx_tracker()

    def _metrics(self, trainer, pl_module) -> dict:
        metrics = self.get_metrics(trainer, pl_module)
        metrics.pop("v_num", None)
        return {"epoch": trainer.current_epoch, **metrics}


def _registry_spec(relation: str):
    """The primitive's :class:`~cpmlang.registry.PrimitiveSpec` (raises CpmError if unknown)."""
    from cpmlang.errors import CpmError
    from cpmlang.registry import Registry  # another layer's; imported only when training

    spec = Registry.discover().get(relation)
    if spec.is_analytic:
        raise CpmError(
            f"'{relation}' is an analytic relation (the energy {spec.energy}, {spec.spec_path}): it has no weights to train"
        )
    return spec


def resolve_output(
    relation: str, out_dir: str | Path | None, force: bool = False, variant: str | None = None
) -> tuple[Path, object | None, dict | None]:
    """(export directory, the primitive's registry spec or None, its spec's model entry or None).

    ``variant`` (``keyposes-3``) is the sub-folder of the chosen folder that an N-pose model
    goes to when ``out_dir`` is not given.

    The export goes to ``out_dir`` if given; else to the primitive's own folder when the
    registry found it outside the shipped ``primitives/`` (``$CPMLANG_PRIMITIVES`` or the user's
    folder), else to the user's folder ``$CPMLANG_HOME/primitives/<relation>``, which the
    registry searches before the shipped primitives. Shipped weights are never replaced unless
    ``force``. An explicit ``out_dir`` may train a primitive the registry does not list.

    Raises:
        CpmError: an unknown primitive without ``out_dir``, or an export that would replace
            shipped weights without ``force``.
    """
    from cpmlang.paths import is_within, shipped_primitives_dir, user_primitives_dir

    try:
        spec = _registry_spec(relation)
    except CpmError:
        if out_dir is None:
            raise
        spec = None
    model_entry = dict(spec.model_config) if spec is not None else None
    if out_dir is not None:
        out = Path(out_dir)
    elif spec is not None and not spec.is_shipped:
        out = Path(spec.directory)
    else:
        out = user_primitives_dir() / relation
    if variant and out_dir is None:
        out = out / variant
    if is_within(out, shipped_primitives_dir()) and (out / WEIGHTS_NAME).exists() and not force:
        raise CpmError(
            f"{out}: would replace the shipped primitive '{relation}'; train into your own folder "
            f"(the default, {user_primitives_dir() / relation}) or pass --out DIR, or --force to replace it"
        )
    return out, spec, model_entry


def write_registry_entry(out_dir: Path, relation: str, spec) -> Path:
    """Give an exported primitive folder its ``spec.yaml`` (copied from ``spec``, the registry's
    entry, or a minimal one), so the registry finds it; an existing ``spec.yaml`` is kept."""
    from cpmlang.files import atomic_write_text

    target = Path(out_dir) / "spec.yaml"
    if target.exists():
        return target
    if spec is not None and spec.spec_path.is_file():
        text = spec.spec_path.read_text(encoding="utf-8")
    else:
        text = (
            f"name: {relation}\n"
            f"description: A relation trained with cpmlang train primitive {relation} from examples/{relation}.npz.\n"
            "signature: [function, anchor]\n"
        )
    atomic_write_text(target, text)
    return target


def _restores_torch_threads(function):
    """Restore torch's thread count after ``function``: it is process-wide, and calling
    :func:`train_primitive` from Python (a test, a notebook) should leave the caller's setting alone."""

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        previous = torch.get_num_threads()
        try:
            return function(*args, **kwargs)
        finally:
            torch.set_num_threads(previous)

    return wrapper


@_restores_torch_threads
def train_primitive(
    relation: str,
    *,
    data_dir: str | Path = "data",
    config: str | Path | dict | ModelConfig | None = None,
    split: str = "instance",
    max_epochs: int | None = None,
    max_steps: int | None = None,
    max_time: str | dt.timedelta | None = None,
    devices: int = 1,
    strategy: str = "auto",
    accelerator: str | None = None,
    num_nodes: int = 1,
    resume: bool = False,
    out_dir: str | Path | None = None,
    run_dir: str | Path | None = None,
    threads: int | None = None,
    progress: bool = True,
    command: str | None = None,
    force: bool = False,
    keyposes: int | None = None,
) -> TrainResult:
    """Train the primitive ``relation`` and export it.

    Args:
        relation: the primitive (relation) name; its examples are
            ``<data_dir>/examples/<relation>.npz``.
        data_dir: the data directory.
        config: preset name, YAML/JSON path, dict or ModelConfig. ``None``: the primitive's
            ``spec.yaml`` model entry if the registry has one, else the run directory's saved
            config when resuming, else ``small``.
        split: ``instance`` or ``category:<name>``.
        max_epochs, max_steps, max_time: stopping rule; any of them given replaces the
            config's rule (the others then do not limit).
        devices, strategy: Lightning's (``devices=2, strategy="ddp"``: two CPU processes).
        accelerator: Lightning's (``cpu``, ``gpu``, ``auto``...); default :func:`trainer_accelerator`.
        num_nodes: machines in a multi-node DDP run (each runs the same command; Lightning reads
            the cluster from SLURM or torchrun's environment variables).
        resume: continue from ``<run_dir>/checkpoints/last.ckpt``.
        out_dir: export directory (default: see :func:`resolve_output`; never the shipped
            folder unless ``force``). It gets a ``spec.yaml``, so it is a registry entry.
        run_dir: logs and checkpoints (default ``runs/<relation>-<split>``).
        threads: torch threads per process (default: CPU cores / devices).
        progress: show the progress bar.
        command: the command line, for the model card.
        force: allow replacing the shipped weights of ``primitives/<relation>/``.
        keyposes: the key poses the model learns: the examples' own (None: N-pose examples
            train the N-pose model, exported to the sub-folder ``keyposes-N`` of the default
            folder), or 2 for a two-pose model from their start and end.

    Raises:
        CpmError: missing data or split, bad config, nothing to resume, no steps, or shipped
            weights in the way without ``force``.
    """
    from cpmlang.models.data import examples_keyposes
    from cpmlang.registry import keyposes_folder

    quiet_lightning()
    # Examples of more than two key poses (demonstrations made with --keyposes N) train the
    # primitive's N-pose model, beside its two-pose one (cpmlang.registry.Registry.keyposes_model).
    keyposes = keyposes or examples_keyposes(data_dir, relation) or 2
    variant = keyposes_folder(keyposes) if keyposes != 2 else None
    if run_dir is None:
        run_dir = default_run_dir(relation, split)
        if variant:
            run_dir = run_dir.with_name(f"{run_dir.name}-{variant}")
    run_dir = Path(run_dir)
    if max_steps is not None and max_steps < 1 or max_epochs is not None and max_epochs < 1:
        raise CpmError(
            f"--max-steps and --max-epochs must be at least 1 (got {max_steps if max_steps is not None else max_epochs}): "
            "a model with no training would be exported as if trained"
        )
    out_dir, spec, model_entry = resolve_output(relation, out_dir, force, variant)
    spec_dir = Path(spec.directory) if spec is not None else None
    checkpoint_dir = run_dir / "checkpoints"
    last_ckpt = checkpoint_dir / LAST_CHECKPOINT
    if resume and not last_ckpt.is_file():
        raise CpmError(f"{last_ckpt}: nothing to resume (no checkpoint); drop --resume to start a new run")

    # 1. The config: explicit > resumed run's > the primitive's spec > small.
    if config is None and resume and (run_dir / RUN_CONFIG).is_file():
        config = ModelConfig.from_file(run_dir / RUN_CONFIG)
    elif config is None and model_entry:
        try:
            config = resolve_config(model_entry)
        except CpmError as error:
            raise CpmError(f"{(spec_dir or out_dir) / 'spec.yaml'}: model: {error}") from None
    config = resolve_config(config)
    limits_given = any(v is not None for v in (max_epochs, max_steps, max_time))
    if limits_given:
        limit = max_time if isinstance(max_time, dt.timedelta) else parse_max_time(max_time)
        config = config.replace(
            max_epochs=max_epochs,
            max_steps=max_steps if max_steps is not None else -1,
            max_time=format_duration(limit) if limit is not None else None,
        )
    time_limit = parse_max_time(config.max_time)
    if devices < 1 or num_nodes < 1:
        raise CpmError(f"--devices and --num-nodes must be at least 1, got {devices} and {num_nodes}")
    accelerator = trainer_accelerator(accelerator)

    torch.set_num_threads(threads or max(1, (os.cpu_count() or 1) // devices))
    pl.seed_everything(config.seed, workers=True, verbose=False)

    # 2. Data (raises CpmError naming the missing file) and the normaliser's statistics.
    data = PrimitiveDataModule.from_config(data_dir, relation, split, config, keyposes=keyposes)
    data.setup("fit")
    if data.normalizer.num_poses != config.num_poses:  # the examples say how many key poses
        config = config.replace(num_poses=data.normalizer.num_poses)
    model = PrimitiveModule.from_parts(config, data.normalizer, relation)
    checkpoint = None
    if resume:  # read and checked here, before the Trainer exists: see load_checkpoint_safely
        checkpoint = load_checkpoint_safely(last_ckpt)
        _check_checkpoint_fits(last_ckpt, checkpoint, model)

    # 3. The Trainer.
    run_dir.mkdir(parents=True, exist_ok=True)
    rank = int(os.environ.get("LOCAL_RANK", "0")) + int(os.environ.get("NODE_RANK", "0"))
    if rank == 0:
        from cpmlang.files import atomic_write_text

        atomic_write_text(run_dir / RUN_CONFIG, json.dumps(config.to_dict(), indent=2) + "\n")
    has_val = data.val_set is not None
    batches_per_epoch = max(1, len(data.train_dataloader()) // devices)
    best = BestWeights("denoiser")
    timing = Timing()
    callbacks = [
        # last.ckpt every 200 steps and on an exception (Ctrl-C), and (FinalCheckpoint) at the end.
        ModelCheckpoint(
            dirpath=checkpoint_dir,
            save_last=True,
            save_top_k=0,
            every_n_train_steps=200,
            enable_version_counter=False,
            save_on_exception=True,
        ),
        FinalCheckpoint(last_ckpt),
        best,
        timing,
    ]
    if progress:
        callbacks.append(RunProgressBar(refresh_rate=50))
    trainer = build_trainer(
        run_dir,
        accelerator=accelerator,
        max_steps=config.max_steps,
        max_epochs=config.max_epochs if config.max_epochs is not None else -1,
        max_time=time_limit,
        callbacks=callbacks,
        progress=progress,
        validation=has_val,
        batches_per_epoch=batches_per_epoch,
        devices=devices,
        num_nodes=num_nodes,
        strategy=strategy,
        precision=config.precision,
        gradient_clip_val=config.grad_clip or None,
        check_val_every_n_epoch=config.check_val_every_n_epoch,
        plugins=[SafeCheckpointIO({str(last_ckpt): checkpoint} if checkpoint is not None else None)],
    )

    # 4. Fit.
    fit_options = {"weights_only": True} if fit_accepts_weights_only() else {}
    try:
        trainer.fit(model, datamodule=data, ckpt_path=str(last_ckpt) if resume else None, **fit_options)
    except RuntimeError as error:
        if resume and checkpoint_mismatch(error):
            raise CpmError(
                f"{last_ckpt}: the checkpoint was trained with a different model config; "
                "resume with the run's own config (omit --config) or start a new run"
            ) from None
        raise

    # 5. Export (rank 0 only; the other ranks hold identical weights).
    final_val = best.last_val
    result = TrainResult(
        relation=relation,
        run_dir=run_dir,
        out_dir=out_dir,
        weights_path=None,
        steps=int(trainer.global_step),
        epochs=int(trainer.current_epoch),
        seconds=timing.seconds,
        samples_per_second=timing.samples * trainer.world_size / timing.seconds if timing.seconds else 0.0,
        final_val_loss=final_val,
        best_val_loss=best.best,
        is_global_zero=trainer.is_global_zero,
    )
    if not trainer.is_global_zero:
        return result
    denoiser = model.denoiser
    exported = "final weights"
    if best.weights is not None:
        denoiser = copy.deepcopy(model.denoiser)
        denoiser.load_state_dict(best.weights)
        exported = f"lowest validation loss (step {best.best_step})"
    card = _card(relation, config, data, trainer, result, exported, devices, strategy, command, data_dir, best)
    result.card = card
    result.weights_path = save_primitive(out_dir, denoiser.float().cpu(), data.normalizer, config, card, relation=relation)
    if variant is None or out_dir.name != variant:  # an N-pose model is found through its primitive's folder
        write_registry_entry(out_dir, relation, spec)
    return result


def _card(relation, config, data, trainer, result, exported, devices, strategy, command, data_dir, best=None) -> dict:
    summary = dict(data.summary)
    split = {
        "name": summary.pop("split"),
        "file": summary.pop("split_file"),
        "train_demos": summary.pop("train_demos"),
        "val_demos": summary.pop("val_demos"),
        "val_held_out_from_train": summary.pop("val_held_out_from_train"),
    }
    return {
        "relation": relation,
        "data": {"data_dir": str(data_dir), **summary},
        "split": split,
        "training": {
            "preset": config.name,
            "steps": result.steps,
            "epochs": result.epochs,
            "batch_size_per_device": config.batch_size,
            "devices": devices,
            "strategy": strategy,
            "precision": trainer.precision,  # as trained: a bf16 preset runs in 32-true on a CPU without bf16
            "optimizer": f"Adam lr={config.lr:g}, grad clip {config.grad_clip:g}",
            "loss": config.loss,
            "stopping_rule": {
                "max_epochs": config.max_epochs,
                "max_steps": config.max_steps,
                "max_time": config.max_time,
            },
            "exported_weights": exported,
        },
        "validation": {
            "final_val_loss": result.final_val_loss,
            "best_val_loss": result.best_val_loss,
            # The plateau: the first step with 95% of the loss's improvement from the first
            # validation to the best; the curve: (step, val_loss) at ~12 validations.
            "plateau_step_95": best.plateau_step() if best is not None else None,
            "curve": best.curve() if best is not None else [],
        },
        "timing": {
            "train_seconds": round(result.seconds, 1),
            "samples_per_second": round(result.samples_per_second, 1),
            "torch_threads_per_process": torch.get_num_threads(),
            "machine": machine(),
            "finished": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        },
        "command": command or "(called from Python)",
        "git_commit": git_commit() or "unknown",
        "quality": "Not measured yet: sample this primitive alone with the composed sampler and record its pose errors here.",
    }
