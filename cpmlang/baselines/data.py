"""Training inputs the baselines build from demonstrations (the primitives read ``examples/``).

Every method trains on the same split file's demonstration ids (:func:`split_demonstrations`);
what differs is the view of a demonstration it learns from:

* whole objects in their object frames (PC-DDPM, Part-Aware PC-DDPM, Transformer-BC,
  TAX-Pose): :func:`object_cloud` on each object, poses between the object frames;
* part clouds in their part frames (the CPM ablations): :func:`part_cloud` per constraint.

Clouds are resampled to :data:`STORED_POINTS` once per demonstration (seeded by its id, as
``cpmlang.data.examples`` does) and subsampled to the config's ``num_points`` per access
(:class:`CloudDataset`), the primitives' only augmentation too. Part masks are float channels
in :data:`cpmlang.objects.catalog.PART_NAMES` order.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from cpmlang.errors import CpmError
from cpmlang.geometry.frames import frame_poses, frame_poses_to_world
from cpmlang.geometry.points import centred, resample_centred, resample_indices
from cpmlang.objects.catalog import PART_NAMES

__all__ = [
    "STORED_POINTS",
    "CloudDataset",
    "demo_rng",
    "object_cloud",
    "object_cloud_batch",
    "object_frame_poses",
    "object_frame_to_world",
    "object_tables",
    "part_cloud",
    "split_demonstrations",
]

STORED_POINTS = 512
MASK_CHANNELS = len(PART_NAMES)


@lru_cache(maxsize=4)
def _task_demonstrations(data_dir: str, task: str) -> tuple:
    from cpmlang.data.generate import load_demonstrations

    return tuple(load_demonstrations(data_dir, task))


def split_demonstrations(data_dir: str | Path, task: str, split: str) -> dict[str, list]:
    """The task's demonstrations in each part of a split: ``{"train", "val", "test"}``, by id.

    Loaded once per process and data folder (the harness evaluates many methods on one split).
    """
    from cpmlang.data.splits import load_split

    parts = load_split(data_dir, split)
    demos = _task_demonstrations(str(Path(data_dir).resolve()), task)
    by_id = {d.demo_id: d for d in demos}
    out = {key: sorted((by_id[i] for i in parts[key] if i in by_id), key=lambda d: d.demo_id) for key in ("train", "val", "test")}
    if not out["train"]:
        raise CpmError(f"{data_dir}: split {split!r} has no training demonstrations of task {task!r}")
    return out


def demo_rng(*keys: object) -> np.random.Generator:
    """A generator seeded by a stable hash of ``keys`` (a demo id and what is drawn)."""
    text = ":".join(str(k) for k in keys)
    return np.random.default_rng(int(hashlib.sha256(text.encode()).hexdigest()[:12], 16))


def catalogue_masks(observation) -> np.ndarray:
    """(N, len(PART_NAMES)) float32 part masks of an observation, in catalogue column order."""
    masks = np.zeros((len(observation.points), len(PART_NAMES)), dtype=np.float32)
    for j, name in enumerate(observation.part_names):
        if name in PART_NAMES:
            masks[:, PART_NAMES.index(name)] = observation.part_masks[:, j]
    return masks


def object_cloud(observation, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A whole object in its object frame, with its part masks as extra channels.

    Returns:
        (count, 3 + len(PART_NAMES)) float32 ``[x - c; masks]`` and the (3,) float64 object
        frame origin c (the centroid of *all* observed points, docs/formats.md, Conventions).
    """
    centroid = observation.centroid
    chosen = resample_indices(len(observation.points), count, rng)
    xyz = centred(observation.points[chosen], centroid)
    return np.concatenate([xyz, catalogue_masks(observation)[chosen]], axis=1), centroid


def object_cloud_batch(scene, count: int, num_samples: int, rng: np.random.Generator) -> tuple[Tensor, Tensor]:
    """``num_samples`` independent draws of both whole objects' object-frame points (no masks):
    anchor and function clouds, each (num_samples, count, 3) float32. The deterministic
    methods' K samples differ only through these draws."""
    clouds = [
        (object_cloud(scene.anchor, count, rng)[0][:, :3], object_cloud(scene.function, count, rng)[0][:, :3])
        for _ in range(num_samples)
    ]
    return torch.from_numpy(np.stack([a for a, _ in clouds])), torch.from_numpy(np.stack([f for _, f in clouds]))


def part_cloud(observation, part: str, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A part in its part frame: (count, 3) float32 centred points and the (3,) float64 centroid."""
    return resample_centred(observation.part_points(part), count, rng)


object_frame_poses = frame_poses  # world-frame key poses (..., 4, 4) between the two object frames
object_frame_to_world = frame_poses_to_world  # and back to world-frame poses, float64 numpy


def object_tables(demos: list, count: int = STORED_POINTS) -> dict[str, np.ndarray]:
    """Whole-object views of demonstrations: ``anchor_points``, ``function_points``
    (M, count, 3 + C) object-frame clouds with masks, ``poses`` (M, 2, 4, 4) object-frame key
    poses, and the object frames' world origins ``anchor_centroid``, ``function_centroid``."""
    columns: dict[str, list] = {
        k: [] for k in ("anchor_points", "function_points", "poses", "anchor_centroid", "function_centroid")
    }
    for demo in demos:
        scene = demo.to_scene()
        rng = demo_rng(demo.demo_id, "object-clouds")
        anchor, anchor_centroid = object_cloud(scene.anchor, count, rng)
        function, function_centroid = object_cloud(scene.function, count, rng)
        columns["anchor_points"].append(anchor)
        columns["function_points"].append(function)
        columns["poses"].append(object_frame_poses(demo.poses, anchor_centroid, function_centroid))
        columns["anchor_centroid"].append(anchor_centroid)
        columns["function_centroid"].append(function_centroid)
    channels = 3 + MASK_CHANNELS
    empty = {
        "anchor_points": (0, count, channels),
        "function_points": (0, count, channels),
        "poses": (0, 2, 4, 4),
        "anchor_centroid": (0, 3),
        "function_centroid": (0, 3),
    }
    return {k: np.stack(v) if v else np.zeros(empty[k]) for k, v in columns.items()}


class CloudDataset(Dataset):
    """Examples of named point clouds (subsampled per access) and other per-example arrays.

    Args:
        clouds: name -> (M, P, C) float32 arrays (e.g. ``anchor_points``, ``function_points``).
        values: name -> (M, ...) arrays passed through as float32 tensors (targets, offsets).
        num_points: points drawn from each cloud per access (without replacement if P allows).
        random: fresh points at every access (training), else one fixed draw per example and
            cloud (validation, so the loss is comparable between evaluations).
        seed: seed of the fixed draws.
    """

    def __init__(
        self, clouds: dict[str, np.ndarray], values: dict[str, np.ndarray], num_points: int, random: bool, seed: int = 0
    ) -> None:
        self.clouds = {k: torch.from_numpy(np.ascontiguousarray(v, dtype=np.float32)) for k, v in clouds.items()}
        self.values = {k: torch.from_numpy(np.ascontiguousarray(v, dtype=np.float32)) for k, v in values.items()}
        lengths = {len(v) for v in (*self.clouds.values(), *self.values.values())}
        if len(lengths) != 1:
            raise ValueError(f"every array must have the same number of examples, got {sorted(lengths)}")
        self.length = lengths.pop()
        self.num_points = num_points
        self.random = random
        self.fixed = None
        if not random:
            generator = torch.Generator().manual_seed(seed)
            self.fixed = [{k: self._draw(v.shape[1], generator) for k, v in self.clouds.items()} for _ in range(self.length)]

    def __len__(self) -> int:
        return self.length

    def _draw(self, P: int, generator: torch.Generator | None = None) -> Tensor:
        if self.num_points <= P:
            return torch.randperm(P, generator=generator)[: self.num_points]
        return torch.randint(0, P, (self.num_points,), generator=generator)

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        item = {k: v[i] for k, v in self.values.items()}
        for k, cloud in self.clouds.items():
            index = self.fixed[i][k] if self.fixed is not None else self._draw(cloud.shape[1])
            item[k] = cloud[i, index]
        return item
