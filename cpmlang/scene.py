"""The scene file (docs/formats.md, Scene file): two observed objects, their part masks and meshes.

This module is the project's one implementation of scene I/O. :func:`load_scene` checks the
whole contract and refuses a malformed file with a :class:`SceneError` that names the file, the
key and what was expected, so that no later layer has to re-check shapes or finiteness.

Beyond the contract's keys, scenes made by cpmlang carry ``anchor_seed``, ``anchor_pose``,
``function_seed`` and ``function_pose`` (extra keys are allowed): with the category they
identify the generated instance and its canonical-to-world pose, so the simulator can rebuild
the exact collision geometry instead of decomposing the mesh.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.files import atomic_writer

__all__ = ["ObjectObservation", "Scene", "SceneError", "load_scene", "save_scene", "atomic_writer", "ROLES"]

FORMAT_VERSION = 1
ROLES = ("anchor", "function")


class SceneError(CpmError):
    """A scene file (or an in-memory scene about to be saved) breaks the contract."""


@dataclass
class ObjectObservation:
    """One object as the cameras saw it (world frame).

    Attributes:
        points: (N, 3) float32 observed, partial point cloud.
        part_names: names of the P parts; empty when the parts are not yet segmented.
        part_masks: (N, P) bool; column j marks the points of ``part_names[j]``.
        category: object category (``"mug"``) or None when unknown.
        mesh_vertices: (V, 3) float32 mesh at the observed pose, or None.
        mesh_faces: (F, 3) int32 triangle indices, or None.
        seed: generator seed of a cpmlang-made object, or None.
        pose: (4, 4) float64 canonical-to-world pose of a cpmlang-made object, or None.
    """

    points: np.ndarray
    part_names: list[str]
    part_masks: np.ndarray
    category: str | None = None
    mesh_vertices: np.ndarray | None = None
    mesh_faces: np.ndarray | None = None
    seed: int | None = None
    pose: np.ndarray | None = None

    def part_points(self, name: str) -> np.ndarray:
        """Points (n, 3) of part ``name``; a :class:`CpmError` listing the parts if it is absent."""
        if name not in self.part_names:
            known = ", ".join(self.part_names) or "none (not segmented)"
            raise CpmError(f"object has no part '{name}' (parts: {known})")
        return self.points[self.part_masks[:, self.part_names.index(name)]]

    @property
    def centroid(self) -> np.ndarray:
        """Origin of the object frame (docs/formats.md, Conventions): the observed points' mean, float64 (3,)."""
        return self.points.astype(np.float64).mean(axis=0)

    @property
    def has_mesh(self) -> bool:
        return self.mesh_vertices is not None and self.mesh_faces is not None

    @property
    def is_generated(self) -> bool:
        """Whether cpmlang can regenerate this object (category, seed and pose known)."""
        return self.category is not None and self.seed is not None and self.pose is not None


@dataclass
class Scene:
    """The anchor A (static) and the function object F (moved), and where they were read from."""

    anchor: ObjectObservation
    function: ObjectObservation
    source_path: Path | None = field(default=None, compare=False)

    def role(self, name: str) -> ObjectObservation:
        """``"anchor"`` or ``"function"`` -> that observation."""
        return self.anchor if name == "anchor" else self.function


# ---------------------------------------------------------------------------------------------
# Checking: one function per kind of value, each naming the key and what was expected.


class _Checker:
    """Collects the file name so that every message reads ``FILE: key 'K': expected ...``."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, key: str, expected: str, got: str) -> SceneError:
        return SceneError(f"{self.where}: key '{key}': expected {expected}, got {got}")

    def array(self, key: str, value, kind: str, columns: int | None, dtype, expected: str) -> np.ndarray:
        """A 2-D array (or 1-D when ``columns`` is None) of the dtype kind(s) ``kind``."""
        value = np.asarray(value)
        ndim = 1 if columns is None else 2
        if value.dtype.kind not in kind:
            raise self.fail(key, expected, f"dtype {value.dtype}")
        if value.ndim != ndim or (columns is not None and value.shape[1] != columns):
            raise self.fail(key, expected, f"shape {value.shape}")
        if value.dtype.kind == "f" and not np.isfinite(value).all():
            raise self.fail(key, expected + " with finite values", "NaN or inf")
        return value.astype(dtype, copy=False) if dtype is not None else value

    def scalar(self, key: str, value, kind: str, expected: str):
        value = np.asarray(value)
        if value.ndim != 0 or value.dtype.kind not in kind:
            raise self.fail(key, expected, f"dtype {value.dtype}, shape {value.shape}")
        return value.item()

    def pose(self, key: str, value) -> np.ndarray:
        expected = "float64 (4, 4) rigid transform"
        value = np.asarray(value)
        if value.dtype.kind != "f" or value.shape != (4, 4):
            raise self.fail(key, expected, f"dtype {value.dtype}, shape {value.shape}")
        if not np.isfinite(value).all():
            raise self.fail(key, expected, "NaN or inf")
        rot = value[:3, :3]
        if not (np.allclose(rot.T @ rot, np.eye(3), atol=1e-4) and np.linalg.det(rot) > 0 and np.allclose(value[3], [0, 0, 0, 1])):
            raise self.fail(key, expected, "a matrix that is not a rotation and translation")
        return value.astype(np.float64)


def _check_observation(obs: ObjectObservation, role: str, check: _Checker, require_parts: bool) -> ObjectObservation:
    """Validate and normalise one observation; returns a new one with contract dtypes."""
    points = check.array(f"{role}_points", obs.points, "f", 3, np.float32, "float32 (N, 3)")
    if len(points) == 0:
        raise check.fail(f"{role}_points", "float32 (N, 3) with N >= 1", "no points")
    names = list(obs.part_names)
    masks = obs.part_masks
    if names or require_parts:
        if require_parts and not names:
            raise check.fail(f"{role}_part_names", "str (P,) with P >= 1", "no parts")
        for name in names:
            if not isinstance(name, str) or not name:
                raise check.fail(f"{role}_part_names", "non-empty part names", repr(name))
        if len(set(names)) != len(names):
            raise check.fail(f"{role}_part_names", "distinct part names", str(names))
        masks = check.array(f"{role}_part_masks", masks, "b", len(names), bool, f"bool (N, {len(names)})")
        if len(masks) != len(points):
            raise check.fail(f"{role}_part_masks", f"bool ({len(points)}, {len(names)}) matching {role}_points", f"shape {masks.shape}")
        counts = masks.sum(axis=0)
        for name, count in zip(names, counts):
            if count == 0:
                raise check.fail(f"{role}_part_masks", f"at least 1 point in part '{name}'", "0 points")
    else:
        masks = np.zeros((len(points), 0), dtype=bool)
    vertices, faces = obs.mesh_vertices, obs.mesh_faces
    if (vertices is None) != (faces is None):
        missing = f"{role}_mesh_faces" if faces is None else f"{role}_mesh_vertices"
        raise check.fail(missing, "both mesh keys or neither", "only one of them")
    if vertices is not None:
        vertices = check.array(f"{role}_mesh_vertices", vertices, "f", 3, np.float32, "float32 (V, 3)")
        faces = check.array(f"{role}_mesh_faces", faces, "iu", 3, np.int32, "int32 (F, 3)")
        if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise check.fail(f"{role}_mesh_faces", f"indices in [0, {len(vertices)})", f"range [{faces.min()}, {faces.max()}]")
    pose = None if obs.pose is None else check.pose(f"{role}_pose", obs.pose)
    return ObjectObservation(points, names, masks, obs.category, vertices, faces, obs.seed, pose)


# ---------------------------------------------------------------------------------------------
# Files.


def save_scene(scene: Scene, path: str | Path) -> None:
    """Write ``scene`` as a scene file (docs/formats.md, Scene file; ``format_version`` 1), atomically.

    The scene is checked first (a :class:`SceneError` for a bad one); an observation without
    parts is written without its part keys.
    """
    check = _Checker(str(path))
    arrays: dict[str, np.ndarray] = {"format_version": np.array(FORMAT_VERSION, dtype=np.int64)}
    for role in ROLES:
        obs = _check_observation(scene.role(role), role, check, require_parts=False)
        arrays[f"{role}_points"] = obs.points
        if obs.part_names:
            arrays[f"{role}_part_names"] = np.array(obs.part_names, dtype=str)
            arrays[f"{role}_part_masks"] = obs.part_masks
        if obs.category is not None:
            arrays[f"{role}_category"] = np.array(obs.category, dtype=str)
        if obs.has_mesh:
            arrays[f"{role}_mesh_vertices"] = obs.mesh_vertices
            arrays[f"{role}_mesh_faces"] = obs.mesh_faces
        if obs.seed is not None:
            arrays[f"{role}_seed"] = np.array(int(obs.seed), dtype=np.int64)
        if obs.pose is not None:
            arrays[f"{role}_pose"] = obs.pose
    with atomic_writer(path) as file:
        np.savez(file, **arrays)


def load_scene(path: str | Path, require_parts: bool = True) -> Scene:
    """Read and check a scene file.

    Args:
        path: the ``.npz`` file.
        require_parts: when False, an object without part keys comes back with
            ``part_names == []`` (for a segmenter to fill in); when True that is an error.

    Raises:
        SceneError: for a missing file, a file that is not an npz archive, or any key that
            breaks the contract (the message names the key and what was expected).
    """
    path = Path(path)
    where = str(path)
    if not path.exists():
        raise SceneError(f"{where}: no such scene file")
    if not path.is_file() or not zipfile.is_zipfile(path):
        raise SceneError(f"{where}: not a scene file (expected a NumPy .npz archive; see docs/formats.md, Scene file)")
    try:
        with np.load(path, allow_pickle=False) as archive:
            data = {key: archive[key] for key in archive.files}
    except Exception as error:  # noqa: BLE001 - a corrupt archive is one user-facing problem
        raise SceneError(f"{where}: not a readable .npz archive ({error})") from None
    check = _Checker(where)
    if "format_version" in data:
        version = check.scalar("format_version", data["format_version"], "iu", "an integer")
        if version != FORMAT_VERSION:
            raise check.fail("format_version", str(FORMAT_VERSION), str(version))
    observations = {}
    for role in ROLES:
        if f"{role}_points" not in data:
            raise SceneError(f"{where}: missing key '{role}_points': expected float32 (N, 3) (see docs/formats.md, Scene file)")
        has_names, has_masks = f"{role}_part_names" in data, f"{role}_part_masks" in data
        if has_names != has_masks or (require_parts and not has_names):
            missing = f"{role}_part_masks" if has_names else f"{role}_part_names"
            expected = "str (P,)" if missing.endswith("names") else "bool (N, P)"
            raise SceneError(f"{where}: missing key '{missing}': expected {expected} (see docs/formats.md, Scene file)")
        names: list[str] = []
        masks = None
        if has_names:
            raw = check.array(f"{role}_part_names", data[f"{role}_part_names"], "US", None, None, "str (P,)")
            names = [str(n.decode() if isinstance(n, bytes) else n) for n in raw.tolist()]
            masks = data[f"{role}_part_masks"]
        category = None
        if f"{role}_category" in data:
            category = str(check.scalar(f"{role}_category", data[f"{role}_category"], "US", "a string"))
        seed = None
        if f"{role}_seed" in data:
            seed = int(check.scalar(f"{role}_seed", data[f"{role}_seed"], "iu", "an integer"))
        obs = ObjectObservation(
            points=data[f"{role}_points"],
            part_names=names,
            part_masks=masks,
            category=category,
            mesh_vertices=data.get(f"{role}_mesh_vertices"),
            mesh_faces=data.get(f"{role}_mesh_faces"),
            seed=seed,
            pose=data.get(f"{role}_pose"),
        )
        observations[role] = _check_observation(obs, role, check, require_parts=has_names or require_parts)
    return Scene(observations["anchor"], observations["function"], source_path=path)
