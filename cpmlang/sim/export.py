"""A 3-D file of a scene and its sampled trajectories, to turn around in a viewer (trimesh).

:func:`export_trajectories` writes one glTF scene (``.glb``, or ``.gltf`` with its buffers
embedded): A (its mesh, else its points), F at the start and at the end pose of each sample (its
mesh, else its points), each sample's path of F's centre as a polyline, and optionally the table
(z = 0). Samples are coloured by rank: start poses blue, end poses and paths red, rank 0 the most
saturated. Poses act on F's observed points and mesh, ``x_target = T @ x_scene`` (world frame,
metres; docs/formats.md, Conventions).
"""

from __future__ import annotations

import colorsys
from pathlib import Path

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.files import atomic_write_bytes
from cpmlang.geometry.se3 import interpolate
from cpmlang.scene import ObjectObservation, Scene

__all__ = ["EXPORT_SUFFIXES", "ExportError", "check_export_path", "export_trajectories", "trajectory_scene"]

EXPORT_SUFFIXES = (".glb", ".gltf")
ANCHOR_RGBA = (150, 150, 150, 255)
TABLE_RGBA = (205, 185, 150, 255)
START_HUE, END_HUE = 0.6, 0.0  # blue, red
TABLE_MARGIN = 0.1  # metres around both objects' footprint
TABLE_THICKNESS = 0.005


class ExportError(CpmError):
    """A 3-D export that cannot be written (e.g. an unsupported file suffix)."""


def _rank_rgba(hue: float, rank: int, count: int) -> tuple[int, int, int, int]:
    """Rank 0 fully saturated, the last rank pale (saturation down to 0.25)."""
    saturation = 1.0 if count <= 1 else 1.0 - 0.75 * rank / (count - 1)
    r, g, b = colorsys.hsv_to_rgb(hue, saturation, 0.9)
    return (round(255 * r), round(255 * g), round(255 * b), 255)


def _object(observation: ObjectObservation, pose: np.ndarray | None, rgba):
    """The object (mesh if it has one, else its points) moved by ``pose`` (None: as observed)."""
    import trimesh

    vertices = observation.mesh_vertices if observation.has_mesh else observation.points
    vertices = np.asarray(vertices, dtype=np.float64)
    if pose is not None:
        vertices = vertices @ pose[:3, :3].T + pose[:3, 3]
    colours = np.tile(np.asarray(rgba, dtype=np.uint8), (len(vertices), 1))
    if observation.has_mesh:
        return trimesh.Trimesh(vertices, np.asarray(observation.mesh_faces, np.int64), vertex_colors=colours, process=False)
    return trimesh.PointCloud(vertices, colors=colours)


def _path(points: np.ndarray, rgba):
    import trimesh
    from trimesh.path.entities import Line

    path = trimesh.path.Path3D(entities=[Line(np.arange(len(points)))], vertices=np.asarray(points, np.float64), process=False)
    path.colors = np.asarray([rgba], dtype=np.uint8)
    return path


def _table(scene: Scene):
    import trimesh

    points = np.concatenate([scene.anchor.points, scene.function.points]).astype(np.float64)
    low, high = points[:, :2].min(0) - TABLE_MARGIN, points[:, :2].max(0) + TABLE_MARGIN
    box = trimesh.creation.box(extents=(*(high - low), TABLE_THICKNESS))
    box.apply_translation((*(0.5 * (low + high)), -0.5 * TABLE_THICKNESS))  # top face at z = 0
    box.visual.vertex_colors = np.tile(np.asarray(TABLE_RGBA, np.uint8), (len(box.vertices), 1))
    return box


def trajectory_scene(scene: Scene, trajectories, *, table: bool = True):
    """The ``trimesh.Scene`` that :func:`export_trajectories` writes.

    Args:
        scene: the scene the samples were drawn in.
        trajectories: per sample, best ranked first, its waypoints (W, 4, 4) (e.g.
            ``RunResult.waypoints(k, scene)``) or its key poses (2, 4, 4), interpolated here
            about F's observed centroid.
        table: add the table top (z = 0) under both objects.

    Geometries (node names): ``A``; per rank k ``F start rank k``, ``F end rank k``,
    ``path rank k``; ``table`` when asked for.
    """
    import trimesh

    trajectories = [np.asarray(t, dtype=np.float64) for t in trajectories]
    for k, poses in enumerate(trajectories):
        if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) < 2:
            raise ExportError(f"sample {k}: expected poses of shape (W >= 2, 4, 4), got {poses.shape}")
    centre = scene.function.centroid
    world = trimesh.Scene()

    def add(geometry, name: str) -> None:
        world.add_geometry(geometry, node_name=name, geom_name=name)

    add(_object(scene.anchor, None, ANCHOR_RGBA), "A")
    count = len(trajectories)
    for rank, poses in enumerate(trajectories):
        if len(poses) == 2:
            poses = interpolate(poses[0], poses[1], np.linspace(0, 1, 20), center=centre)
        add(_object(scene.function, poses[0], _rank_rgba(START_HUE, rank, count)), f"F start rank {rank}")
        add(_object(scene.function, poses[-1], _rank_rgba(END_HUE, rank, count)), f"F end rank {rank}")
        add(_path(poses[:, :3, :3] @ centre + poses[:, :3, 3], _rank_rgba(END_HUE, rank, count)), f"path rank {rank}")
    if table:
        add(_table(scene), "table")
    return world


def check_export_path(path: str | Path) -> Path:
    """``path`` if it ends in one of :data:`EXPORT_SUFFIXES`.

    Raises:
        ExportError: another suffix, naming the path and the suffixes accepted.
    """
    path = Path(path)
    if path.suffix.lower() not in EXPORT_SUFFIXES:
        raise ExportError(
            f"{path}: cannot export a 3-D scene to '{path.suffix or '(no suffix)'}'; "
            f"expected a file ending in {' or '.join(EXPORT_SUFFIXES)}"
        )
    return path


def export_trajectories(scene: Scene, trajectories, path: str | Path, *, table: bool = True) -> Path:
    """Write a scene and its sampled trajectories as a ``.glb`` (or ``.gltf``) file, atomically.

    Args: as :func:`trajectory_scene`; ``path`` ends in one of :data:`EXPORT_SUFFIXES`.

    Returns:
        The path written.

    Raises:
        ExportError: for another suffix (naming the path and the suffixes accepted) or
            trajectories of the wrong shape.
    """
    path = check_export_path(path)
    suffix = path.suffix.lower()
    world = trajectory_scene(scene, trajectories, table=table)
    if suffix == ".glb":
        data = world.export(file_type="glb")
    else:
        data = world.export(file_type="gltf", embed_buffers=True)["model.gltf"]
    atomic_write_bytes(path, data)
    return path
