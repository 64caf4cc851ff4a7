"""Lightning wrappers: ``PrimitiveModule`` (the training objective) and ``PrimitiveDataModule``.

The objective is the paper's (sec. 3.2): draw t uniformly, noise the normalised tangent poses
z0 with the shared :class:`~cpmlang.models.schedule.NoiseSchedule`, and regress the noise with a
Huber loss. The Trainer owns devices, precision, gradient clipping, logging, checkpoints and the
distributed strategy (Lightning's ``backbone_image_classifier.py`` pattern).

Augmentation: only random subsampling of each part's P = 512 points to ``num_points``. No
random yaw: part frames share the world's orientation, and relations such as ``facing_up`` or
``tilt`` are defined relative to gravity, so rotating an example would change its meaning.
"""

from __future__ import annotations

from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor
from torch.utils.data import DataLoader, Dataset

from cpmlang.errors import CpmError
from cpmlang.geometry.se3 import se3_log
from cpmlang.models.config import ModelConfig
from cpmlang.models.data import (
    RelationExamples,
    choose_validation_ids,
    load_examples,
    load_split,
)
from cpmlang.models.denoiser import PrimitiveDenoiser
from cpmlang.models.normalization import DEFAULT_MIN_STD, TangentNormalizer

__all__ = ["LossModule", "PrimitiveModule", "PrimitiveDataModule", "PrimitiveExamples"]


class LossModule(pl.LightningModule):
    """A LightningModule defined by its loss: the training and validation steps and the Adam
    optimiser that every network of cpmlang (primitives, ablations, baselines) shares.

    Subclasses set ``self.model_config`` (a :class:`ModelConfig`: learning rate, weight decay)
    and implement :meth:`loss`. Class attributes: ``batch_key``, a batch entry whose first
    dimension is the batch size; ``optimised``, the attribute holding the trained networks.
    """

    batch_key: str = "z"
    optimised: str = "network"

    def loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        """The scalar loss of a batch; ``generator``, when given, fixes its random draws."""
        raise NotImplementedError

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        loss = self.loss(batch)
        self.log("train_loss", loss, prog_bar=True, batch_size=batch[self.batch_key].shape[0])
        return loss

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        # Fixed timesteps and noise per batch, so val_loss moves only when the model does.
        loss = self.loss(batch, torch.Generator().manual_seed(1000 + batch_idx))
        self.log("val_loss", loss, prog_bar=True, sync_dist=True, batch_size=batch[self.batch_key].shape[0])
        return loss

    def configure_optimizers(self):
        parameters = getattr(self, self.optimised).parameters()
        return torch.optim.Adam(parameters, lr=self.model_config.lr, weight_decay=self.model_config.weight_decay)


class PrimitiveExamples(Dataset):
    """Examples as dicts of tensors, each part cloud subsampled to ``num_points``.

    Items: ``anchor_points`` (n, 3), ``function_points`` (n, 3) float32 and ``xi`` (N, 6)
    float32, the tangent vectors ``se3_log`` of the N key poses (computed once, in float64).

    Args:
        examples: the relation's examples (or a subset).
        num_points: n. Drawn without replacement when n <= P, with replacement otherwise.
        random: draw a fresh subset at every access (training); else a fixed subset per
            example (validation: the loss is then comparable between epochs).
        seed: seed of the fixed subsets.
    """

    def __init__(self, examples: RelationExamples, num_points: int, random: bool, seed: int = 0) -> None:
        self.anchor = torch.from_numpy(examples.anchor_points)
        self.function = torch.from_numpy(examples.function_points)
        self.xi = se3_log(torch.from_numpy(examples.poses)).to(torch.float32)
        self.num_points = num_points
        self.random = random
        self.fixed = None
        if not random:
            generator = torch.Generator().manual_seed(seed)
            self.fixed = [
                (self._draw(self.anchor.shape[1], generator), self._draw(self.function.shape[1], generator))
                for _ in range(len(self))
            ]

    def __len__(self) -> int:
        return len(self.xi)

    def _draw(self, P: int, generator: torch.Generator | None = None) -> Tensor:
        if self.num_points <= P:
            return torch.randperm(P, generator=generator)[: self.num_points]
        return torch.randint(0, P, (self.num_points,), generator=generator)

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        if self.random:
            ia, if_ = self._draw(self.anchor.shape[1]), self._draw(self.function.shape[1])
        else:
            ia, if_ = self.fixed[i]
        return {"anchor_points": self.anchor[i, ia], "function_points": self.function[i, if_], "xi": self.xi[i]}


class PrimitiveDataModule(pl.LightningDataModule):
    """Train/val examples of one relation under one split.

    Train and val come from the split file's demo ids. If its ``val`` list is empty (or none of
    its val demos contain this relation), ``val_fraction`` of the training demonstrations that
    contain the relation are held out, chosen deterministically from ``seed``. Test demos are
    never loaded. The normaliser's statistics come from the training part only.

    Args:
        data_dir: the data directory (holding ``examples/`` and ``splits/``).
        relation: the relation (primitive) name.
        split: ``instance``, ``category:<name>`` or ``category-<name>``.
        num_points, batch_size, num_workers, val_fraction, seed: see ``ModelConfig``.
        min_std: the normaliser's floors (6,).
        keyposes: train on this many key poses: the examples' own (None), or 2 for the start
            and end of examples with more.
    """

    def __init__(
        self,
        data_dir: str | Path,
        relation: str,
        split: str = "instance",
        num_points: int = 512,
        batch_size: int = 64,
        num_workers: int = 0,
        val_fraction: float = 0.1,
        seed: int = 0,
        min_std: tuple[float, ...] = DEFAULT_MIN_STD,
        keyposes: int | None = None,
    ) -> None:
        super().__init__()
        data_dir = str(
            data_dir
        )  # plain types only: --resume loads checkpoints with weights_only=True (train.load_checkpoint_safely)
        min_std = [float(x) for x in min_std]
        self.save_hyperparameters()
        self.data_dir = Path(data_dir)
        self.relation = relation
        self.split = split
        self.num_points = num_points
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.val_fraction = val_fraction
        self.seed = seed
        self.min_std = tuple(min_std)
        self.keyposes = keyposes
        self.train_set: PrimitiveExamples | None = None
        self.val_set: PrimitiveExamples | None = None
        self.normalizer: TangentNormalizer | None = None
        self.summary: dict = {}

    @classmethod
    def from_config(
        cls, data_dir: str | Path, relation: str, split: str, config: ModelConfig, keyposes: int | None = None
    ) -> PrimitiveDataModule:
        return cls(
            data_dir,
            relation,
            split,
            num_points=config.num_points,
            batch_size=config.batch_size,
            num_workers=config.num_workers,
            val_fraction=config.val_fraction,
            seed=config.seed,
            min_std=list(config.min_std),
            keyposes=keyposes,
        )

    def setup(self, stage: str | None = None) -> None:
        if self.train_set is not None:
            return
        examples = load_examples(self.data_dir, self.relation)
        count = examples.poses.shape[1]
        if self.keyposes is not None and self.keyposes != count:
            if self.keyposes != 2:
                raise CpmError(
                    f"{examples.path}: its examples have {count} key poses; a model of {self.keyposes} cannot be "
                    "trained from them (2, their start and end, can)"
                )
            examples.poses = examples.poses[:, [0, -1]]
        split = load_split(self.data_dir, self.split)
        present = set(examples.demo_ids.tolist())
        train_ids = [d for d in split.train if d in present]
        val_ids = [d for d in split.val if d in present]
        held_out = False
        if not val_ids:
            val_ids = choose_validation_ids(train_ids, self.val_fraction, self.seed)
            held_out = bool(val_ids)
        train_ids = sorted(set(train_ids) - set(val_ids))
        train_mask = np.isin(examples.demo_ids, train_ids)
        val_mask = np.isin(examples.demo_ids, val_ids)
        if not train_mask.any():
            raise CpmError(
                f"{examples.path}: none of its {len(examples)} examples belongs to the training part of "
                f"split {split.name!r} ({split.path})"
            )
        train, val = examples.subset(train_mask), examples.subset(val_mask)
        self.normalizer = TangentNormalizer.from_poses(train.poses, self.min_std)
        self.train_set = PrimitiveExamples(train, self.num_points, random=True)
        self.val_set = PrimitiveExamples(val, self.num_points, random=False, seed=self.seed) if len(val) else None
        self.summary = {
            "examples_file": str(examples.path),
            "split": split.name,
            "split_file": str(split.path),
            "train_examples": int(train_mask.sum()),
            "val_examples": int(val_mask.sum()),
            "train_demos": len(set(train.demo_ids.tolist())),
            "val_demos": len(set(val.demo_ids.tolist())),
            "val_held_out_from_train": held_out,
            "excluded_examples": int(len(examples) - train_mask.sum() - val_mask.sum()),
            "points_per_part": int(examples.anchor_points.shape[1]),
            "keyposes": int(examples.poses.shape[1]),
        }
        for key in ("function_category", "anchor_category", "skill"):
            if key in train.extra:
                self.summary[f"train_{key}"] = sorted(set(train.extra[key].tolist()))

    def train_dataloader(self) -> DataLoader:
        return DataLoader(
            self.train_set,
            batch_size=self.batch_size,
            shuffle=True,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            drop_last=len(self.train_set) >= 4 * self.batch_size,  # avoid a tiny, noisy last batch
        )

    def val_dataloader(self) -> DataLoader | list:
        if self.val_set is None:
            return []
        return DataLoader(self.val_set, batch_size=self.batch_size, shuffle=False, num_workers=0)


class PrimitiveModule(LossModule):
    """The denoiser, its noise schedule and normaliser, and the DDPM training objective.

    Args:
        config: ``ModelConfig.to_dict()`` (a dict, so ``save_hyperparameters`` stores it plainly
            in checkpoints and ``--resume`` rebuilds the same model).
        normalizer_mean, normalizer_std: the normaliser's statistics (N, 6) as nested lists.
        min_std: the floors that produced ``normalizer_std``.
        relation: the primitive's name (for the record).
    """

    batch_key = "xi"
    optimised = "denoiser"

    def __init__(
        self,
        config: dict,
        normalizer_mean: list,
        normalizer_std: list,
        min_std: list | tuple = DEFAULT_MIN_STD,
        relation: str = "",
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.model_config = ModelConfig.from_dict(config)
        self.denoiser = PrimitiveDenoiser(self.model_config)
        self.schedule = self.model_config.make_schedule()
        # Kept out of the module's buffers: Lightning's precision plugins may cast buffers, and
        # the statistics must stay float64 for export.
        self.normalizer = TangentNormalizer(
            torch.tensor(normalizer_mean, dtype=torch.float64),
            torch.tensor(normalizer_std, dtype=torch.float64),
            min_std=tuple(min_std),
        )
        self.relation = relation

    @classmethod
    def from_parts(cls, config: ModelConfig, normalizer: TangentNormalizer, relation: str = "") -> PrimitiveModule:
        return cls(
            config.to_dict(),
            normalizer.mean.tolist(),
            normalizer.std.tolist(),
            list(normalizer.min_std),
            relation,
        )

    # -- objective -----------------------------------------------------------------------------

    def diffusion_loss(self, batch: dict[str, Tensor], generator: torch.Generator | None = None) -> Tensor:
        """Loss on the predicted noise for one batch; ``generator`` fixes t and the noise."""
        z0 = self.normalizer.normalize(batch["xi"])  # (B, N, 6)
        B = z0.shape[0]
        if generator is None:
            t = self.schedule.sample_timesteps(B, device=z0.device)
            noise = torch.randn_like(z0)
        else:
            t = self.schedule.sample_timesteps(B, generator=generator).to(z0.device)
            noise = torch.randn(z0.shape, generator=generator, dtype=z0.dtype).to(z0.device)
        z_t = self.schedule.add_noise(z0, noise, t)
        eps = self.denoiser(z_t, t, batch["anchor_points"], batch["function_points"])
        if self.model_config.loss == "huber":
            return F.huber_loss(eps.float(), noise.float(), delta=self.model_config.huber_delta)
        return F.mse_loss(eps.float(), noise.float())

    loss = diffusion_loss
