"""Fixtures of the model tests (helpers live in ``models_testkit.py``, a unique module name
so that no other test directory's ``conftest`` can shadow them)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from models_testkit import TINY_ENCODER_OPTIONS, write_synthetic_data

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def synthetic_data(tmp_path_factory) -> Path:
    """A data directory with relation ``align`` (40 demos) and the standard splits."""
    return write_synthetic_data(tmp_path_factory.mktemp("data"))


@pytest.fixture
def tiny_config():
    """``tiny_config(encoder="pointnet", **overrides)``: the ``tiny`` preset with that encoder."""
    from cpmlang.models.config import preset

    def make(encoder: str = "pointnet", **overrides):
        return preset("tiny").replace(encoder=encoder, encoder_options=TINY_ENCODER_OPTIONS[encoder], **overrides)

    return make
