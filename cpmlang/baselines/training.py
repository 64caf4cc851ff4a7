"""Fitting and storing the baselines' networks: one Lightning loop and one file format for all.

:func:`fit` trains any LightningModule whose ``training_step``/``validation_step`` log
``train_loss``/``val_loss`` under the config's optimiser settings, precision, gradient clip and
a step/time budget, then restores the weights with the lowest validation loss, as
``cpmlang train primitive`` exports its primitives (so CPM and the baselines are selected by
the same rule). A training killed part-way resumes: ``<run_dir>/checkpoints/last.ckpt`` is
written every :data:`CHECKPOINT_EVERY` steps (weights, optimiser, the best weights so far, the
clock), read back with :func:`~cpmlang.training.load_checkpoint_safely` by the next
:func:`fit` in the same ``run_dir`` (the benchmark's folder of the experiment, keyed by its
inputs), and deleted once the training is done. A resumed training reaches the same step budget
but is not bit-identical to an uninterrupted one: the data order after the resume differs.

:func:`save_network` / :func:`load_network` store a network that is not a
:class:`~cpmlang.models.denoiser.PrimitiveDenoiser` as ``model.safetensors`` + ``config.json``
(no pickle), the format of every trained network (:mod:`cpmlang.artifacts`): ``config.json``
records the network's class and the weights' sha256
(``weights.sha256``), which loading requires and checks; the network's shapes are compared with
the safetensors header before it is built; both files are written in full before either is
renamed into place, ``config.json`` last.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from torch import nn
from torch.utils.data import DataLoader, Dataset

from cpmlang.artifacts import ArtifactKind, read_artifact, write_artifact
from cpmlang.errors import CpmError

__all__ = ["fit", "load_network", "save_network"]

CHECKPOINT_EVERY = 50  # optimiser steps between resume checkpoints (TAX-Pose on the cpu scale: ~3 minutes)
VALIDATIONS_PER_RUN = 10
# How config.json records a baseline's network: as a primitive's ("_class_name", "weights.sha256").
# The class is the network's own (written, not checked: ``build`` decides what is built).
KIND = ArtifactKind(
    None,
    advice="train the method again",
    json_advice="; train the method again",
    messages={
        "missing_weights": "{weights}: missing; train the method again",
        "missing_config": "{config}: missing; train the method again",
        "no_hash": (
            "{config}: records no valid sha256 of {weights.name} ({key}): it comes from an older cpmlang or "
            "was edited; train the method again (in a benchmark cache: delete the model folder holding its "
            "done.json, and rerun)"
        ),
        "hash_differs": (
            "{weights}: its sha256 does not match the one recorded in {config} (corrupted, or from "
            "another training); train the method again"
        ),
    },
)


def fit(
    module,
    train_set: Dataset,
    val_set: Dataset | None,
    config,
    run_dir: str | Path,
    max_steps: int | None = None,
    max_time: str | None = None,
) -> dict[str, Any]:
    """Train ``module`` on CPU; returns what the model card and the benchmark record.

    Args:
        module: a LightningModule (its ``configure_optimizers`` decides the optimiser).
        train_set, val_set: datasets of dict items; ``val_set`` may be None or empty.
        config: the ModelConfig (batch size, precision, gradient clip, default stopping rule).
        run_dir: where the CSV logs and the resume checkpoint go.
        max_steps, max_time: the budget; either replaces the config's rule.
    """
    import lightning.pytorch as pl
    from lightning.pytorch.callbacks import ModelCheckpoint

    from cpmlang.training import (
        LAST_CHECKPOINT,
        BestWeights,
        SafeCheckpointIO,
        build_trainer,
        checkpoint_mismatch,
        fit_accepts_weights_only,
        load_checkpoint_safely,
        parse_max_time,
        quiet_lightning,
    )

    quiet_lightning()

    if len(train_set) == 0:
        raise CpmError("nothing to train on: the split's training part has no usable demonstration")
    if max_steps is None and max_time is None:
        max_steps, max_time, max_epochs = config.max_steps, config.max_time, config.max_epochs
    else:
        max_steps, max_epochs = (max_steps if max_steps is not None else -1), -1
    limit = parse_max_time(max_time) if max_time is not None else None
    pl.seed_everything(config.seed, workers=True, verbose=False)
    loader = DataLoader(train_set, batch_size=config.batch_size, shuffle=True, drop_last=len(train_set) >= 4 * config.batch_size)
    has_val = val_set is not None and len(val_set) > 0
    batches = max(1, len(loader))
    # Validate about VALIDATIONS_PER_RUN times per run, whatever the epoch length.
    total = max_steps if max_steps and max_steps > 0 else batches * max(1, max_epochs or 1)
    every = max(1, total // VALIDATIONS_PER_RUN // batches)
    best = BestWeights()
    checkpoints = Path(run_dir) / "checkpoints"
    last = checkpoints / LAST_CHECKPOINT
    advice = f"delete {checkpoints} to train from the first step"
    resumed = load_checkpoint_safely(last, advice) if last.is_file() else None
    saver = ModelCheckpoint(
        dirpath=checkpoints, save_last=True, save_top_k=0, every_n_train_steps=CHECKPOINT_EVERY, enable_version_counter=False
    )
    trainer = build_trainer(
        run_dir,
        max_steps=max_steps,
        max_epochs=max_epochs if max_epochs is not None else -1,
        max_time=limit,
        callbacks=[best, saver],
        validation=has_val,
        batches_per_epoch=batches,
        devices=1,
        precision=config.precision,
        gradient_clip_val=config.grad_clip or None,
        check_val_every_n_epoch=every,
        plugins=[SafeCheckpointIO({str(last): resumed} if resumed is not None else None)],
        inference_mode=False,  # validation of the training-time composition needs autograd
    )
    val_loader = DataLoader(val_set, batch_size=config.batch_size) if has_val else None
    start = time.perf_counter()
    options = {"weights_only": True} if fit_accepts_weights_only() else {}
    resumed_at = int(resumed.get("global_step", 0)) if resumed is not None else None
    try:
        trainer.fit(
            module, train_dataloaders=loader, val_dataloaders=val_loader, ckpt_path=str(last) if resumed else None, **options
        )
    except RuntimeError as error:
        if resumed is not None and checkpoint_mismatch(error):
            raise CpmError(f"{last}: the checkpoint does not fit this network; {advice}") from None
        raise
    seconds = time.perf_counter() - start
    shutil.rmtree(checkpoints, ignore_errors=True)  # the exported network is the result
    if best.weights is not None:
        module.load_state_dict(best.weights)
    return {
        "steps": int(trainer.global_step),
        "seconds": round(seconds, 2),
        "train_examples": len(train_set),
        "val_examples": len(val_set) if has_val else 0,
        "best_val_loss": best.best,
        "best_step": best.best_step,
        "final_val_loss": best.last_val,
        "exported": f"lowest validation loss (step {best.best_step})" if best.weights is not None else "final weights",
        **({"resumed_at_step": resumed_at} if resumed_at is not None else {}),
    }


def save_network(directory: str | Path, network: nn.Module, info: dict[str, Any]) -> Path:
    """Write ``model.safetensors`` (the state dict) and ``config.json`` (``info``, the network's
    class and the weights' sha256) into ``directory``: both written in full, then renamed,
    ``config.json`` last."""
    kind = replace(KIND, class_name=type(network).__name__)
    return write_artifact(directory, network.state_dict(), {**info, "weights": {"file": "model.safetensors"}}, None, kind)


def load_network(directory: str | Path, build) -> tuple[nn.Module, dict[str, Any]]:
    """Rebuild a network saved by :func:`save_network`.

    Args:
        directory: the folder.
        build: ``build(info) -> nn.Module``, constructing the empty network from ``config.json``
            (it is first called under ``torch.device("meta")``, to check shapes without memory).

    Returns:
        The network in eval mode and its ``config.json``.

    Raises:
        CpmError: naming the file: missing, not JSON, no or another sha256, not safetensors, or
            tensors that do not fit the network the config describes.
    """
    import torch

    def expected(info: dict) -> dict:
        with torch.device("meta"):
            return {k: tuple(v.shape) for k, v in build(info).state_dict().items()}

    artifact = read_artifact(directory, KIND, parse=lambda info, _: info, expected=expected)
    info = artifact.info
    network = build(info)
    try:
        network.load_state_dict(artifact.tensors, strict=True)
    except Exception as error:  # noqa: BLE001 - SafetensorError, RuntimeError: the same problem
        raise CpmError(
            f"{artifact.directory / 'model.safetensors'}: does not match {artifact.directory / 'config.json'} ({error})"
        ) from None
    return network.eval(), info
