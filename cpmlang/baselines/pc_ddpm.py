"""PC-DDPM and Part-Aware PC-DDPM (paper, appendix "Implementation Details for Baselines").

* ``pc_ddpm``: one conditional DDPM over the two key poses between the *object* frames of A and
  F, conditioned on the whole observed clouds. "The same architecture ... as the primitive
  diffusion models": it is a :class:`~cpmlang.models.denoiser.PrimitiveDenoiser` whose "parts"
  are the whole objects, trained with :class:`~cpmlang.models.module.PrimitiveModule`'s
  objective, saved with ``save_primitive``, and sampled by a
  :class:`~cpmlang.compose.sampler.ComposedSampler` with a single term.
* ``part_aware_pc_ddpm``: the same, but the point encoder reads ``[X; I]``, each point's
  coordinates and its multi-hot part mask (one channel per name of
  :data:`~cpmlang.objects.catalog.PART_NAMES`; parts may overlap). The encoders
  ``masked_pointnet`` and ``masked_pct`` registered here are PointNet and PCT with
  ``3 + mask_channels`` input channels (PCT still groups neighbours by the coordinates).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from cpmlang.baselines.base import PoseModel
from cpmlang.baselines.data import (
    MASK_CHANNELS,
    CloudDataset,
    object_cloud,
    object_tables,
    split_demonstrations,
)
from cpmlang.baselines.training import fit
from cpmlang.geometry import se3_log
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.encoders import PCTEncoder, PointNetEncoder, lbr, register_encoder
from cpmlang.models.module import PrimitiveModule
from cpmlang.models.normalization import TangentNormalizer

__all__ = ["PCDDPM", "MaskedPCT", "MaskedPointNet", "PartAwareDenoiser", "PartAwarePCDDPM"]


def _check_channels(points: Tensor, channels: int) -> None:
    if points.ndim != 3 or points.shape[-1] != channels:
        raise ValueError(f"expected point clouds of shape (B, P, {channels}) (xyz and part masks), got {tuple(points.shape)}")


@register_encoder("masked_pointnet")
class MaskedPointNet(PointNetEncoder):
    """PointNet over ``[x, y, z, mask_1 .. mask_C]`` per point: (B, P, 3 + C) -> (B, out_dim)."""

    def __init__(self, out_dim: int, widths=(64, 128, 256), norm: str = "none", mask_channels: int = MASK_CHANNELS) -> None:
        super().__init__(out_dim, widths, norm)
        self.mask_channels = int(mask_channels)
        self.mlp[0] = lbr(3 + self.mask_channels, int(next(iter(widths))), norm)

    def forward(self, points: Tensor) -> Tensor:
        _check_channels(points, 3 + self.mask_channels)
        return self.out(self.mlp(points).amax(dim=1))


@register_encoder("masked_pct")
class MaskedPCT(PCTEncoder):
    """PCT whose point embedding reads ``3 + C`` channels; sampling and grouping use xyz only."""

    def __init__(
        self,
        out_dim: int,
        widths=(64, 128, 256),
        centres=(256, 128),
        neighbours=(32, 32),
        attention_layers: int = 4,
        fuse_dim: int = 1024,
        norm: str = "batch",
        mask_channels: int = MASK_CHANNELS,
    ) -> None:
        super().__init__(out_dim, widths, centres, neighbours, attention_layers, fuse_dim, norm)
        self.mask_channels = int(mask_channels)
        self.embed[0] = lbr(3 + self.mask_channels, int(next(iter(widths))), norm)

    def forward(self, points: Tensor) -> Tensor:
        _check_channels(points, 3 + self.mask_channels)
        features = self.embed(points)
        xyz, features = self.group1(points[..., :3].contiguous(), features)
        _, x = self.group2(xyz, features)
        outs = []
        for layer in self.attention:
            x = layer(x)
            outs.append(x)
        fused = self.fuse(torch.cat(outs, dim=-1))
        return self.head(torch.cat([fused.amax(dim=1), fused.mean(dim=1)], dim=-1))


class PartAwareDenoiser(PrimitiveDenoiser):
    """A PrimitiveDenoiser whose clouds carry part-mask channels (its config's encoder must be
    ``masked_*``). Same state dict as the base class, so ``load_primitive`` reads its weights."""

    def encode_points(self, points: Tensor) -> Tensor:
        """Features (B, D) of clouds (B, P, 3 + C): centred xyz in metres, then the masks."""
        _check_channels(points, 3 + self.point_encoder.mask_channels)
        xyz = points[..., :3] * self.config.point_scale
        return self.point_encoder(torch.cat([xyz, points[..., 3:]], dim=-1))


class DiffusionModule(PrimitiveModule):
    """PrimitiveModule's objective on whole-object clouds, optionally with part masks."""

    def __init__(
        self,
        config: dict,
        normalizer_mean: list,
        normalizer_std: list,
        min_std: list,
        relation: str = "",
        part_aware: bool = False,
    ) -> None:
        super().__init__(config, normalizer_mean, normalizer_std, min_std, relation)
        if part_aware:
            self.denoiser = PartAwareDenoiser(self.model_config)


def _tangents(table: dict[str, np.ndarray]) -> np.ndarray:
    """se3_log of the key poses (M, 2, 6): the diffusion's targets before normalisation."""
    return se3_log(torch.from_numpy(table["poses"])).numpy()


class PCDDPM(PoseModel):
    """PC-DDPM: a PrimitiveDenoiser on the whole objects' clouds, in object frames."""

    name = "pc_ddpm"
    display_name = "PC-DDPM"
    part_aware = False

    def _config(self, config):
        if not self.part_aware:
            return config
        return config.replace(
            encoder=f"masked_{config.encoder}", encoder_options={**config.encoder_options, "mask_channels": MASK_CHANNELS}
        )

    def _clouds(self, table: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        keep = slice(None) if self.part_aware else slice(0, 3)
        return {k: table[k][..., keep] for k in ("anchor_points", "function_points")}

    def train(self, data_dir, split, task, config, run_dir, *, max_steps=None, max_time=None) -> Path:
        from cpmlang.models.io import save_primitive

        config = self._config(config)
        run_dir = Path(run_dir)
        artifacts = run_dir / "artifacts"
        demos = split_demonstrations(data_dir, task, split)
        train, val = object_tables(demos["train"]), object_tables(demos["val"])
        normalizer = TangentNormalizer.from_poses(train["poses"], config.min_std)
        train_set = CloudDataset(self._clouds(train), {"xi": _tangents(train)}, config.num_points, random=True)
        val_set = (
            CloudDataset(self._clouds(val), {"xi": _tangents(val)}, config.num_points, random=False, seed=config.seed)
            if len(val["poses"])
            else None
        )
        module = DiffusionModule(
            config.to_dict(),
            normalizer.mean.tolist(),
            normalizer.std.tolist(),
            list(normalizer.min_std),
            self.name,
            self.part_aware,
        )
        stats = fit(module, train_set, val_set, config, run_dir, max_steps, max_time)
        card = {"relation": self.name, "method": self.label, "task": task, "split": split, "training": stats}
        save_primitive(artifacts / "model", module.denoiser, normalizer, config, card, relation=self.name)
        self.write_info(artifacts, task, split, config, training=stats)
        self.load(artifacts)
        return artifacts

    def load(self, artifacts) -> PCDDPM:
        from cpmlang.models.io import load_primitive

        artifacts = Path(artifacts)
        self.read_info(artifacts)
        self.primitive = load_primitive(artifacts / "model")
        if self.part_aware:
            denoiser = PartAwareDenoiser(self.primitive.config)
            denoiser.load_state_dict(self.primitive.denoiser.state_dict())
            self.primitive.denoiser = denoiser.eval()
        return self

    def sample(self, scene, num_samples: int, seed: int) -> np.ndarray:
        from cpmlang.compose.sampler import ComposedSampler, ConstraintTerm

        rng = np.random.default_rng(seed)
        count = self.primitive.config.num_points
        anchor, anchor_centroid = object_cloud(scene.anchor, count, rng)
        function, function_centroid = object_cloud(scene.function, count, rng)
        clouds = self._clouds({"anchor_points": anchor, "function_points": function})
        # A monolithic model is a composition of one term whose "parts" are the whole objects.
        term = ConstraintTerm(
            self.name,
            1.0,
            self.primitive,
            torch.from_numpy(clouds["anchor_points"]),
            torch.from_numpy(clouds["function_points"]),
            torch.from_numpy(anchor_centroid),
            torch.from_numpy(function_centroid),
        )
        poses = ComposedSampler([term]).sample(num_samples, seed=seed, sampler=self.sampler, steps=self.sampler_steps)
        return poses.numpy()


class PartAwarePCDDPM(PCDDPM):
    """Part-Aware PC-DDPM: PC-DDPM whose encoder reads ``[X; I]`` (points and part masks)."""

    name = "part_aware_pc_ddpm"
    display_name = "Part-Aware PC-DDPM"
    part_aware = True
