"""Transformer-BC (paper, appendix "Implementation Details for Baselines"; StructFormer-style).

Both whole clouds, in their object frames, are encoded by the config's point encoder (PCT in the
paper's config) into one token each; a transformer encoder reads the two tokens, and a
transformer decoder predicts the N = 2 key poses autoregressively (teacher forcing in training,
greedy decoding at test time). Poses are regressed as z-scored 9-vectors
``[R e_1; R e_2; t]`` of the pose between the object frames (:mod:`~cpmlang.baselines.rotation6d`)
with a mean squared error, and decoded by Gram-Schmidt.

The model is deterministic: the K samples of a scene differ only through the random subsample
of the input points (``config.num_points`` of each cloud, drawn per sample), exactly the
model's own test-time variability; no artificial noise is added. This is why the baseline cannot
represent multimodal actions such as pouring from different sides.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from cpmlang.baselines.base import PoseModel
from cpmlang.baselines.data import (
    CloudDataset,
    object_cloud_batch,
    object_frame_to_world,
    object_tables,
    split_demonstrations,
)
from cpmlang.baselines.rotation6d import (
    POSE_DIM,
    VectorNormalizer,
    pose_to_vector,
    vector_to_pose,
)
from cpmlang.baselines.training import fit, load_network, save_network
from cpmlang.errors import CpmError
from cpmlang.models.config import ModelConfig
from cpmlang.models.encoders import build_encoder
from cpmlang.models.module import LossModule

__all__ = ["BCNetwork", "TransformerBC"]


class BCNetwork(nn.Module):
    """Point encoders + transformer encoder-decoder over the N key poses.

    Widths from the config: ``feature_dim`` is d_model (it must divide by ``num_heads``),
    ``num_layers`` encoder and decoder layers each, ``ff_dim`` their feed-forward width.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        d = config.feature_dim
        if d % config.num_heads:
            raise CpmError(f"transformer_bc: feature_dim {d} must be divisible by num_heads {config.num_heads}")
        self.config = config
        self.encoder = build_encoder(config.encoder, d, **config.encoder_options)
        self.role = nn.Parameter(torch.zeros(2, d))  # anchor, function
        self.start = nn.Parameter(torch.zeros(d))  # the decoder's first input
        self.step = nn.Parameter(torch.zeros(config.num_poses, d))
        nn.init.normal_(self.role, std=0.02)
        nn.init.normal_(self.start, std=0.02)
        nn.init.normal_(self.step, std=0.02)
        self.pose_in = nn.Sequential(nn.Linear(POSE_DIM, config.pose_hidden_dim), nn.ReLU(), nn.Linear(config.pose_hidden_dim, d))
        self.transformer = nn.Transformer(
            d_model=d,
            nhead=config.num_heads,
            num_encoder_layers=config.num_layers,
            num_decoder_layers=config.num_layers,
            dim_feedforward=config.ff_dim,
            dropout=config.dropout,
            batch_first=True,
        )
        self.head = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, POSE_DIM))

    def memory(self, anchor: Tensor, function: Tensor) -> Tensor:
        """Encoded scene tokens (B, 2, d) from object-frame clouds (B, P, 3) in metres."""
        scale = self.config.point_scale
        tokens = torch.stack([self.encoder(anchor * scale), self.encoder(function * scale)], dim=1) + self.role
        return self.transformer.encoder(tokens)

    def decode(self, memory: Tensor, previous: Tensor) -> Tensor:
        """Predictions (B, n + 1, 9) given the first n poses ``previous`` (B, n, 9)."""
        B, n = memory.shape[0], previous.shape[1]
        inputs = torch.cat([self.start.expand(B, 1, -1), self.pose_in(previous)], dim=1) + self.step[: n + 1]
        mask = nn.Transformer.generate_square_subsequent_mask(n + 1, dtype=inputs.dtype)
        return self.head(self.transformer.decoder(inputs, memory, tgt_mask=mask, tgt_is_causal=True))

    def forward(self, anchor: Tensor, function: Tensor, targets: Tensor) -> Tensor:
        """Teacher-forced predictions (B, N, 9) of normalised targets (B, N, 9)."""
        return self.decode(self.memory(anchor, function), targets[:, :-1])

    @torch.no_grad()
    def generate(self, anchor: Tensor, function: Tensor) -> Tensor:
        """Greedy autoregressive decoding: normalised poses (B, N, 9)."""
        memory = self.memory(anchor, function)
        poses = torch.zeros(anchor.shape[0], 0, POSE_DIM, dtype=memory.dtype)
        for _ in range(self.config.num_poses):
            poses = torch.cat([poses, self.decode(memory, poses)[:, -1:]], dim=1)
        return poses


class BCModule(LossModule):
    """Mean squared error on the normalised pose vectors, teacher forcing."""

    def __init__(self, config: dict) -> None:
        super().__init__()
        self.model_config = ModelConfig.from_dict(config)
        self.network = BCNetwork(self.model_config)

    def loss(self, batch, generator=None) -> Tensor:
        # Deterministic: teacher forcing draws nothing, so the generator is not needed.
        prediction = self.network(batch["anchor_points"], batch["function_points"], batch["z"])
        return F.mse_loss(prediction.float(), batch["z"].float())


class TransformerBC(PoseModel):
    """Transformer-BC: deterministic regression of the two key poses."""

    name = "transformer_bc"
    display_name = "Transformer-BC"

    def train(self, data_dir, split, task, config, run_dir, *, max_steps=None, max_time=None) -> Path:
        run_dir = Path(run_dir)
        artifacts = run_dir / "artifacts"
        demos = split_demonstrations(data_dir, task, split)
        tables = {part: object_tables(demos[part]) for part in ("train", "val")}
        normalizer = VectorNormalizer.from_vectors(pose_to_vector(torch.from_numpy(tables["train"]["poses"])))
        sets = []
        for part, random in (("train", True), ("val", False)):
            table = tables[part]
            z = normalizer.normalize(pose_to_vector(torch.from_numpy(table["poses"]))).numpy()
            clouds = {k: table[k][..., :3] for k in ("anchor_points", "function_points")}
            sets.append(CloudDataset(clouds, {"z": z}, config.num_points, random=random, seed=config.seed) if len(z) else None)
        module = BCModule(config.to_dict())
        stats = fit(module, sets[0], sets[1], config, run_dir, max_steps, max_time)
        save_network(
            artifacts / "model",
            module.network,
            {"model": config.to_dict(), "normalizer": normalizer.to_dict(), "training": stats},
        )
        self.write_info(artifacts, task, split, config, training=stats)
        self.load(artifacts)
        return artifacts

    def load(self, artifacts) -> TransformerBC:
        artifacts = Path(artifacts)
        self.read_info(artifacts)
        self.network, info = load_network(artifacts / "model", lambda i: BCNetwork(ModelConfig.from_dict(i["model"])))
        self.normalizer = VectorNormalizer.from_dict(info["normalizer"])
        return self

    def sample(self, scene, num_samples: int, seed: int) -> np.ndarray:
        anchor, function = object_cloud_batch(scene, self.network.config.num_points, num_samples, np.random.default_rng(seed))
        poses = vector_to_pose(self.normalizer.denormalize(self.network.generate(anchor, function).double()))
        return object_frame_to_world(poses, scene.anchor.centroid, scene.function.centroid)
