"""--resume never unpickles arbitrary objects: a crafted last.ckpt is refused (and its payload
never runs) even with torch's opt-out variable set; a normal resume still works, and every
checkpoint load on the way passes weights_only=True."""

from __future__ import annotations

import os
import shlex

import pytest
import torch

from cpmlang.errors import CpmError
from cpmlang.models.train import load_checkpoint_safely, train_primitive


class _Payload:
    """Unpickling this runs a shell command (what the crafted checkpoint of the report did)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(self.marker)}",))


def _train(data, tmp_path, steps, resume=False):
    return train_primitive(
        "align",
        data_dir=data,
        config=None if resume else "tiny",
        max_steps=steps,
        out_dir=tmp_path / "out",
        run_dir=tmp_path / "run",
        resume=resume,
        progress=False,
        threads=1,
    )


@pytest.mark.parametrize("variable", ["TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", None])
def test_crafted_checkpoint_is_refused_and_its_payload_never_runs(synthetic_data, tmp_path, monkeypatch, variable):
    _train(synthetic_data, tmp_path, 2)
    checkpoint = tmp_path / "run" / "checkpoints" / "last.ckpt"
    marker = tmp_path / "pwned"
    genuine = torch.load(checkpoint, weights_only=True)
    genuine["callbacks"] = {"evil": _Payload(marker)}
    torch.save(genuine, checkpoint)
    crafted = checkpoint.read_bytes()
    if variable:
        monkeypatch.setenv(variable, "1")
        # The payload is real: torch's default load under the opt-out variable runs it.
        torch.load(checkpoint)
        assert marker.exists()
        marker.unlink()
    with pytest.raises(CpmError, match=r"last\.ckpt: refused to load this checkpoint.*could run code"):
        _train(synthetic_data, tmp_path, 4, resume=True)
    assert not marker.exists()
    assert checkpoint.read_bytes() == crafted  # refused before the Trainer: nothing wrote over it
    with pytest.raises(CpmError, match=r"last\.ckpt: refused"):
        load_checkpoint_safely(checkpoint)
    assert not marker.exists()


def test_resume_loads_only_with_weights_only(synthetic_data, tmp_path, monkeypatch):
    _train(synthetic_data, tmp_path, 3)
    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    calls = []
    original = torch.load

    def recording(*args, **kwargs):
        calls.append(kwargs.get("weights_only"))
        return original(*args, **kwargs)

    monkeypatch.setattr(torch, "load", recording)
    result = _train(synthetic_data, tmp_path, 5, resume=True)
    assert result.steps == 5  # continued from step 3
    assert calls and all(value is True for value in calls)


def test_unreadable_or_mismatched_checkpoint_is_a_clear_error(synthetic_data, tmp_path):
    _train(synthetic_data, tmp_path, 1)
    checkpoint = tmp_path / "run" / "checkpoints" / "last.ckpt"
    good = checkpoint.read_bytes()
    checkpoint.write_bytes(good[: len(good) // 2])
    with pytest.raises(CpmError, match=r"last\.ckpt: not a readable checkpoint"):
        _train(synthetic_data, tmp_path, 2, resume=True)
    state = torch.load(__import__("io").BytesIO(good), weights_only=True)
    state["state_dict"] = {k: v[:1] if v.ndim else v for k, v in state["state_dict"].items()}
    torch.save(state, checkpoint)
    with pytest.raises(CpmError, match=r"last\.ckpt: the checkpoint was trained with a different model config"):
        _train(synthetic_data, tmp_path, 2, resume=True)
    assert torch.load(checkpoint, weights_only=True)["global_step"] == state["global_step"]  # not overwritten
