"""Where training runs: CPU unless CPMLANG_ACCELERATOR says otherwise."""

from __future__ import annotations

import pytest

from cpmlang.errors import CpmError
from cpmlang.models.train import trainer_accelerator


def test_trainer_accelerator_defaults_to_cpu_and_names_the_variable(monkeypatch):
    monkeypatch.delenv("CPMLANG_ACCELERATOR", raising=False)
    assert trainer_accelerator() == "cpu"
    monkeypatch.setenv("CPMLANG_ACCELERATOR", "auto")
    assert trainer_accelerator() == "auto"
    monkeypatch.setenv("CPMLANG_ACCELERATOR", "tpu")
    with pytest.raises(CpmError, match="CPMLANG_ACCELERATOR='tpu'"):
        trainer_accelerator()
