"""Fitting and storing the baselines' networks: one Lightning loop and one file format for all.

:func:`fit` trains any LightningModule whose ``training_step``/``validation_step`` log
``train_loss``/``val_loss`` under the config's optimiser settings, precision, gradient clip and
a step/time budget, then restores the weights with the lowest validation loss, as
``cpmlang train primitive`` exports its primitives (so CPM and the baselines are selected by
the same rule). There is no mid-training checkpoint: the benchmark caches finished models, and
a model killed while training is retrained from scratch.

:func:`save_network` / :func:`load_network` store a network that is not a
:class:`~cpmlang.models.denoiser.PrimitiveDenoiser` as ``model.safetensors`` + ``config.json``
(no pickle), the layout of ``cpmlang.models.io``: ``config.json`` records the weights' sha256
(``weights.sha256``), which loading requires and checks; the network's shapes are compared with
the safetensors header before it is built; both files are written in full before either is
renamed into place, ``config.json`` last.
"""

from __future__ import annotations

import copy
import hashlib
import json
import time
from pathlib import Path
from typing import Any

from torch import nn
from torch.utils.data import DataLoader, Dataset

from cpmlang.errors import CpmError
from cpmlang.files import atomic_write_files, read_json_object, safetensors_shapes

__all__ = ["fit", "load_network", "save_network"]

VALIDATIONS_PER_RUN = 10


def _best_state_callback():
    import lightning.pytorch as pl

    class BestState(pl.Callback):
        """A copy of the module's weights at the lowest ``val_loss`` seen."""

        def __init__(self) -> None:
            self.best: float | None = None
            self.best_step: int | None = None
            self.last: float | None = None
            self.state: dict | None = None

        def on_validation_end(self, trainer, pl_module) -> None:
            if trainer.sanity_checking or "val_loss" not in trainer.callback_metrics:
                return
            self.last = float(trainer.callback_metrics["val_loss"])
            if self.best is None or self.last < self.best:
                self.best, self.best_step = self.last, int(trainer.global_step)
                self.state = copy.deepcopy(pl_module.state_dict())

    return BestState()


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
        run_dir: where the CSV logs go.
        max_steps, max_time: the budget; either replaces the config's rule.
    """
    from cpmlang.models.train import _quiet_lightning, parse_max_time, trainer_accelerator

    _quiet_lightning()
    import lightning.pytorch as pl
    from lightning.pytorch.loggers import CSVLogger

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
    best = _best_state_callback()
    trainer = pl.Trainer(
        accelerator=trainer_accelerator(),
        devices=1,
        precision=config.precision,
        gradient_clip_val=config.grad_clip or None,
        max_steps=max_steps,
        max_epochs=max_epochs if max_epochs is not None else -1,
        max_time=limit,
        check_val_every_n_epoch=every,
        limit_val_batches=1.0 if has_val else 0,
        num_sanity_val_steps=0,
        log_every_n_steps=max(1, min(50, batches)),
        logger=CSVLogger(save_dir=str(run_dir), name="logs"),
        callbacks=[best],
        enable_checkpointing=False,
        inference_mode=False,  # validation of the training-time composition needs autograd
        enable_progress_bar=False,
        enable_model_summary=False,
        default_root_dir=str(run_dir),
    )
    val_loader = DataLoader(val_set, batch_size=config.batch_size) if has_val else None
    start = time.perf_counter()
    trainer.fit(module, train_dataloaders=loader, val_dataloaders=val_loader)
    seconds = time.perf_counter() - start
    if best.state is not None:
        module.load_state_dict(best.state)
    return {
        "steps": int(trainer.global_step),
        "seconds": round(seconds, 2),
        "train_examples": len(train_set),
        "val_examples": len(val_set) if has_val else 0,
        "best_val_loss": best.best,
        "best_step": best.best_step,
        "final_val_loss": best.last,
        "exported": f"lowest validation loss (step {best.best_step})" if best.state is not None else "final weights",
    }


def save_network(directory: str | Path, network: nn.Module, info: dict[str, Any]) -> Path:
    """Write ``model.safetensors`` (the state dict) and ``config.json`` (``info`` and the
    weights' sha256) into ``directory``: both written in full, then renamed, ``config.json`` last."""
    from safetensors.torch import save as safetensors_save

    directory = Path(directory)
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in network.state_dict().items()}
    path = directory / "model.safetensors"
    blob = safetensors_save(tensors)
    record = {"_class_name": type(network).__name__, **info,
              "weights": {"file": path.name, "sha256": hashlib.sha256(blob).hexdigest()}}
    atomic_write_files([(path, blob), (directory / "config.json", (json.dumps(record, indent=2) + "\n").encode())])
    return path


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
    from safetensors.torch import load as load_bytes

    directory = Path(directory)
    config_path, weights_path = directory / "config.json", directory / "model.safetensors"
    for path in (config_path, weights_path):
        if not path.is_file():
            raise CpmError(f"{path}: missing; train the method again")
    info = read_json_object(config_path, advice="; train the method again")
    weights = info.get("weights")
    recorded = weights.get("sha256") if isinstance(weights, dict) else None
    if not isinstance(recorded, str) or len(recorded) != 64:
        raise CpmError(f"{config_path}: records no valid sha256 of {weights_path.name} (weights.sha256): it comes "
                       "from an older cpmlang or was edited; train the method again (in a benchmark cache: delete "
                       "the model folder holding its done.json, and rerun)")
    try:
        blob = weights_path.read_bytes()
    except OSError as error:
        raise CpmError(f"{weights_path}: cannot be read ({error.strerror or error})") from None
    if hashlib.sha256(blob).hexdigest() != recorded:
        raise CpmError(f"{weights_path}: its sha256 does not match the one recorded in {config_path} (corrupted, or "
                       "from another training); train the method again")
    try:
        shapes = safetensors_shapes(blob)
    except ValueError as error:
        raise CpmError(f"{weights_path}: not a readable safetensors file ({error}); train the method again") from None
    try:
        with torch.device("meta"):
            expected = {k: tuple(v.shape) for k, v in build(info).state_dict().items()}
    except CpmError as error:
        raise CpmError(str(error) if str(config_path) in str(error) else f"{config_path}: {error}") from None
    except (KeyError, TypeError, ValueError) as error:
        raise CpmError(f"{config_path}: the network cannot be built from it ({type(error).__name__}: {error})") from None
    if expected != shapes:
        different = sorted(set(expected) ^ set(shapes)) or sorted(k for k in expected if expected[k] != shapes[k])
        raise CpmError(f"{weights_path}: does not match {config_path} (tensors {', '.join(different[:3])})")
    network = build(info)
    try:
        network.load_state_dict(load_bytes(blob), strict=True)
    except Exception as error:  # noqa: BLE001 - SafetensorError, RuntimeError: the same problem
        raise CpmError(f"{weights_path}: does not match {config_path} ({error})") from None
    return network.eval(), info
