"""From one point cloud of a whole table scene to a labelled two-object scene.

The paper's real-robot pipeline (section 5, Real-World Transfer): remove the support plane,
cluster what is left into objects, segment each object's parts with g_phi. Steps and rules:

1. **Support plane**: RANSAC over planes through three points; the plane with most points within
   ``PLANE_TOLERANCE`` wins. It must hold at least ``MIN_PLANE_FRACTION`` of the cloud, else
   "no support plane". Points more than ``PLANE_TOLERANCE`` above it (on the side where most
   off-plane points lie) are kept.
2. **Objects**: connected components of the kept points under ``CLUSTER_RADIUS``; components
   smaller than ``MIN_CLUSTER_POINTS`` are noise. At least two objects are required.
3. **F and A**: with hints, the object with the point nearest ``function_near`` is F and the one
   nearest ``anchor_near`` is A. Without hints, the two largest objects are taken and A is the
   one with the larger axis-aligned bounding-box volume (anchors are the bowls, pots and holders
   that receive; a pan poured into a small bowl needs a hint).
4. **Parts**: the segmenter labels each object's points.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from cpmlang.errors import CpmError

PLANE_TOLERANCE = 0.006  # metres
MIN_PLANE_FRACTION = 0.15
CLUSTER_RADIUS = 0.012
MIN_CLUSTER_POINTS = 40
RANSAC_ITERATIONS = 300


def load_cloud(path: str | Path) -> np.ndarray:
    """Read a scene cloud: ``.npz`` with key ``points`` (N, 3), or a ``.ply`` point cloud."""
    path = Path(path)
    if not path.exists():
        raise CpmError(f"{path}: no such file")
    if path.suffix == ".npz":
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as error:  # noqa: BLE001 - any unreadable file gets the same message
            raise CpmError(f"{path}: not a readable .npz file ({error})") from None
        if "points" not in data:
            raise CpmError(f"{path}: missing key 'points' (float (N, 3) scene points, world frame)")
        points = np.asarray(data["points"], dtype=np.float64)
    elif path.suffix == ".ply":
        import trimesh

        try:
            loaded = trimesh.load(path, process=False)
        except Exception as error:  # noqa: BLE001
            raise CpmError(f"{path}: not a readable .ply file ({error})") from None
        points = np.asarray(loaded.vertices, dtype=np.float64)
    else:
        raise CpmError(f"{path}: expected a .npz (key 'points') or .ply scene cloud")
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 10:
        raise CpmError(f"{path}: expected points of shape (N, 3) with N >= 10, got {points.shape}")
    if not np.isfinite(points).all():
        raise CpmError(f"{path}: points contain NaN or inf")
    return points


def fit_support_plane(points: np.ndarray, seed: int = 0) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC plane: unit normal (pointing to the objects), offset d (n.x = d), inlier mask."""
    rng = np.random.default_rng(seed)
    best_count, best = 0, None
    for _ in range(RANSAC_ITERATIONS):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        norm = np.linalg.norm(normal)
        if norm < 1e-9:
            continue
        normal /= norm
        inliers = np.abs(points @ normal - normal @ a) < PLANE_TOLERANCE
        count = int(inliers.sum())
        if count > best_count:
            best_count, best = count, (normal, float(normal @ a), inliers)
    if best is None or best_count < MIN_PLANE_FRACTION * len(points):
        raise CpmError(
            f"no support plane found: the best plane holds {best_count} of {len(points)} points "
            f"(need {MIN_PLANE_FRACTION:.0%}); is the table in the cloud?"
        )
    normal, offset, inliers = best
    above = points[~inliers] @ normal - offset
    if (above < 0).sum() > (above > 0).sum():  # orient the normal towards the objects
        normal, offset = -normal, -offset
    return normal, offset, inliers


def cluster_objects(points: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the objects (connected components), largest first."""
    tree = cKDTree(points)
    pairs = tree.query_pairs(CLUSTER_RADIUS, output_type="ndarray")
    from scipy.sparse import coo_matrix

    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points)))
    _, labels = connected_components(graph, directed=False)
    clusters = [np.flatnonzero(labels == k) for k in np.unique(labels)]
    clusters = [c for c in clusters if len(c) >= MIN_CLUSTER_POINTS]
    return sorted(clusters, key=len, reverse=True)


def split_scene_cloud(points: np.ndarray, function_near=None, anchor_near=None) -> tuple[np.ndarray, np.ndarray]:
    """(function_points, anchor_points) of a whole-scene cloud, by the rules of this module."""
    normal, offset, _ = fit_support_plane(points)
    objects = points[points @ normal - offset > PLANE_TOLERANCE]
    clusters = cluster_objects(objects) if len(objects) else []
    if len(clusters) < 2:
        raise CpmError(
            f"found {len(clusters)} object(s) above the support plane, need two (the function object and the anchor); "
            f"objects are groups of at least {MIN_CLUSTER_POINTS} points closer than {CLUSTER_RADIUS * 100:.1f} cm"
        )

    def nearest(hint):
        hint = np.asarray(hint, dtype=np.float64)
        return int(np.argmin([np.linalg.norm(objects[c] - hint, axis=1).min() for c in clusters]))

    if function_near is not None or anchor_near is not None:
        f = nearest(function_near) if function_near is not None else None
        a = nearest(anchor_near) if anchor_near is not None else None
        if f is None:
            f = next(i for i in range(len(clusters)) if i != a)
        if a is None:
            a = next(i for i in range(len(clusters)) if i != f)
        if f == a:
            raise CpmError("the function and anchor hints pick the same object; give points nearer each object")
    else:
        volumes = [np.prod(np.ptp(objects[c], axis=0)) for c in clusters[:2]]
        a = int(np.argmax(volumes))
        f = 1 - a
    return objects[clusters[f]].astype(np.float32), objects[clusters[a]].astype(np.float32)


def label_scene(function_points: np.ndarray, anchor_points: np.ndarray, segmenter=None, extras: dict | None = None):
    """A :class:`cpmlang.scene.Scene` with parts predicted by the segmenter."""
    from cpmlang.perception.segmenter import load_segmenter, predict_masks
    from cpmlang.scene import ObjectObservation, Scene

    segmenter = segmenter or load_segmenter()
    observations = []
    for points in (anchor_points, function_points):
        names, masks = predict_masks(segmenter, points)
        observations.append(ObjectObservation(points=points.astype(np.float32), part_names=names, part_masks=masks, category=None))
    return Scene(anchor=observations[0], function=observations[1])


def relabel_scene(scene, segmenter) -> None:
    """Replace both objects' part names and masks with the segmenter's, keeping everything else."""
    from cpmlang.perception.segmenter import predict_masks

    for observation in (scene.anchor, scene.function):
        observation.part_names, observation.part_masks = predict_masks(segmenter, observation.points)
