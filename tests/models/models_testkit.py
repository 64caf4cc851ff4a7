"""Helpers of the model tests: a small synthetic producer of the training-data format.

``write_synthetic_data`` writes exactly what ``cpmlang data generate`` writes (see
``cpmlang/models/data.py``): ``examples/<relation>.npz`` and ``splits/<split>.json``. Part clouds
are random boxes; the key poses depend on the clouds (the function part sits on top of the
anchor part, then tilts by an angle set by the anchor's width), so a model has something to
learn from the points.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

FUNCTION_CATEGORIES = ("mug", "cup", "pan")


def _box_cloud(rng: np.random.Generator, size: np.ndarray, points: int) -> np.ndarray:
    cloud = (rng.random((points, 3)) - 0.5) * size
    return (cloud - cloud.mean(0)).astype(np.float32)


def _rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def synthetic_examples(num_demos: int, points: int = 512, seed: int = 0) -> dict[str, np.ndarray]:
    """Arrays of one relation's examples file for ``num_demos`` demonstrations (one each)."""
    rng = np.random.default_rng(seed)
    anchor, function, poses = [], [], []
    for _ in range(num_demos):
        a_size = rng.uniform([0.06, 0.06, 0.03], [0.14, 0.14, 0.10])
        f_size = rng.uniform([0.04, 0.04, 0.05], [0.08, 0.08, 0.12])
        anchor.append(_box_cloud(rng, a_size, points))
        function.append(_box_cloud(rng, f_size, points))
        start = np.eye(4)
        start[:3, 3] = [0.0, 0.0, a_size[2] / 2 + f_size[2] / 2 + 0.02]
        end = np.eye(4)
        end[:3, :3] = _rot_y(1.0 + 4.0 * (a_size[0] - 0.1))
        end[:3, 3] = [a_size[0] / 2, 0.0, a_size[2] / 2 + 0.03]
        poses.append(np.stack([start, end]))
    ids = np.array([f"demo-{i:04d}" for i in range(num_demos)])
    return {
        "anchor_points": np.stack(anchor),
        "function_points": np.stack(function),
        "poses": np.stack(poses).astype(np.float64),
        "demo_ids": ids,
        "function_category": np.array([FUNCTION_CATEGORIES[i % 3] for i in range(num_demos)]),
        "anchor_category": np.array(["bowl"] * num_demos),
        "skill": np.array(["pour"] * num_demos),
    }


def write_synthetic_data(
    root: Path,
    relations: tuple[str, ...] = ("align",),
    num_demos: int = 40,
    points: int = 512,
    seed: int = 0,
    val_in_instance_split: bool = False,
) -> Path:
    """Write a data directory with one examples file per relation and the splits
    ``instance`` (80/20; val ids only if ``val_in_instance_split``) and
    ``category-<c>`` for each function category (all of ``c`` held out as test)."""
    root = Path(root)
    (root / "examples").mkdir(parents=True, exist_ok=True)
    (root / "splits").mkdir(parents=True, exist_ok=True)
    arrays = None
    for k, relation in enumerate(relations):
        arrays = synthetic_examples(num_demos, points, seed + k)
        np.savez(root / "examples" / f"{relation}.npz", **arrays)
    ids = [str(x) for x in arrays["demo_ids"]]
    cut = int(0.8 * len(ids))
    train, test = ids[:cut], ids[cut:]
    val = []
    if val_in_instance_split:
        val, train = train[:4], train[4:]
    (root / "splits" / "instance.json").write_text(json.dumps({"name": "instance", "train": train, "val": val, "test": test}))
    categories = arrays["function_category"]
    for c in FUNCTION_CATEGORIES:
        held = [i for i, cat in zip(ids, categories) if cat == c]
        rest = [i for i in ids if i not in held]
        (root / "splits" / f"category-{c}.json").write_text(
            json.dumps({"name": f"category-{c}", "train": rest, "val": [], "test": held})
        )
    return root


# Encoder options that keep every registered encoder tiny (tests build each one).
TINY_ENCODER_OPTIONS = {
    "pointnet": {"widths": [8, 16]},
    "pct": {"widths": [8, 8, 16], "centres": [16, 8], "neighbours": [4, 4], "attention_layers": 2, "fuse_dim": 16},
}
