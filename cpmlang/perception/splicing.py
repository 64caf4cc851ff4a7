"""Spliced tools: one tool's head on another category's body, to train the segmenter (issue 14).

A segmenter trained on nine tool categories learns each category's head as a whole: a knife's
head is its thin flat blade, a spoon's body is its thin flat handle, and on a category it never
saw (a fork) it may well call the handle the head. Spliced clouds break that shortcut: a
spoon's bowl on a screwdriver's grip, a knife's blade on a marker's barrel. The head is then
whatever sits at the end of a body, and the body whatever the hand would hold, so which end is
the head can no longer be read off the category.

A splice is made from two rendered training clouds (so it keeps their partial views, noise and
dropout), each put in its tool frame: x along the tool's principal horizontal axis towards its
head, the origin where its head begins, y across, z up from the lowest point (a tool lies on
the table). The head donor's head points (with their tip labels) and the body donor's body
points are joined at the origin, each centred across at the join and resting on the table, and
the result is resampled to the training size. The labels stay exact: every point keeps its
donor's.
"""

from __future__ import annotations

import numpy as np

from cpmlang.geometry.points import centred, resample_covering
from cpmlang.objects.catalog import CATEGORIES, PART_NAMES

MIN_PART_POINTS = 8  # a donor's part with fewer points (occluded, dropped out) is not used
JOIN_BAND = 0.02  # metres either side of the join whose points centre each part across


def tool_frame(points: np.ndarray, head: np.ndarray) -> np.ndarray:
    """A tool cloud (N, 3) in its tool frame (module docstring) given its ``head`` mask (N,)."""
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    axis = np.linalg.svd(xy, full_matrices=False)[2][0]
    along = xy @ axis
    if along[head].mean() < along.mean():
        axis, along = -axis, -along
    across = xy @ np.array([-axis[1], axis[0]])
    return np.stack([along - along[head].min(), across, points[:, 2] - points[:, 2].min()], axis=1)


def _part_at_join(frame: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The points of ``keep`` in ``frame``, centred across on those within JOIN_BAND of the join
    and resting on the table."""
    part = frame[keep].copy()
    near = np.abs(part[:, 0]) <= JOIN_BAND
    part[:, 1] -= np.median(part[near, 1]) if near.any() else np.median(part[:, 1])
    part[:, 2] -= part[:, 2].min()
    return part


def splice_tools(
    points: np.ndarray, masks: np.ndarray, categories: np.ndarray, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` spliced tool clouds from training clouds of at least two tool categories.

    Args:
        points: (C, N, 3) training clouds, each centred on its centroid.
        masks: (C, N, P) bool or float part masks, columns in :data:`PART_NAMES` order.
        categories: (C,) category of each cloud; clouds of containers are not used.
        count: spliced clouds to make.
    Returns:
        points (count, N, 3) float32 centred on their centroids and masks (count, N, P) float32;
        empty arrays when fewer than two tool categories have usable clouds.
    """
    head_j, body_j = PART_NAMES.index("head"), PART_NAMES.index("body")
    size, parts = points.shape[1], masks.shape[2]
    usable = [
        c
        for c in range(len(points))
        if CATEGORIES[str(categories[c])].kind == "tool"
        and masks[c, :, head_j].sum() >= MIN_PART_POINTS
        and (masks[c, :, body_j] > 0).sum() >= MIN_PART_POINTS
    ]
    kinds = {str(categories[c]) for c in usable}
    if len(kinds) < 2 or count <= 0:
        return np.zeros((0, size, 3), np.float32), np.zeros((0, size, parts), np.float32)
    usable = np.array(usable)
    out_points, out_masks = [], []
    while len(out_points) < count:
        head_donor, body_donor = rng.choice(usable, 2)
        if categories[head_donor] == categories[body_donor]:
            continue
        head = masks[head_donor, :, head_j] > 0
        body = (masks[body_donor, :, body_j] > 0) & ~(masks[body_donor, :, head_j] > 0)
        head_part = _part_at_join(tool_frame(points[head_donor], head), head)
        body_part = _part_at_join(tool_frame(points[body_donor], masks[body_donor, :, head_j] > 0), body)
        body_part = body_part[body_part[:, 0] <= 0.0]  # the body ends where the head begins
        if len(body_part) < MIN_PART_POINTS:
            continue
        joined = np.concatenate([head_part, body_part])
        labels = np.concatenate([masks[head_donor][head], np.eye(parts)[np.full(len(body_part), body_j)]])
        chosen = resample_covering(len(joined), size, rng)
        out_points.append(centred(joined[chosen], joined[chosen].mean(axis=0)))
        out_masks.append(labels[chosen])
    return np.stack(out_points).astype(np.float32), np.stack(out_masks).astype(np.float32)
