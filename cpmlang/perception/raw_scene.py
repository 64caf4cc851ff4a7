"""From one point cloud of a whole table scene to a labelled two-object scene.

The paper's real-robot pipeline (section 5, Real-World Transfer): remove the support plane,
cluster what is left into objects, segment each object's parts with g_phi. Steps and rules:

0. **Sensor clean-up**: points are merged on a voxel grid of ``VOXEL`` (one point, the mean,
   per occupied voxel; before any neighbour search, so the work and memory of every later step
   depend on the space the points occupy, not on the sensor's resolution), then statistical
   outliers are removed: a point whose mean distance to its ``OUTLIER_NEIGHBOURS`` nearest
   neighbours exceeds the cloud's mean of that distance by ``OUTLIER_STD`` standard deviations.
1. **Support plane**: RANSAC over planes through three points; the plane with most points within
   ``PLANE_TOLERANCE`` wins. It must hold at least ``MIN_PLANE_FRACTION`` of the cloud, else
   "no support plane". Points higher above it (on the side where most off-plane points lie)
   than three (robust: median absolute deviation) standard deviations of the inliers' heights (the sensor's noise on the table),
   and at least ``MIN_OBJECT_HEIGHT``, are kept: tools lie flat, and a fork is ~3 mm thick.
2. **Objects**: connected components of the kept points under ``CLUSTER_RADIUS``; components
   smaller than ``MIN_CLUSTER_POINTS`` are noise. When only one object is left it may be two
   objects touching (a mug against a bowl): it is split in two by 2-means on the table plane,
   and the split is kept when both halves hold at least ``MIN_CLUSTER_POINTS`` points and the
   contact between them is narrow (:func:`split_touching`). At least two objects are required.
3. **F and A**: with hints, the object with the point nearest ``function_near`` is F and the one
   nearest ``anchor_near`` is A. Without hints, the two largest objects are taken and A is the
   one with the larger axis-aligned bounding-box volume (anchors are the bowls, pots and holders
   that receive; a pan poured into a small bowl needs a hint). A skill with more roles
   (``pour_past(F, A, B)``) binds each further role to the object nearest its hint, else to the
   largest object left (:func:`split_scene_objects`); with more than two objects on the table,
   give F's and A's hints too, as the two largest objects need not be F and A.
4. **Parts**: the segmenter labels each object's points.

:func:`table_cloud` goes the other way: a cpmlang scene's two clouds on a sampled table plane,
the raw cloud ``cpmlang scene make --raw table.ply`` writes so ``--cloud`` can be tried and the
result scored against the scene it came from.

:func:`load_cloud` refuses what cannot be a cloud (docs/formats.md, Raw table-scene cloud): not
a regular file, a file over :data:`MAX_CLOUD_BYTES` (1 GiB; ``$CPMLANG_MAX_CLOUD_BYTES``
overrides), points that are not numbers, fewer than 10, NaN or inf, or beyond
:data:`~cpmlang.scene.MAX_COORDINATE` metres. Memory stays bounded for large clouds: a
1-megapixel cloud of a table scene needs well under 2 GB.

Length (~380 lines, over the project's ~300): the raw-cloud pipeline's steps in order (voxels,
outliers, plane, clusters, touching objects, roles), each short; the order is the method.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from cpmlang.errors import CpmError
from cpmlang.perception.regions import radius_components

PLANE_TOLERANCE = 0.003  # metres: the RANSAC inlier band
MIN_OBJECT_HEIGHT = 0.001  # metres above the plane: the lowest an object point may be
MIN_PLANE_FRACTION = 0.15
CLUSTER_RADIUS = 0.012
MIN_CLUSTER_POINTS = 40
RANSAC_ITERATIONS = 300
VOXEL = 0.002  # metres; the renderer's points are ~1-2 mm apart on the objects
OUTLIER_NEIGHBOURS = 8
OUTLIER_STD = 3.0
MAX_CONTACT_WIDTH = 0.6  # of the narrower half's width, across the cut (split_touching)
MAX_CLOUD_BYTES = 1 << 30  # the largest .ply, or .npz 'points' array, read (1 GiB)
MAX_BYTES_VARIABLE = "CPMLANG_MAX_CLOUD_BYTES"
MIN_CLOUD_POINTS = 10
_DOC = "docs/formats.md, Raw table-scene cloud"


def load_cloud(path: str | Path, max_bytes: int | None = None) -> np.ndarray:
    """Read a scene cloud: ``.npz`` with key ``points`` (N, 3), or a ``.ply`` point cloud.

    Args:
        path: the file.
        max_bytes: the largest ``.ply`` file, or ``.npz`` ``points`` array (from its header,
            before it is decompressed), read; default ``$CPMLANG_MAX_CLOUD_BYTES``, else
            :data:`MAX_CLOUD_BYTES`.

    Returns:
        The points (N, 3) float64, N >= 10, finite, within ``MAX_COORDINATE`` metres.

    Raises:
        CpmError: naming the file and what was expected.
    """
    from cpmlang.scene import MAX_COORDINATE, byte_limit, read_npz

    path = Path(path)
    limit = byte_limit(max_bytes, MAX_BYTES_VARIABLE, MAX_CLOUD_BYTES)
    try:
        status = os.stat(path)
    except FileNotFoundError:
        raise CpmError(f"{path}: no such file") from None
    except OSError as error:
        raise CpmError(f"{path}: cannot read the file ({error.strerror or error})") from None
    if not stat.S_ISREG(status.st_mode):
        raise CpmError(f"{path}: not a regular file, not a scene cloud")
    if path.suffix == ".npz":
        data = read_npz(path, str(path), {"points"}, limit, MAX_BYTES_VARIABLE, error=CpmError, doc=_DOC)
        if "points" not in data:
            raise CpmError(f"{path}: missing key 'points' (float (N, 3) scene points, world frame)")
        points = data["points"]
    elif path.suffix == ".ply":
        if status.st_size > limit:
            raise CpmError(
                f"{path}: {status.st_size} bytes, more than the limit of {limit} bytes for a cloud; "
                f"set ${MAX_BYTES_VARIABLE} (bytes) to allow more (see {_DOC})"
            )
        points = _ply_vertices(path)
    else:
        raise CpmError(f"{path}: expected a .npz (key 'points') or .ply scene cloud")
    points = np.asarray(points)
    if points.dtype.kind not in "fiu":
        raise CpmError(f"{path}: expected points as numbers (float (N, 3), world frame, metres), got dtype {points.dtype}")
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < MIN_CLOUD_POINTS:
        raise CpmError(f"{path}: expected points of shape (N, 3) with N >= {MIN_CLOUD_POINTS}, got {points.shape}")
    points = points.astype(np.float64)
    if not np.isfinite(points).all():
        bad = int((~np.isfinite(points).all(axis=1)).sum())
        raise CpmError(f"{path}: points contain NaN or inf ({bad} of {len(points)} points); expected finite coordinates")
    largest = float(np.abs(points).max())
    if largest > MAX_COORDINATE:
        raise CpmError(
            f"{path}: expected coordinates within +-{MAX_COORDINATE:g} m of the world origin (metres), "
            f"got a coordinate of magnitude {largest:.3g}"
        )
    return points


def _ply_vertices(path: Path) -> np.ndarray:
    """The vertices of a ``.ply`` file (any faces, colours and normals ignored)."""
    import trimesh

    try:
        loaded = trimesh.load(path, process=False)
    except Exception as error:  # noqa: BLE001
        raise CpmError(f"{path}: not a readable .ply file ({error})") from None
    if isinstance(loaded, trimesh.Scene):  # what trimesh makes of a file without vertex data
        parts = [np.asarray(g.vertices) for g in loaded.geometry.values() if hasattr(g, "vertices")]
        if not parts:
            raise CpmError(
                f"{path}: a .ply file without vertices (only a header?); expected (N, 3) points with N >= {MIN_CLOUD_POINTS}"
            )
        return np.concatenate(parts)
    vertices = getattr(loaded, "vertices", None)
    if vertices is None:
        raise CpmError(f"{path}: a .ply file without vertices; expected (N, 3) points with N >= {MIN_CLOUD_POINTS}")
    return np.asarray(vertices)


def voxel_downsample(points: np.ndarray, voxel: float = VOXEL) -> np.ndarray:
    """One point (the mean) per occupied voxel of side ``voxel``: (M, 3), M <= N, in the
    lexicographic order of the voxels' (x, y, z) indices."""
    points = np.asarray(points, np.float64)
    if len(points) == 0:
        return np.zeros((0, 3))
    keys = np.floor(points / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    sizes = keys.max(axis=0) + 1
    if float(np.prod(sizes.astype(np.float64))) < 2.0**62:
        # One int64 per voxel (row-major), in the same order as the rows' lexicographic order,
        # and sorted far faster than rows.
        flat = (keys[:, 0] * sizes[1] + keys[:, 1]) * sizes[2] + keys[:, 2]
        _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.stack([np.bincount(inverse, weights=points[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    return sums / counts[:, None]


def remove_outliers(points: np.ndarray, neighbours: int = OUTLIER_NEIGHBOURS, spread: float = OUTLIER_STD) -> np.ndarray:
    """The points whose mean distance to their neighbours is within ``spread`` std of the mean."""
    if len(points) <= neighbours:
        return points
    distances, _ = cKDTree(points).query(points, neighbours + 1)
    mean = distances[:, 1:].mean(axis=1)
    return points[mean <= mean.mean() + spread * mean.std()]


def clean_cloud(points: np.ndarray) -> np.ndarray:
    """Step 0: voxel merge, then statistical outlier removal."""
    return remove_outliers(voxel_downsample(points))


def robust_std(values: np.ndarray) -> float:
    """1.4826 x the median absolute deviation: the standard deviation of the bulk, unmoved by a
    flat tool's points among the table's."""
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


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
    # Refit by least squares on a band that shrinks to the table's own noise: a RANSAC plane
    # through three points is tilted by the points of a tool lying flat within its band.
    for _ in range(3):
        height = points @ normal - offset
        band = np.abs(height) < max(3 * robust_std(height[inliers]), MIN_OBJECT_HEIGHT)
        centre = points[band].mean(axis=0)
        refit = np.linalg.svd(points[band] - centre, full_matrices=False)[2][-1]
        normal = refit if refit @ normal > 0 else -refit
        offset = float(normal @ centre)
        inliers = band
    above = points[~inliers] @ normal - offset
    if (above < 0).sum() > (above > 0).sum():  # orient the normal towards the objects
        normal, offset = -normal, -offset
    return normal, offset, inliers


def cluster_objects(points: np.ndarray) -> list[np.ndarray]:
    """Index arrays of the objects (connected components), largest first."""
    labels = radius_components(points, CLUSTER_RADIUS)
    clusters = [np.flatnonzero(labels == k) for k in np.unique(labels)]
    clusters = [c for c in clusters if len(c) >= MIN_CLUSTER_POINTS]
    return sorted(clusters, key=len, reverse=True)


def split_touching(points: np.ndarray, normal: np.ndarray) -> list[np.ndarray] | None:
    """Two index arrays splitting one cluster into two touching objects, or None when it is one.

    2-means on the coordinates in the table plane (Lloyd iterations from the two points
    farthest apart along the main axis). Cutting one object in two leaves a contact as wide as
    the object; two objects side by side touch over a narrow patch. So the split is accepted
    when both halves hold at least ``MIN_CLUSTER_POINTS`` points and the points within
    ``CLUSTER_RADIUS`` of the other half span, across the cut, at most ``MAX_CONTACT_WIDTH``
    of the narrower half's width.
    """
    flat = points - np.outer(points @ normal, normal)
    centred = flat - flat.mean(0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    along = centred @ axis
    centres = centred[[np.argmin(along), np.argmax(along)]]
    for _ in range(20):
        label = np.linalg.norm(centred[:, None] - centres[None], axis=2).argmin(1)
        if label.min() == label.max():
            return None
        centres = np.stack([centred[label == k].mean(0) for k in (0, 1)])
    halves = [np.flatnonzero(label == k) for k in (0, 1)]
    if min(len(h) for h in halves) < MIN_CLUSTER_POINTS:
        return None
    across = np.cross(normal, centres[1] - centres[0])
    across /= np.linalg.norm(across)
    contact = []
    for mine, other in ((halves[0], halves[1]), (halves[1], halves[0])):
        distance, _ = cKDTree(flat[other]).query(flat[mine], distance_upper_bound=CLUSTER_RADIUS)
        contact.append(mine[np.isfinite(distance)])
    contact = np.concatenate(contact)
    width = min(np.ptp(centred[h] @ across) for h in halves)
    if len(contact) and np.ptp(centred[contact] @ across) > MAX_CONTACT_WIDTH * width:
        return None
    return sorted(halves, key=len, reverse=True)


def split_scene_cloud(points: np.ndarray, function_near=None, anchor_near=None) -> tuple[np.ndarray, np.ndarray]:
    """(function_points, anchor_points) of a whole-scene cloud, by the rules of this module."""
    objects = split_scene_objects(points, function_near, anchor_near)
    return objects["function"], objects["anchor"]


def split_scene_objects(
    points: np.ndarray, function_near=None, anchor_near=None, extra_roles=(), extra_near: dict | None = None
) -> dict[str, np.ndarray]:
    """The objects of a whole-scene cloud by role: ``function``, ``anchor`` and each of
    ``extra_roles`` (a skill's roles after F and A), by the rules of this module; an extra role
    takes the object nearest its hint in ``extra_near`` (role -> x, y, z), else the largest
    object left."""
    function_near = None if function_near is None else _hint(function_near)  # checked before any work
    anchor_near = None if anchor_near is None else _hint(anchor_near)
    extra_near = {role: _hint(point) for role, point in (extra_near or {}).items()}
    unknown = sorted(set(extra_near) - set(extra_roles))
    if unknown:
        raise CpmError(f"a hint for role {', '.join(map(repr, unknown))}, which the skill does not declare")
    points = clean_cloud(points)
    normal, offset, inliers = fit_support_plane(points)
    height = points @ normal - offset
    # Objects start where the table's own noise ends: three standard deviations of the plane's
    # inliers (1.5 mm for 0.5 mm of sensor noise), so a fork lying flat (~3 mm) is kept.
    objects = points[height > max(3 * robust_std(height[inliers]), MIN_OBJECT_HEIGHT)]
    clusters = cluster_objects(objects) if len(objects) else []
    if len(clusters) == 1:
        halves = split_touching(objects[clusters[0]], normal)  # two objects touching?
        if halves is not None:
            clusters = [clusters[0][h] for h in halves]
    if len(clusters) < 2:
        raise CpmError(
            f"found {len(clusters)} object(s) above the support plane, need two (the function object and the anchor); "
            f"objects are groups of at least {MIN_CLUSTER_POINTS} points closer than {CLUSTER_RADIUS * 100:.1f} cm"
        )

    def nearest(hint):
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
    found = {"function": f, "anchor": a}
    for role in extra_roles:
        left = [i for i in range(len(clusters)) if i not in found.values()]
        if not left:
            raise CpmError(
                f"found {len(clusters)} objects above the support plane; the skill's roles need "
                f"{2 + len(extra_roles)} (F, A and {', '.join(extra_roles)})"
            )
        # Clusters come largest first (cluster_objects), so without a hint the largest left.
        found[role] = (
            min(left, key=lambda i: np.linalg.norm(objects[clusters[i]] - extra_near[role], axis=1).min())
            if role in extra_near
            else left[0]
        )
    return {role: objects[clusters[index]].astype(np.float32) for role, index in found.items()}


def _hint(value) -> np.ndarray:
    """A hint point (3,) float64: three finite coordinates, or a CpmError."""
    try:
        point = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        point = np.zeros(0)
    if point.shape != (3,) or not np.isfinite(point).all():
        raise CpmError(f"expected a hint point as three finite coordinates x, y, z in metres, got {value!r}")
    return point


def table_cloud(scene, seed: int = 0, spacing: float = 0.006, noise: float = 0.0005, margin: float = 0.1) -> np.ndarray:
    """A raw table-scene cloud (N, 3) float32 from a cpmlang scene: its objects' points (F, A
    and any others) on a table plane (z = 0) sampled every ``spacing`` over their footprint plus ``margin``, with
    Gaussian height noise ``noise`` (m) on the table points."""
    rng = np.random.default_rng(seed)
    clouds = [scene.function.points, scene.anchor.points, *(o.points for o in scene.extras.values())]
    everything = np.concatenate(clouds).astype(np.float64)
    low, high = everything[:, :2].min(0) - margin, everything[:, :2].max(0) + margin
    xs, ys = np.meshgrid(np.arange(low[0], high[0], spacing), np.arange(low[1], high[1], spacing))
    table = np.stack([xs.ravel(), ys.ravel(), rng.normal(0, noise, xs.size)], axis=1)
    return np.concatenate([table, everything]).astype(np.float32)


def save_cloud(points: np.ndarray, path: str | Path) -> None:
    """Write a raw cloud as ``.ply`` (binary, vertices only) or ``.npz`` (key ``points``), atomically."""
    from cpmlang.files import atomic_save_npz, atomic_writer

    path = Path(path)
    if path.suffix == ".npz":
        atomic_save_npz(path, points=np.asarray(points, np.float32))
    elif path.suffix == ".ply":
        import trimesh

        data = trimesh.PointCloud(np.asarray(points, np.float64)).export(file_type="ply")
        with atomic_writer(path) as handle:
            handle.write(data if isinstance(data, bytes) else data.encode())
    else:
        raise CpmError(f"{path}: a raw cloud is written as .ply or .npz")


def label_scene(function_points: np.ndarray, anchor_points: np.ndarray, segmenter=None, extras: dict | None = None):
    """A :class:`cpmlang.scene.Scene` of unlabelled clouds (F, A and ``extras``, role ->
    points) with parts predicted by the segmenter, and the predictions (as :func:`relabel_scene`)."""
    from cpmlang.perception.segmenter import load_segmenter
    from cpmlang.scene import ObjectObservation, Scene

    def unlabelled(points: np.ndarray) -> ObjectObservation:
        return ObjectObservation(points=points.astype(np.float32), part_names=[], part_masks=np.zeros((0, 0), bool))

    scene = Scene(
        anchor=unlabelled(anchor_points),
        function=unlabelled(function_points),
        extras={role: unlabelled(points) for role, points in (extras or {}).items()},
    )
    return scene, relabel_scene(scene, segmenter or load_segmenter())


def relabel_scene(scene, segmenter, **rules) -> dict:
    """Replace every object's part names and masks with the segmenter's, keeping everything else
    (``rules``: :func:`~cpmlang.perception.segmenter.segment_object`'s post-processing options).

    Returns:
        role -> :class:`cpmlang.perception.segmenter.PartPrediction` (confidences, centroids).
    """
    from cpmlang.perception.segmenter import segment_object

    predictions = {}
    for role in scene.roles:
        observation = scene.role(role)
        predictions[role] = segment_object(segmenter, observation.points, **rules)
        observation.part_names, observation.part_masks = predictions[role].part_names, predictions[role].masks
    return predictions
