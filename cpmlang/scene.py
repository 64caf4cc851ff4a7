"""The scene file (docs/formats.md, Scene file): two observed objects, their part masks and meshes.

This module is the project's one implementation of scene I/O. :func:`load_scene` checks the
whole contract and refuses a malformed file with a :class:`SceneError` that names the file, the
key and what was expected, so that no later layer has to re-check shapes or finiteness.

A scene may hold more objects than F and A, for skills with more roles (``skill
pour_past(F, A, B)``): ``extra_roles`` names them (str (R,), identifiers), and each one's keys
are F's and A's with the prefix ``extra_<ROLE>_`` (``extra_B_points``, ``extra_B_part_names``,
...). A skill's roles after the first two bind to the scene's extra objects by these names. A
scene without ``extra_roles`` is a two-object scene, as before.

Beyond the contract's keys, scenes made by cpmlang carry ``anchor_seed``, ``anchor_pose``,
``function_seed`` and ``function_pose`` (extra keys are allowed): with the category they
identify the generated instance and its canonical-to-world pose, so the simulator can rebuild
the exact collision geometry instead of decomposing the mesh.

Limits (docs/formats.md, Scene file, "What is refused" and "Warnings"): the archive's arrays may
declare at most :data:`MAX_SCENE_BYTES` (1 GiB) in all, checked from each member's ``.npy``
header before any array is decompressed (a zip bomb is refused unread); ``load_scene(path,
max_bytes=N)`` or the environment variable ``CPMLANG_MAX_SCENE_BYTES`` sets another limit. Keys
the format defines must not hold pickled (object-dtype) arrays; other keys are skipped unread.
Coordinates beyond :data:`MAX_COORDINATE` (1 km) and an object whose points all coincide are
errors; an object of fewer than :data:`FEW_POINTS` points, and F's points lying on A's, are
warnings, logged once each (logger ``cpmlang.scene``; without logging configured, a line on
stderr).

Length (~430 lines, over the project's ~300): one file format (docs/formats.md, Scene file): its
dataclasses, the per-key checks and their messages, the size limits read from headers, the reader
and the writer; one format, one module.
"""

from __future__ import annotations

import logging
import math
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.files import atomic_writer
from cpmlang.geometry.poses import is_rigid

__all__ = ["ObjectObservation", "Scene", "SceneError", "load_scene", "save_scene", "atomic_writer", "ROLES"]

FORMAT_VERSION = 1
ROLES = ("anchor", "function")

MAX_SCENE_BYTES = 1 << 30  # bytes of all arrays a scene file may declare (1 GiB)
MAX_BYTES_VARIABLE = "CPMLANG_MAX_SCENE_BYTES"  # overrides MAX_SCENE_BYTES
MAX_COORDINATE = 1e3  # metres: points, mesh vertices and pose translations lie within +-1 km
FEW_POINTS = 10  # an object with fewer observed points is warned about
OVERLAP_DISTANCE = 0.002  # metres: an F point this close to an A point lies on A ...
OVERLAP_FRACTION = 0.5  # ... and a warning when this fraction of F's points do
_ROLE_KEYS = ("points", "part_names", "part_masks", "category", "mesh_vertices", "mesh_faces", "seed", "pose")
DEFINED_KEYS = frozenset({"format_version"} | {f"{role}_{key}" for role in ROLES for key in _ROLE_KEYS})
EXTRA_ROLES_KEY = "extra_roles"
MAX_EXTRA_OBJECTS = 8
_ROLE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def extra_prefix(role: str) -> str:
    """The key prefix of the extra object playing ``role``: ``extra_B``."""
    return f"extra_{role}"


class _DefinedKeys:
    """The keys a scene file defines: :data:`DEFINED_KEYS`, ``extra_roles`` and every
    ``extra_<ROLE>_<key>`` (which roles are declared is checked after reading)."""

    def __contains__(self, key: object) -> bool:
        if key in DEFINED_KEYS or key == EXTRA_ROLES_KEY:
            return True
        return isinstance(key, str) and key.startswith("extra_") and any(key.endswith(f"_{k}") for k in _ROLE_KEYS)


_log = logging.getLogger("cpmlang.scene")
_warned: set[str] = set()


def _warn_once(message: str) -> None:
    """Log ``warning: message`` the first time it is seen in this process."""
    if message not in _warned:
        _warned.add(message)
        _log.warning("warning: %s", message)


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
    """The anchor A (static) and the function object F (moved), and where they were read from;
    ``extras``: other objects that stay, by role name (``{"B": ...}``), for skills with more
    roles (module docstring)."""

    anchor: ObjectObservation
    function: ObjectObservation
    source_path: Path | None = field(default=None, compare=False)
    extras: dict[str, ObjectObservation] = field(default_factory=dict)

    def role(self, name: str) -> ObjectObservation:
        """``"anchor"``, ``"function"`` or an extra object's role name -> that observation."""
        if name == "anchor":
            return self.anchor
        if name == "function":
            return self.function
        if name in self.extras:
            return self.extras[name]
        raise CpmError(f"the scene has no object for role '{name}' (its roles: {', '.join(self.roles)})")

    @property
    def roles(self) -> tuple[str, ...]:
        """``anchor``, ``function`` and the extra objects' role names."""
        return (*ROLES, *self.extras)

    def _keyed(self) -> list[tuple[str, ObjectObservation]]:
        """(key prefix, observation) of every object: ``anchor``, ``function``, ``extra_<ROLE>``."""
        return [(role, self.role(role)) for role in ROLES] + [(extra_prefix(r), o) for r, o in self.extras.items()]


# ---------------------------------------------------------------------------------------------
# Checking: one function per kind of value, each naming the key and what was expected.


class _Checker:
    """Collects the file name so that every message reads ``FILE: key 'K': expected ...``."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, key: str, expected: str, got: str) -> SceneError:
        return SceneError(f"{self.where}: key '{key}': expected {expected}, got {got}")

    def array(self, key: str, value, kind: str, columns: int | None, dtype, expected: str) -> np.ndarray:
        """A 2-D array (or 1-D when ``columns`` is None) of the dtype kind(s) ``kind``; float
        values finite and within :data:`MAX_COORDINATE` (checked before any cast to float32)."""
        value = np.asarray(value)
        ndim = 1 if columns is None else 2
        if value.dtype.kind not in kind:
            raise self.fail(key, expected, f"dtype {value.dtype}")
        if value.ndim != ndim or (columns is not None and value.shape[1] != columns):
            raise self.fail(key, expected, f"shape {value.shape}")
        if value.dtype.kind == "f":
            if not np.isfinite(value).all():
                raise self.fail(key, expected + " with finite values", "NaN or inf")
            self.bounded(key, value, expected)
        return value.astype(dtype, copy=False) if dtype is not None else value

    def bounded(self, key: str, value: np.ndarray, expected: str) -> None:
        """Coordinates within :data:`MAX_COORDINATE` metres of the world origin."""
        largest = float(np.abs(value).max()) if value.size else 0.0
        if largest > MAX_COORDINATE:
            raise self.fail(
                key,
                f"{expected} with coordinates within +-{MAX_COORDINATE:g} m of the world origin "
                "(metres; docs/formats.md, Conventions)",
                f"a coordinate of magnitude {largest:.3g}",
            )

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
        if not is_rigid(value):
            raise self.fail(key, expected, "a matrix that is not a rotation and translation")
        self.bounded(key, value[:3, 3], expected)
        return value.astype(np.float64)


def _check_observation(obs: ObjectObservation, role: str, check: _Checker, require_parts: bool) -> ObjectObservation:
    """Validate and normalise one observation; returns a new one with contract dtypes."""
    points = check.array(f"{role}_points", obs.points, "f", 3, np.float32, "float32 (N, 3)")
    if len(points) == 0:
        raise check.fail(f"{role}_points", "float32 (N, 3) with N >= 1", "no points")
    if len(points) > 1 and (points == points[0]).all():
        x, y, z = points[0].tolist()
        raise check.fail(
            f"{role}_points",
            "points of an object with an extent",
            f"{len(points)} copies of one point ({x:.4g}, {y:.4g}, {z:.4g})",
        )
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
            raise check.fail(
                f"{role}_part_masks", f"bool ({len(points)}, {len(names)}) matching {role}_points", f"shape {masks.shape}"
            )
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
    if scene.extras:
        _check_extra_roles(list(scene.extras), check)
        arrays[EXTRA_ROLES_KEY] = np.array(list(scene.extras), dtype=str)
    for role, observation in scene._keyed():
        obs = _check_observation(observation, role, check, require_parts=False)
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


def byte_limit(max_bytes: int | None = None, variable: str = MAX_BYTES_VARIABLE, default: int = MAX_SCENE_BYTES) -> int:
    """The size limit in bytes: ``max_bytes`` if given, else ``$variable`` if set, else ``default``.

    Raises:
        CpmError: ``max_bytes`` or the variable is not a positive whole number of bytes.
    """
    if max_bytes is not None:
        if isinstance(max_bytes, bool) or not isinstance(max_bytes, (int, np.integer)) or max_bytes <= 0:
            raise CpmError(f"max_bytes: expected a positive number of bytes, got {max_bytes!r}")
        return int(max_bytes)
    text = os.environ.get(variable, "").strip()
    if not text:
        return default
    try:
        value = int(text.replace("_", ""))
    except ValueError:
        value = 0
    if value <= 0:
        raise CpmError(f"${variable}: expected a positive number of bytes, got {text!r}")
    return value


def read_npz(
    path: Path,
    where: str,
    defined,
    max_bytes: int,
    variable: str = MAX_BYTES_VARIABLE,
    error=SceneError,
    doc: str = "docs/formats.md, Scene file",
) -> dict[str, np.ndarray]:
    """The arrays of the keys in ``defined`` that an ``.npz`` archive holds, read within a limit.

    Every member's ``.npy`` header (shape and dtype) is read first, and the arrays are read
    only if their declared sizes add up to at most ``max_bytes``; members of other keys are
    skipped unread (neither counted nor decompressed). A defined key that is not a ``.npy``
    array or holds pickled (object-dtype) data is refused.

    Raises:
        ``error``: the archive is unreadable, a defined key is refused, or the limit is exceeded.
    """
    fmt = np.lib.format
    try:
        with zipfile.ZipFile(path) as archive:
            members = {}
            for info in archive.infolist():
                key = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                if key not in defined or info.is_dir():
                    continue  # an extra key: ignored, never decompressed
                with archive.open(info) as member:
                    try:
                        version = fmt.read_magic(member)
                        if version == (1, 0):
                            shape, _, dtype = fmt.read_array_header_1_0(member)
                        elif version in ((2, 0), (3, 0)):  # 3.0 differs only in utf-8 field names
                            shape, _, dtype = fmt.read_array_header_2_0(member)
                        else:
                            raise ValueError(f"an unknown .npy format version {version}")
                    except (ValueError, TypeError, SyntaxError) as bad:
                        raise error(f"{where}: key '{key}': expected a NumPy array (.npy member), got {bad}") from None
                if dtype.hasobject:
                    raise error(
                        f"{where}: key '{key}': expected an array of numbers, bools or strings, got "
                        f"dtype {dtype} (pickled Python objects are never read; see {doc})"
                    )
                members[key] = (info, math.prod(shape) * dtype.itemsize)
            total = sum(size for _, size in members.values())
            if total > max_bytes:
                largest = max(members, key=lambda k: members[k][1])
                raise error(
                    f"{where}: the arrays declare {total} bytes in all ('{largest}' {members[largest][1]}), more than "
                    f"the limit of {max_bytes} bytes; set ${variable} (bytes) to allow more (see {doc})"
                )
            data = {}
            for key, (info, _) in members.items():
                with archive.open(info) as member:
                    data[key] = fmt.read_array(member, allow_pickle=False)
            return data
    except error:
        raise
    except Exception as bad:  # noqa: BLE001 - a corrupt archive is one user-facing problem
        raise error(f"{where}: not a readable .npz archive ({bad})") from None


def load_scene(path: str | Path, require_parts: bool = True, max_bytes: int | None = None) -> Scene:
    """Read and check a scene file.

    Args:
        path: the ``.npz`` file.
        require_parts: when False, an object without part keys comes back with
            ``part_names == []`` (for a segmenter to fill in); when True that is an error.
        max_bytes: the most bytes the archive's arrays may declare in all; default
            ``$CPMLANG_MAX_SCENE_BYTES``, else :data:`MAX_SCENE_BYTES` (1 GiB). Checked from the
            arrays' headers before any is decompressed.

    Raises:
        SceneError: for a missing file, a file that is not an npz archive, arrays larger than
            the limit, or any key that breaks the contract (the message names the key and what
            was expected).

    Objects of fewer than :data:`FEW_POINTS` points and F's points lying on A's are logged as
    warnings (module docstring).
    """
    path = Path(path)
    where = str(path)
    limit = byte_limit(max_bytes)
    if not path.exists():
        raise SceneError(f"{where}: no such scene file")
    if not path.is_file() or not zipfile.is_zipfile(path):
        raise SceneError(f"{where}: not a scene file (expected a NumPy .npz archive; see docs/formats.md, Scene file)")
    data = read_npz(path, where, _DefinedKeys(), limit)
    check = _Checker(where)
    if "format_version" in data:
        version = check.scalar("format_version", data["format_version"], "iu", "an integer")
        if version != FORMAT_VERSION:
            raise check.fail("format_version", str(FORMAT_VERSION), str(version))
    extra_roles: list[str] = []
    if EXTRA_ROLES_KEY in data:
        raw = check.array(EXTRA_ROLES_KEY, data[EXTRA_ROLES_KEY], "US", None, None, "str (R,) role names")
        extra_roles = _check_extra_roles([str(n.decode() if isinstance(n, bytes) else n) for n in raw.tolist()], check)
    prefixes = [*ROLES, *map(extra_prefix, extra_roles)]
    for role in prefixes:  # every missing key before any value is looked at
        if f"{role}_points" not in data:
            raise SceneError(f"{where}: missing key '{role}_points': expected float32 (N, 3) (see docs/formats.md, Scene file)")
        has_names, has_masks = f"{role}_part_names" in data, f"{role}_part_masks" in data
        if has_names != has_masks or (require_parts and not has_names):
            missing = f"{role}_part_masks" if has_names else f"{role}_part_names"
            expected = "str (P,)" if missing.endswith("names") else "bool (N, P)"
            raise SceneError(f"{where}: missing key '{missing}': expected {expected} (see docs/formats.md, Scene file)")
    observations = {}
    for role in prefixes:
        has_names = f"{role}_part_names" in data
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
    extras = {role: observations[extra_prefix(role)] for role in extra_roles}
    scene = Scene(observations["anchor"], observations["function"], source_path=path, extras=extras)
    _warn_about(scene, where)
    return scene


def _check_extra_roles(names: list[str], check: _Checker) -> list[str]:
    """The extra objects' role names: identifiers, distinct, not ``anchor``/``function``, at
    most :data:`MAX_EXTRA_OBJECTS`."""
    expected = f"distinct role names (identifiers such as B), at most {MAX_EXTRA_OBJECTS}"
    if len(names) > MAX_EXTRA_OBJECTS:
        raise check.fail(EXTRA_ROLES_KEY, expected, f"{len(names)} names")
    for name in names:
        if not _ROLE_NAME.match(name) or name in ROLES:
            raise check.fail(EXTRA_ROLES_KEY, expected, repr(name))
    if len(set(names)) != len(names):
        raise check.fail(EXTRA_ROLES_KEY, expected, str(names))
    return names


def _warn_about(scene: Scene, where: str) -> None:
    """Warnings for a scene that is well-formed but probably not what was meant."""
    for role in ROLES:
        count = len(scene.role(role).points)
        if count < FEW_POINTS:
            _warn_once(
                f"{where}: key '{role}_points': only {count} point{'s' if count != 1 else ''} "
                f"(fewer than {FEW_POINTS}); part frames and the primitives' inputs are built from them"
            )
    from scipy.spatial import cKDTree

    f, a = scene.function.points, scene.anchor.points
    distance, _ = cKDTree(a).query(f, distance_upper_bound=OVERLAP_DISTANCE)
    on_a = float(np.isfinite(distance).mean())
    if on_a >= OVERLAP_FRACTION:
        _warn_once(
            f"{where}: {100 * on_a:.0f}% of function_points lie within {OVERLAP_DISTANCE * 1000:g} mm of "
            "anchor_points: F and A overlap (the same cloud twice, or F inside A?)"
        )
