"""Reading the training examples of one relation and the demonstration splits (numpy only).

Format (written by ``cpmlang data generate``)::

    <data_dir>/examples/<relation>.npz
        anchor_points      float32 (M, P, 3)   anchor part, centred at its centroid (part frame)
        function_points    float32 (M, P, 3)   function part, likewise
        poses              float64 (M, N, 4, 4) the key poses (start, ..., end; N = 2 unless the
                                               demonstrations have more): F's part frame -> A's part frame
        demo_ids           str (M,)            the demonstration each example comes from
        function_category, anchor_category, skill   str (M,)
    <data_dir>/splits/<split>.json
        {"name": ..., "train": [demo ids], "val": [demo ids], "test": [demo ids]}

Split names are ``instance`` and ``category-<name>`` on disk; the command line writes
``instance`` or ``category:<name>``. An example belongs to the split part holding its demo id.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cpmlang.errors import CpmError

__all__ = [
    "RelationExamples",
    "Split",
    "examples_keyposes",
    "load_examples",
    "load_split",
    "split_file_name",
    "available_relations",
]

# Splits have one home, cpmlang.data.splits; re-exported here for the training code.
from cpmlang.data.splits import Split, load_split, split_file_name  # noqa: E402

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

    def subset(self, mask: np.ndarray) -> RelationExamples:
        return RelationExamples(
            self.relation,
            self.path,
            self.anchor_points[mask],
            self.function_points[mask],
            self.poses[mask],
            self.demo_ids[mask],
            {k: v[mask] for k, v in self.extra.items()},
        )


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
        raise CpmError(f"{path}: cannot read the examples file ({error}); regenerate it with `cpmlang data generate`") from None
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


def choose_validation_ids(train_ids: list[str], fraction: float, seed: int) -> list[str]:
    """Deterministically hold out ``fraction`` of ``train_ids`` (at least one if there are two
    or more), for splits whose val list is empty."""
    ids = sorted(set(train_ids))
    if len(ids) < 2 or fraction <= 0:
        return []
    count = min(len(ids) - 1, max(1, int(round(fraction * len(ids)))))
    order = np.random.default_rng(seed).permutation(len(ids))
    return sorted(ids[i] for i in order[:count])


def examples_keyposes(data_dir: str | Path, relation: str) -> int | None:
    """How many key poses the examples of ``relation`` under ``data_dir`` have (None when there
    is no readable examples file; :func:`load_examples` then says why)."""
    path = Path(data_dir) / "examples" / f"{relation}.npz"
    try:
        with np.load(path, allow_pickle=False) as archive:
            shape = archive["poses"].shape
    except Exception:  # noqa: BLE001 - load_examples reports the problem
        return None
    return int(shape[1]) if len(shape) == 4 else None
