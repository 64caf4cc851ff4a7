"""Procedural scenes: two generated objects on a table, seen by a few depth cameras.

:func:`make_scene` places A and F on the table (z = 0) with random yaws and non-overlapping
footprints, renders depth and segmentation with PyBullet's TinyRenderer from ``num_cameras``
cameras spread around the pair, deprojects each object's pixels (at TinyRenderer's sample
points) into world points, and labels every point with the parts of the face it shows (exact,
and parts may overlap: each object is rendered as one link per distinct combination of part
labels, so the segmentation buffer names the object and the label combination of every pixel).
It optionally perturbs depth and drops points, and keeps at most :data:`MAX_POINTS` points per
object. The same arguments always give the same scene.
"""

from __future__ import annotations

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.scene import ObjectObservation, Scene
from cpmlang.sim.bodies import generated, transform_points

__all__ = ["make_scene", "scene_object_seeds", "Camera", "render_points", "MAX_POINTS"]

MAX_POINTS = 2048  # per object, after merging the cameras
WIDTH, HEIGHT = 320, 240
FOV = 50.0  # vertical field of view, degrees
NEAR, FAR = 0.05, 3.0
GAP = (0.05, 0.15)  # free space between the two footprints (m)
OBSTACLE_GAP = (0.01, 0.04)  # free space between A's footprint and an obstacle's (m)
OBSTACLE_ROLE = "B"  # the role name of make_scene's obstacle (scene.extras)


class Camera:
    """A pinhole camera looking at ``target`` from ``eye``; holds PyBullet's view and projection."""

    def __init__(self, session, eye: np.ndarray, target: np.ndarray):
        self.eye = np.asarray(eye, np.float64)
        self.view = session.computeViewMatrix(self.eye.tolist(), list(target), [0, 0, 1])
        self.projection = session.computeProjectionMatrixFOV(FOV, WIDTH / HEIGHT, NEAR, FAR)
        # PyBullet's matrices are column-major flat lists.
        pv = np.array(self.projection).reshape(4, 4).T @ np.array(self.view).reshape(4, 4).T
        self.inverse = np.linalg.inv(pv)

    def capture(self, session, bodies) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pixels that show one of ``bodies``: world points (n, 3), body ids, link indices."""
        p = session.p
        _, _, _, depth, seg = session.getCameraImage(
            WIDTH,
            HEIGHT,
            self.view,
            self.projection,
            renderer=p.ER_TINY_RENDERER,
            flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
        )
        seg = np.asarray(seg, np.int64).reshape(-1)
        body, link = seg & ((1 << 24) - 1), (seg >> 24) - 1
        pixel = np.flatnonzero((seg >= 0) & np.isin(body, list(bodies)))
        depth = np.asarray(depth, np.float64).reshape(-1)[pixel]
        # TinyRenderer samples pixel (column i, row j from the top) at x = i, y = j + 1, not at
        # its centre: deprojecting there puts the points on the surface to 1e-7 m, where pixel
        # centres would be ~0.7 mm off it.
        u, v = pixel % WIDTH, pixel // WIDTH + 1.0
        ndc = np.stack([2 * u / WIDTH - 1, 1 - 2 * v / HEIGHT, 2 * depth - 1, np.ones_like(depth)], -1)
        world = ndc @ self.inverse.T
        return world[:, :3] / world[:, 3:], body[pixel], link[pixel]


def _yaw_pose(yaw: float, x: float, y: float) -> np.ndarray:
    pose = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    pose[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    pose[:3, 3] = [x, y, 0.0]
    return pose


def _footprint(vertices: np.ndarray) -> float:
    """Radius about the canonical origin of the object's footprint on the table."""
    return float(np.linalg.norm(vertices[:, :2], axis=1).max())


def _place(rng: np.random.Generator, anchor, function) -> tuple[np.ndarray, np.ndarray]:
    """Poses of A near the origin and of F at a random bearing, footprints ``GAP`` apart."""
    anchor_pose = _yaw_pose(rng.uniform(0, 2 * np.pi), *rng.uniform(-0.05, 0.05, 2))
    distance = _footprint(anchor.vertices) + _footprint(function.vertices) + rng.uniform(*GAP)
    bearing = rng.uniform(0, 2 * np.pi)
    x, y = anchor_pose[:2, 3] + distance * np.array([np.cos(bearing), np.sin(bearing)])
    return anchor_pose, _yaw_pose(rng.uniform(0, 2 * np.pi), x, y)


def _place_obstacle(rng: np.random.Generator, anchor_pose: np.ndarray, anchor, function_pose: np.ndarray, obstacle) -> np.ndarray:
    """The pose of an obstacle beside A (footprints :data:`OBSTACLE_GAP` apart), at a bearing
    at least 90 degrees from F's, so that it stands in the way of a pour or a placing that comes
    from its side but never where F stands."""
    towards_f = function_pose[:2, 3] - anchor_pose[:2, 3]
    bearing = np.arctan2(towards_f[1], towards_f[0]) + rng.uniform(np.pi / 2, 3 * np.pi / 2)
    distance = _footprint(anchor.vertices) + _footprint(obstacle.vertices) + rng.uniform(*OBSTACLE_GAP)
    x, y = anchor_pose[:2, 3] + distance * np.array([np.cos(bearing), np.sin(bearing)])
    return _yaw_pose(rng.uniform(0, 2 * np.pi), x, y)


def _cameras(session, rng: np.random.Generator, centre: np.ndarray, span: float, count: int) -> list[Camera]:
    """``count`` cameras evenly spread in azimuth (random offset), 35-60 degrees above the table,
    far enough that the whole pair fits in the image."""
    distance = max(0.45, 1.25 * (span / 2 + 0.05) / np.tan(np.radians(FOV) / 2))
    start = rng.uniform(0, 2 * np.pi)
    cameras = []
    for k in range(count):
        azimuth = start + 2 * np.pi * k / count + rng.uniform(-0.3, 0.3)
        elevation = np.radians(rng.uniform(35, 60))
        direction = np.array([np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation), np.sin(elevation)])
        cameras.append(Camera(session, centre + distance * direction, centre))
    return cameras


def labelled_body(session, vertices: np.ndarray, faces: np.ndarray, face_parts: dict[str, np.ndarray]) -> tuple[int, np.ndarray]:
    """A visual body with one link per distinct combination of part labels of its faces.

    Returns the body id and the (links, P) bool table of each link's labels (link -1, the
    base, is an empty placeholder), so a pixel's link index is its points' part labels.
    """
    labels = np.stack(list(face_parts.values()), axis=1)
    codes = labels.astype(np.int64) @ (1 << np.arange(labels.shape[1]))  # one integer per combination
    unique, which = np.unique(codes, return_inverse=True)
    combos = (unique[:, None] >> np.arange(labels.shape[1])) & 1 == 1
    shapes = []
    for k in range(len(combos)):
        group = faces[which == k]
        used, local = np.unique(group, return_inverse=True)
        shapes.append(
            session.createVisualShape(
                session.p.GEOM_MESH,
                vertices=vertices[used].tolist(),
                indices=local.reshape(-1).tolist(),
                rgbaColor=[0.8, 0.8, 0.8, 1],
            )
        )
    n = len(shapes)
    body = session.createMultiBody(
        baseMass=0,
        baseCollisionShapeIndex=-1,
        baseVisualShapeIndex=-1,
        linkMasses=[0] * n,
        linkCollisionShapeIndices=[-1] * n,
        linkVisualShapeIndices=shapes,
        linkPositions=[[0, 0, 0]] * n,
        linkOrientations=[[0, 0, 0, 1]] * n,
        linkInertialFramePositions=[[0, 0, 0]] * n,
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
        linkParentIndices=[0] * n,
        linkJointTypes=[session.p.JOINT_FIXED] * n,
        linkJointAxis=[[0, 0, 1]] * n,
    )
    return body, combos


def render_points(session, bodies: dict[int, tuple[str, np.ndarray]], cameras: list[Camera]) -> dict[str, tuple]:
    """Merge the cameras' pixels per body.

    Args:
        bodies: body id -> (name, (links, P) label table from :func:`labelled_body`).

    Returns:
        name -> (world points (n, 3), camera eye of each point (n, 3), part masks (n, P)).
    """
    found: dict[str, list] = {name: [] for name, _ in bodies.values()}
    for camera in cameras:
        points, body, link = camera.capture(session, bodies)
        for body_id, (name, table) in bodies.items():
            hit = body == body_id
            found[name].append((points[hit], np.broadcast_to(camera.eye, points[hit].shape), table[link[hit]]))
    return {name: tuple(np.concatenate(column) for column in zip(*hits)) for name, hits in found.items()}


def _object_seeds(rng: np.random.Generator) -> dict[str, int]:
    return {"anchor": int(rng.integers(2**31 - 1)), "function": int(rng.integers(2**31 - 1))}


def scene_object_seeds(seed: int) -> dict[str, int]:
    """The instance seeds (``{"anchor": ..., "function": ...}``) of the objects that
    :func:`make_scene` puts in the scene of ``seed``, without rendering it."""
    return _object_seeds(np.random.default_rng([seed, 1013]))


def make_scene(
    function_category: str,
    anchor_category: str,
    seed: int,
    *,
    num_cameras: int = 3,
    noise: float = 0.0,
    dropout: float = 0.0,
    obstacle: str | None = None,
) -> Scene:
    """A procedural scene: F and A on a table, observed as partial, part-labelled point clouds.

    Args:
        function_category, anchor_category: categories (``cpmlang objects``).
        seed: determines the two instances, their placement, the cameras and the noise.
        num_cameras: depth cameras around the pair.
        noise: standard deviation (m) of Gaussian noise on each pixel's depth.
        dropout: fraction of the points removed at random (after the point budget).
        obstacle: a category for a third object standing beside A (:func:`_place_obstacle`), in
            ``scene.extras`` under the role :data:`OBSTACLE_ROLE`; F, A and their placement
            are those of the same seed without it (it takes its own random draws); the
            cameras frame all three, so F's and A's points differ.

    Returns:
        A :class:`Scene` with points, part masks (parts with at least one point), categories,
        world-frame meshes, seeds and canonical-to-world poses.
    """
    from cpmlang.sim.bullet import session

    if num_cameras < 1:
        raise CpmError(f"num_cameras must be at least 1, got {num_cameras}")
    if not 0 <= dropout < 1:
        raise CpmError(f"dropout must be in [0, 1), got {dropout}")
    if noise < 0:
        raise CpmError(f"noise must be >= 0, got {noise}")
    rng = np.random.default_rng([seed, 1013])
    seeds = _object_seeds(rng)
    objs = {"anchor": generated(anchor_category, seeds["anchor"]), "function": generated(function_category, seeds["function"])}
    poses = dict(zip(("anchor", "function"), _place(rng, objs["anchor"], objs["function"])))
    if obstacle is not None:
        own = np.random.default_rng([seed, 2027])  # the obstacle's draws leave F's and A's alone
        seeds[OBSTACLE_ROLE] = int(own.integers(2**31 - 1))
        objs[OBSTACLE_ROLE] = generated(obstacle, seeds[OBSTACLE_ROLE])
        poses[OBSTACLE_ROLE] = _place_obstacle(own, poses["anchor"], objs["anchor"], poses["function"], objs[OBSTACLE_ROLE])
    world = {role: transform_points(poses[role], objs[role].vertices) for role in objs}
    low = np.min([w.min(0) for w in world.values()], axis=0)
    high = np.max([w.max(0) for w in world.values()], axis=0)
    with session() as sim:
        # No table is drawn: it would only be background (the objects stand on it and none of
        # their faces below z = 0 can face a camera above it), and a full-frame quad is the most
        # expensive thing TinyRenderer could draw.
        bodies = {}
        for role, obj in objs.items():
            body, table = labelled_body(sim, world[role], np.asarray(obj.faces), obj.face_parts)
            bodies[body] = (role, table)
        cameras = _cameras(sim, rng, (low + high) / 2, float(np.linalg.norm((high - low)[:2])), num_cameras)
        seen = render_points(sim, bodies, cameras)
    observations = {}
    for role in objs:
        points, eyes, masks = seen[role]
        if len(points) == 0:
            raise CpmError(f"no camera saw the {role} object (seed {seed}); try another seed")
        keep = rng.permutation(len(points))[:MAX_POINTS]
        points, eyes, masks = points[keep], eyes[keep], masks[keep]
        names = list(objs[role].face_parts)
        if noise > 0:
            # Depth noise moves a point along its camera ray by a Gaussian fraction of its depth.
            ray = points - eyes
            depth = np.linalg.norm(ray, axis=1, keepdims=True)
            points = eyes + ray * (1 + rng.normal(0, noise, (len(points), 1)) / depth)
        if dropout > 0:
            kept = rng.random(len(points)) >= dropout
            kept[rng.integers(len(points))] = True
            points, masks = points[kept], masks[kept]
        present = masks.any(axis=0)
        observations[role] = ObjectObservation(
            points=points.astype(np.float32),
            part_names=[n for n, p in zip(names, present) if p],
            part_masks=masks[:, present],
            category=objs[role].category,
            mesh_vertices=world[role].astype(np.float32),
            mesh_faces=np.asarray(objs[role].faces, np.int32),
            seed=seeds[role],
            pose=poses[role],
        )
    extras = {role: observations[role] for role in objs if role not in ("anchor", "function")}
    return Scene(anchor=observations["anchor"], function=observations["function"], extras=extras)
