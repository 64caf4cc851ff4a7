"""A container's handle from its geometry: the points outside the wall's surface of revolution.

Every container of cpmlang (and nearly every kitchen one) is a surface of revolution about a
vertical axis with, at most, a handle sticking out of its wall. A segmenter that learnt handles
from pans' straight sticks does not recognise a mug's loop (``results/segmenter.md``: IoU 0.000
on held-out mugs and pans), but the geometry says where a handle is on any container: outside
the wall. :func:`handle_outside_wall` finds

1. **the axis**, by RANSAC: circles through three points of one horizontal slice propose
   centres, and the centre around which the most points of every slice share a radius (a mode
   two :data:`RADIUS_BIN` wide) wins. A least-squares fit was pulled ~1 cm towards the handle in
   a quarter of the validation mugs, and a handle that starts 1 cm inside the "wall" is lost;
2. **the wall's radius** in each slice: the cloud is cut into :data:`SECTORS` angular sectors
   and each sector's outermost point is taken; a handle fills a few sectors, the wall the rest,
   so the wall is the outermost sector within :data:`WALL_GAP` of the sectors' median (a camera
   sees the inner wall on the far side and the outer one on the near side, at most a wall's
   thickness apart). Slices that show fewer than :data:`MIN_SECTORS` sectors (a handle rising
   above the rim) take the radius of the nearest slice that shows the wall, and a slice takes
   the largest radius of itself and its neighbours (a flaring wall changes within a slice);
3. **the handle**: the points farther than :data:`MARGIN` outside the wall.

The two lengths, :data:`WALL_GAP` and :data:`MARGIN`, were chosen on the validation render's
mugs and pans, and the rule became ``segment_object``'s default on a second, fresh validation
render (``results/segmenter-handle-rule.md``, ``results/segmenter-handle-rule-round2.md``).
"""

from __future__ import annotations

import numpy as np

SLICE_HEIGHT = 0.005  # metres: the horizontal slices of the cloud
RADIUS_BIN = 0.002  # metres: the histogram bin of radii within a slice
SECTORS = 36  # angular sectors of a slice (10 degrees each)
MIN_SECTORS = 6  # a slice shows the wall when its points cover at least this many sectors
WALL_GAP = 0.006  # metres: the thickest wall; sectors this far beyond the median are not wall
MARGIN = 0.003  # metres: a handle point lies this far outside the wall or more
CANDIDATES = 200  # RANSAC centres proposed
SCORED_POINTS = 800  # a proposed centre is scored on at most this many of the points (speed)


def _slices(z: np.ndarray) -> np.ndarray:
    return np.floor((z - z.min()) / SLICE_HEIGHT).astype(np.int64)


def _circle_centres(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Centres (M, 2) of the circles through point triples (each (M, 2)); nan where collinear."""
    ax, ay, bx, by, cx, cy = a[:, 0], a[:, 1], b[:, 0], b[:, 1], c[:, 0], c[:, 1]
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    sa, sb, sc = ax**2 + ay**2, bx**2 + by**2, cx**2 + cy**2
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (sa * (by - cy) + sb * (cy - ay) + sc * (ay - by)) / d
        uy = (sa * (cx - bx) + sb * (ax - cx) + sc * (bx - ax)) / d
    return np.stack([ux, uy], axis=1)


def vessel_axis(points: np.ndarray, seed: int = 0) -> np.ndarray:
    """The (x, y) of the vertical axis of an upright container's cloud (N, 3) (step 1 of the
    module docstring); the cloud's mean when no three points of a slice define a circle."""
    rng = np.random.default_rng(seed)
    xy, slices = points[:, :2], _slices(points[:, 2])
    order = np.argsort(slices, kind="stable")
    starts = np.searchsorted(slices[order], np.arange(slices.max() + 2))
    sizes = np.diff(starts)
    usable = np.flatnonzero(sizes >= 3)
    if not len(usable):
        return xy.mean(axis=0)
    picked = rng.choice(usable, CANDIDATES, p=sizes[usable] / sizes[usable].sum())
    triples = np.stack([order[starts[s] + rng.choice(sizes[s], 3, replace=False)] for s in picked])
    centres = _circle_centres(xy[triples[:, 0]], xy[triples[:, 1]], xy[triples[:, 2]])
    reach = np.ptp(xy, axis=0).max()
    centres = centres[np.isfinite(centres).all(axis=1) & (np.linalg.norm(centres - xy.mean(axis=0), axis=1) < reach)]
    best, best_score = xy.mean(axis=0), -1
    count = slices.max() + 1
    scored = rng.choice(len(xy), SCORED_POINTS, replace=False) if len(xy) > SCORED_POINTS else np.arange(len(xy))
    xy, slices = xy[scored], slices[scored]
    for centre in centres:
        radius_bin = np.floor(np.linalg.norm(xy - centre, axis=1) / RADIUS_BIN).astype(np.int64)
        width = radius_bin.max() + 2
        counts = np.bincount(slices * width + radius_bin, minlength=count * width).reshape(count, width)
        score = (counts[:, :-1] + counts[:, 1:]).max(axis=1).sum()
        if score > best_score:
            best, best_score = centre, score
    return best


def handle_outside_wall(points: np.ndarray, seed: int = 0, wall_gap: float = WALL_GAP, margin: float = MARGIN) -> np.ndarray:
    """The handle (N,) bool of an upright container's cloud (N, 3), z up: the points more than
    ``margin`` outside its wall (module docstring; ``wall_gap``: :data:`WALL_GAP`). All False
    when no slice shows the wall."""
    points = np.asarray(points, np.float64)
    if len(points) < 3:
        return np.zeros(len(points), bool)
    offset = points[:, :2] - vessel_axis(points, seed)
    radius = np.linalg.norm(offset, axis=1)
    sector = np.floor((np.arctan2(offset[:, 1], offset[:, 0]) + np.pi) / (2 * np.pi) * SECTORS).astype(np.int64) % SECTORS
    slices = _slices(points[:, 2])
    count = slices.max() + 1
    outermost = np.full(count * SECTORS, -np.inf)
    np.maximum.at(outermost, slices * SECTORS + sector, radius)
    outermost = np.where(np.isfinite(outermost), outermost, np.nan).reshape(count, SECTORS)
    shown = np.isfinite(outermost).sum(axis=1) >= MIN_SECTORS
    if not shown.any():
        return np.zeros(len(points), bool)
    median = np.nanmedian(outermost[shown], axis=1)
    within = np.where(outermost[shown] <= median[:, None] + wall_gap, outermost[shown], -np.inf)
    wall_shown = within.max(axis=1)
    rows = np.flatnonzero(shown)
    wall = wall_shown[np.abs(np.arange(count)[:, None] - rows[None]).argmin(axis=1)]
    padded = np.concatenate([wall[:1], wall, wall[-1:]])
    wall = np.maximum(np.maximum(padded[:-2], padded[1:-1]), padded[2:])
    return radius > wall[slices] + margin
