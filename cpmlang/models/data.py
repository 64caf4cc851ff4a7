"""Reading the training examples of one relation and the demonstration splits (numpy only).

Format (written by ``cpmlang data generate``)::

    <data_dir>/examples/<relation>.npz
        anchor_points      float32 (M, P, 3)   anchor part, centred at its centroid (part frame)
        function_points    float32 (M, P, 3)   function part, likewise
        poses              float64 (M, 2, 4, 4) start and end: F's part frame -> A's part frame
        demo_ids           str (M,)            the demonstration each example comes from
        function_category, anchor_category, skill   str (M,)
    <data_dir>/splits/<split>.json
        {"name": ..., "train": [demo ids], "val": [demo ids], "test": [demo ids]}

Split names are ``instance`` and ``category-<name>`` on disk; the command line writes
``instance`` or ``category:<name>``. An example belongs to the split part holding its demo id.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cpmlang.errors import CpmError

__all__ = ["RelationExamples", "Split", "load_examples", "load_split", "split_file_name", "available_relations"]

_REQUIRED = ("anchor_points", "function_points", "poses", "demo_ids")
_OPTIONAL_STR = ("function_category", "anchor_category", "skill")


@dataclass
class RelationExamples:
    """All examples of one relation, as read from its ``.npz`` (M examples of P points)."""

    relation: str
    path: Path
    anchor_points: np.ndarray  # float32 (M, P, 3)
    function_points: np.ndarray  # float32 (M, P, 3)
    poses: np.ndarray  # float64 (M, N, 4, 4)
    demo_ids: np.ndarray  # str (M,)
    extra: dict[str, np.ndarray]  # the optional str (M,) keys present

    def __len__(self) -> int:
        return len(self.demo_ids)

    def subset(self, mask: np.ndarray) -> "RelationExamples":
        return RelationExamples(
            self.relation,
            self.path,
            self.anchor_points[mask],
            self.function_points[mask],
            self.poses[mask],
            self.demo_ids[mask],
            {k: v[mask] for k, v in self.extra.items()},
        )


@dataclass
class Split:
    """A demonstration split: the demo ids of each part (``val`` may be empty)."""

    name: str
    path: Path
    train: list[str]
    val: list[str]
    test: list[str]


def available_relations(data_dir: str | Path) -> list[str]:
    """Relations with an examples file under ``data_dir``."""
    return sorted(p.stem for p in (Path(data_dir) / "examples").glob("*.npz"))


def load_examples(data_dir: str | Path, relation: str) -> RelationExamples:
    """Read and check ``<data_dir>/examples/<relation>.npz``.

    Raises:
        CpmError: the file is missing (telling the user to run ``cpmlang data generate``),
            unreadable, or a key is missing or has the wrong shape or dtype.
    """
    path = Path(data_dir) / "examples" / f"{relation}.npz"
    if not path.is_file():
        known = available_relations(data_dir)
        have = f" (it has examples for: {', '.join(known)})" if known else ""
        raise CpmError(
            f"{path}: no training examples for relation {relation!r}{have}; "
            f"run `cpmlang data generate` first (and pass --data DIR if the data lives elsewhere)"
        )
    try:
        with np.load(path, allow_pickle=False) as archive:
            data = {key: archive[key] for key in archive.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
        raise CpmError(
            f"{path}: cannot read the examples file ({error}); regenerate it with `cpmlang data generate`"
        ) from None
    for key in _REQUIRED:
        if key not in data:
            raise CpmError(f"{path}: missing key {key!r} (keys present: {', '.join(sorted(data))})")
    anchor, function, poses, ids = (data[k] for k in _REQUIRED)
    M = len(ids)
    if M == 0:
        raise CpmError(f"{path}: contains no examples")
    for key, array in (("anchor_points", anchor), ("function_points", function)):
        if array.ndim != 3 or array.shape[0] != M or array.shape[2] != 3 or array.shape[1] < 1:
            raise CpmError(f"{path}: {key} must have shape ({M}, P, 3), got {array.shape}")
        if not np.issubdtype(array.dtype, np.floating):
            raise CpmError(f"{path}: {key} must be floating point, got {array.dtype}")
    if poses.ndim != 4 or poses.shape[0] != M or poses.shape[2:] != (4, 4):
        raise CpmError(f"{path}: poses must have shape ({M}, N, 4, 4), got {poses.shape}")
    if ids.ndim != 1 or ids.dtype.kind not in "US":
        raise CpmError(f"{path}: demo_ids must be a string array of shape ({M},), got {ids.dtype} {ids.shape}")
    for key, array in (("anchor_points", anchor), ("function_points", function), ("poses", poses)):
        if not np.isfinite(array).all():
            raise CpmError(f"{path}: {key} contains non-finite values")
    extra = {k: data[k].astype(str) for k in _OPTIONAL_STR if k in data and len(data[k]) == M}
    return RelationExamples(
        relation=relation,
        path=path,
        anchor_points=np.ascontiguousarray(anchor, dtype=np.float32),
        function_points=np.ascontiguousarray(function, dtype=np.float32),
        poses=np.asarray(poses, dtype=np.float64),
        demo_ids=ids.astype(str),
        extra=extra,
    )


def split_file_name(split: str) -> str:
    """File stem of a split: ``instance`` -> ``instance``, ``category:mug`` -> ``category-mug``."""
    split = split.strip()
    if split.startswith("category:"):
        name = split.split(":", 1)[1]
        if not name:
            raise CpmError("split 'category:' needs a category name, e.g. category:mug")
        return f"category-{name}"
    return split


def load_split(data_dir: str | Path, split: str) -> Split:
    """Read ``<data_dir>/splits/<split>.json`` (``split`` in CLI or file form)."""
    stem = split_file_name(split)
    path = Path(data_dir) / "splits" / f"{stem}.json"
    if not path.is_file():
        known = sorted(p.stem for p in (Path(data_dir) / "splits").glob("*.json"))
        cli = [k.replace("category-", "category:", 1) for k in known]
        have = f"; available: {', '.join(cli)}" if cli else "; run `cpmlang data generate` first"
        raise CpmError(f"{path}: no split {split!r}{have}")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CpmError(f"{path}: cannot read the split file: {error}") from None
    if not isinstance(data, dict):
        raise CpmError(f"{path}: expected a JSON object with train, val and test lists")
    parts = {}
    for key in ("train", "val", "test"):
        value = data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise CpmError(f"{path}: {key!r} must be a list of demo id strings")
        parts[key] = value
    if not parts["train"]:
        raise CpmError(f"{path}: the split has no training demonstrations")
    return Split(name=str(data.get("name", stem)), path=path, **parts)


def choose_validation_ids(train_ids: list[str], fraction: float, seed: int) -> list[str]:
    """Deterministically hold out ``fraction`` of ``train_ids`` (at least one if there are two
    or more), for splits whose val list is empty."""
    ids = sorted(set(train_ids))
    if len(ids) < 2 or fraction <= 0:
        return []
    count = min(len(ids) - 1, max(1, int(round(fraction * len(ids)))))
    order = np.random.default_rng(seed).permutation(len(ids))
    return sorted(ids[i] for i in order[:count])
