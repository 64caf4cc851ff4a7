"""A baseline's training killed part-way resumes from its checkpoint and still reaches its step
budget (the benchmark's long trainings, TAX-Pose's ~70 minutes, span sessions this way)."""

from __future__ import annotations

from types import SimpleNamespace

import lightning.pytorch as pl
import pytest
import torch
from torch import nn
from torch.utils.data import Dataset

import cpmlang.baselines.training as training
from cpmlang.baselines.training import fit
from cpmlang.errors import CpmError


class _Pairs(Dataset):
    def __init__(self, count: int = 32):
        generator = torch.Generator().manual_seed(0)
        self.x = torch.randn(count, 3, generator=generator)
        self.y = self.x @ torch.tensor([1.0, -2.0, 0.5])

    def __len__(self):
        return len(self.x)

    def __getitem__(self, index):
        return {"x": self.x[index], "y": self.y[index]}


class _Regression(pl.LightningModule):
    def __init__(self):
        super().__init__()
        self.linear = nn.Linear(3, 1)

    def _loss(self, batch):
        return ((self.linear(batch["x"]).squeeze(-1) - batch["y"]) ** 2).mean()

    def training_step(self, batch, batch_idx):
        loss = self._loss(batch)
        self.log("train_loss", loss)
        return loss

    def validation_step(self, batch, batch_idx):
        self.log("val_loss", self._loss(batch))

    def configure_optimizers(self):
        return torch.optim.Adam(self.parameters(), lr=0.05)


class _KilledAt(pl.Callback):
    def __init__(self, step: int):
        self.step = step

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        if trainer.global_step >= self.step:
            raise RuntimeError("killed")


CONFIG = SimpleNamespace(batch_size=8, seed=0, precision="32-true", grad_clip=0.0, max_steps=20, max_time=None, max_epochs=None)


def test_a_killed_training_resumes_from_its_checkpoint_and_reaches_its_budget(tmp_path, monkeypatch):
    monkeypatch.setattr(training, "CHECKPOINT_EVERY", 4)
    import cpmlang.training as shared

    built = shared.build_trainer

    def killed_build(*args, **kwargs):
        kwargs["callbacks"] = [*kwargs["callbacks"], _KilledAt(10)]
        return built(*args, **kwargs)

    monkeypatch.setattr(shared, "build_trainer", killed_build)
    with pytest.raises(RuntimeError, match="killed"):
        fit(_Regression(), _Pairs(), _Pairs(8), CONFIG, tmp_path, max_steps=20)
    last = tmp_path / "checkpoints" / "last.ckpt"
    assert last.is_file()
    monkeypatch.setattr(shared, "build_trainer", built)

    stats = fit(_Regression(), _Pairs(), _Pairs(8), CONFIG, tmp_path, max_steps=20)
    assert stats["resumed_at_step"] == 8  # the last checkpoint before the kill at step 10
    assert stats["steps"] == 20
    assert not (tmp_path / "checkpoints").exists()  # done: the exported network is the result
    assert stats["best_val_loss"] is not None

    fresh = fit(_Regression(), _Pairs(), _Pairs(8), CONFIG, tmp_path / "fresh", max_steps=20)
    assert "resumed_at_step" not in fresh and fresh["steps"] == 20


def test_a_checkpoint_that_is_not_one_is_a_clear_error(tmp_path):
    last = tmp_path / "checkpoints" / "last.ckpt"
    last.parent.mkdir()
    last.write_bytes(b"not a checkpoint")
    with pytest.raises(CpmError, match=r"(?i)last.ckpt: .*delete .*checkpoints to train from the first step"):
        fit(_Regression(), _Pairs(), _Pairs(8), CONFIG, tmp_path, max_steps=4)
