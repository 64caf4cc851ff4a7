"""The trajectory file (docs/formats.md, Trajectory file): the output of ``cpmlang run``, the input of ``cpmlang eval``.

One set of dataclasses mirrors the JSON document; :func:`load_trajectory` checks every key and
refuses a malformed file with a :class:`TrajectoryError` naming the file and the key, and
:func:`save_trajectory` checks before it writes (atomically), so a file cpmlang writes always
loads back.

Versions: cpmlang writes ``format_version`` 2, which adds provenance (``cpmlang_version`` and
the ``primitives`` the run used, each with the sha256 of its weights) to version 1. Both read;
a version-1 file reads with ``cpmlang_version`` None and ``primitives`` empty.

Limits (docs/formats.md, Trajectory file): :func:`load_trajectory` reads only regular files of
at most :data:`MAX_TRAJECTORY_BYTES` (64 MiB; ``max_bytes=N`` or ``$CPMLANG_MAX_TRAJECTORY_BYTES``
sets another limit), checked before the JSON is parsed, and refuses JSON nested deeper than
:data:`MAX_JSON_DEPTH` levels (the format needs 5).

Length (~340 lines, over the project's ~300): one file format (docs/formats.md, Trajectory file):
its dataclasses, version-1 reading, the per-key checks and the writer.
"""

from __future__ import annotations

import json
import math
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import cpmlang
from cpmlang.errors import CpmError
from cpmlang.files import atomic_writer
from cpmlang.geometry.poses import is_rigid

__all__ = [
    "ConstraintRecord",
    "PrimitiveRecord",
    "TrajectorySample",
    "TrajectoryFile",
    "TrajectoryError",
    "save_trajectory",
    "save_trajectory_document",
    "load_trajectory",
]

FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
_DOC = "docs/formats.md, Trajectory file"
_SHA256_DIGITS = frozenset("0123456789abcdef")
_ENDPOINT_TOLERANCE = 1e-6
MAX_TRAJECTORY_BYTES = 64 << 20  # 1000 samples of 20 waypoints, as `cpmlang run` writes them, are ~10 MB
MAX_BYTES_VARIABLE = "CPMLANG_MAX_TRAJECTORY_BYTES"
MAX_JSON_DEPTH = 64  # nested lists and objects; a sample's poses are 4 levels below the document


class TrajectoryError(CpmError):
    """A trajectory file (or document) breaks the trajectory format (docs/formats.md, Trajectory file)."""


@dataclass
class ConstraintRecord:
    """One constraint of the skill and whether the sampler used it."""

    relation: str
    function_part: str
    anchor_part: str
    weight: float = 1.0
    used: bool = True
    reason: str | None = None  # why an optional constraint was dropped
    # An analytic relation's record (docs/formats.md, Trajectory file); None for a learned one.
    kind: str | None = None
    object_role: str | None = None
    phase: str | None = None
    options: dict | None = None


@dataclass
class PrimitiveRecord:
    """One primitive a run used (provenance, format_version 2).

    Attributes:
        name: the primitive (relation) name.
        sha256: hex sha256 of its ``model.safetensors``.
        directory: the folder it was loaded from.
    """

    name: str
    sha256: str
    directory: str

    def to_document(self) -> dict:
        return {"name": self.name, "sha256": self.sha256, "directory": self.directory}


@dataclass
class TrajectorySample:
    """One sampled trajectory: key poses (N, 4, 4) and interpolated waypoints (K, 4, 4); and,
    from ``cpmlang run --robot``, how a simulated arm executed it (None otherwise)."""

    rank: int
    poses: np.ndarray
    waypoints: np.ndarray
    execution: dict | None = None


@dataclass
class TrajectoryFile:
    """The whole document; ``samples`` best first.

    ``cpmlang_version`` and ``primitives`` are the provenance of format_version 2 (None and
    empty when read from a version-1 file); a file is written in its ``format_version``.
    """

    skill: str
    samples: list[TrajectorySample]
    skill_file: str = ""
    scene: str = ""
    constraints: list[ConstraintRecord] = field(default_factory=list)
    sampler: dict[str, Any] = field(default_factory=dict)
    format_version: int = FORMAT_VERSION
    cpmlang_version: str | None = cpmlang.__version__
    primitives: list[PrimitiveRecord] = field(default_factory=list)

    def to_document(self) -> dict:
        """The JSON-ready dict of the trajectory format (docs/formats.md, Trajectory file)."""
        constraints = []
        for c in self.constraints:
            entry = {
                "relation": c.relation,
                "function_part": c.function_part,
                "anchor_part": c.anchor_part,
                "weight": float(c.weight),
                "used": bool(c.used),
            }
            if c.reason is not None:
                entry["reason"] = c.reason
            for key in ("kind", "object_role", "phase", "options"):
                if getattr(c, key) is not None:
                    entry[key] = getattr(c, key)
            constraints.append(entry)
        document = {"format_version": self.format_version}
        if self.format_version >= 2:
            document["cpmlang_version"] = self.cpmlang_version
        document.update(
            {
                "skill": self.skill,
                "skill_file": self.skill_file,
                "scene": self.scene,
                "constraints": constraints,
                "sampler": dict(self.sampler),
            }
        )
        if self.format_version >= 2:
            document["primitives"] = [p.to_document() for p in self.primitives]
        document["samples"] = [
            {"rank": s.rank, "poses": np.asarray(s.poses).tolist(), "waypoints": np.asarray(s.waypoints).tolist()}
            | ({"execution": dict(s.execution)} if s.execution is not None else {})
            for s in self.samples
        ]
        return document

    @classmethod
    def from_document(cls, document: Any, where: str = "trajectory") -> TrajectoryFile:
        """Check a parsed document and build the dataclasses; :class:`TrajectoryError` if malformed."""
        return _parse(document, where)


def _fail(where: str, key: str, expected: str, got: Any) -> TrajectoryError:
    return TrajectoryError(f"{where}: key '{key}': expected {expected}, got {got}")


def _field(where: str, obj: dict, key: str, path: str, types: tuple, expected: str, default: Any = ...) -> Any:
    if key not in obj:
        if default is not ...:
            return default
        raise TrajectoryError(f"{where}: missing key '{path}': expected {expected} (see {_DOC})")
    value = obj[key]
    # bool is an int in Python; a weight or a rank given as true/false is a mistake.
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
        raise _fail(where, path, expected, f"{type(value).__name__} {value!r:.40}")
    return value


def _poses(where: str, value: Any, path: str, count: int | None, letter: str = "K") -> np.ndarray:
    expected = f"({count}, 4, 4) rigid transforms" if count else f"({letter}, 4, 4) rigid transforms with {letter} >= 2"
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _fail(where, path, expected, "a ragged or non-numeric list") from None
    if array.ndim != 3 or array.shape[1:] != (4, 4) or (count and len(array) != count) or len(array) < 2:
        raise _fail(where, path, expected, f"shape {array.shape}")
    if not np.isfinite(array).all():
        raise _fail(where, path, expected, "NaN or inf")
    bad = np.flatnonzero(~is_rigid(array))
    if len(bad):
        raise _fail(where, f"{path}[{bad[0]}]", expected, "a matrix that is not a rotation and translation")
    return array


def _primitive_records(where: str, document: dict) -> list[PrimitiveRecord]:
    """The ``primitives`` list of a version-2 document."""
    records = []
    for i, entry in enumerate(_field(where, document, "primitives", "primitives", (list,), "a list")):
        path = f"primitives[{i}]"
        if not isinstance(entry, dict):
            raise _fail(where, path, "an object", type(entry).__name__)
        sha256 = _field(where, entry, "sha256", f"{path}.sha256", (str,), "a string")
        if len(sha256) != 64 or not set(sha256) <= _SHA256_DIGITS:
            raise _fail(where, f"{path}.sha256", "64 lower-case hex digits", repr(sha256[:70]))
        records.append(
            PrimitiveRecord(
                name=_field(where, entry, "name", f"{path}.name", (str,), "a string"),
                sha256=sha256,
                directory=_field(where, entry, "directory", f"{path}.directory", (str,), "a string"),
            )
        )
    return records


def _parse(document: Any, where: str) -> TrajectoryFile:
    if not isinstance(document, dict):
        raise TrajectoryError(f"{where}: expected a JSON object (see {_DOC}), got {type(document).__name__}")
    understood = " or ".join(map(str, READABLE_VERSIONS))
    version = _field(where, document, "format_version", "format_version", (int,), f"the integer {understood}")
    if version not in READABLE_VERSIONS:
        newer = "; written by a newer cpmlang? upgrade cpmlang to read it" if version > FORMAT_VERSION else ""
        raise TrajectoryError(
            f"{where}: key 'format_version': expected {understood} (the trajectory format versions "
            f"cpmlang {cpmlang.__version__} reads), got {version}{newer} (see {_DOC})"
        )
    cpmlang_version, primitives = None, []
    if version >= 2:
        cpmlang_version = _field(where, document, "cpmlang_version", "cpmlang_version", (str,), "a string")
        primitives = _primitive_records(where, document)
    skill = _field(where, document, "skill", "skill", (str,), "a string")
    skill_file = _field(where, document, "skill_file", "skill_file", (str,), "a string", "")
    scene = _field(where, document, "scene", "scene", (str,), "a string", "")
    sampler = _field(where, document, "sampler", "sampler", (dict,), "an object", {})
    constraints = []
    for i, entry in enumerate(_field(where, document, "constraints", "constraints", (list,), "a list", [])):
        path = f"constraints[{i}]"
        if not isinstance(entry, dict):
            raise _fail(where, path, "an object", type(entry).__name__)
        weight = _field(where, entry, "weight", f"{path}.weight", (int, float), "a number", 1.0)
        if not math.isfinite(weight):
            raise _fail(where, f"{path}.weight", "a finite number", weight)
        constraints.append(
            ConstraintRecord(
                relation=_field(where, entry, "relation", f"{path}.relation", (str,), "a string"),
                function_part=_field(where, entry, "function_part", f"{path}.function_part", (str,), "a string"),
                anchor_part=_field(where, entry, "anchor_part", f"{path}.anchor_part", (str,), "a string"),
                weight=float(weight),
                used=_field(where, entry, "used", f"{path}.used", (bool,), "true or false", True),
                reason=_field(where, entry, "reason", f"{path}.reason", (str,), "a string", None),
                kind=_field(where, entry, "kind", f"{path}.kind", (str,), "a string", None),
                object_role=_field(where, entry, "object_role", f"{path}.object_role", (str,), "a string", None),
                phase=_field(where, entry, "phase", f"{path}.phase", (str,), "a string", None),
                options=_options(where, entry, f"{path}.options"),
            )
        )
    raw_samples = _field(where, document, "samples", "samples", (list,), "a non-empty list")
    if not raw_samples:
        raise _fail(where, "samples", "a non-empty list", "[]")
    samples = []
    keyposes = None  # every sample has the first one's number of key poses
    for i, entry in enumerate(raw_samples):
        path = f"samples[{i}]"
        if not isinstance(entry, dict):
            raise _fail(where, path, "an object", type(entry).__name__)
        rank = _field(where, entry, "rank", f"{path}.rank", (int,), "an integer")
        if rank != i:
            raise _fail(where, f"{path}.rank", f"{i} (samples ordered best first)", rank)
        poses = _poses(
            where, _field(where, entry, "poses", f"{path}.poses", (list,), "(N, 4, 4) numbers"), f"{path}.poses", keyposes, "N"
        )
        keyposes = len(poses)
        waypoints = _poses(
            where, _field(where, entry, "waypoints", f"{path}.waypoints", (list,), "(K, 4, 4) numbers"), f"{path}.waypoints", None
        )
        for end, index in (("start", 0), ("end", -1)):
            if np.abs(waypoints[index] - poses[index]).max() > _ENDPOINT_TOLERANCE:
                raise _fail(
                    where,
                    f"{path}.waypoints",
                    f"the {'first' if index == 0 else 'last'} waypoint equal to the {end} pose",
                    "a different matrix",
                )
        execution = _field(where, entry, "execution", f"{path}.execution", (dict,), "an object", None)
        samples.append(TrajectorySample(rank, poses, waypoints, execution))
    return TrajectoryFile(skill, samples, skill_file, scene, constraints, dict(sampler), version, cpmlang_version, primitives)


def save_trajectory(trajectory: TrajectoryFile, path: str | Path) -> None:
    """Check ``trajectory`` and write it as JSON, atomically."""
    document = trajectory.to_document()
    _parse(document, str(path))
    text = json.dumps(document, indent=1, allow_nan=False)
    with atomic_writer(path, "w") as file:
        file.write(text + "\n")


def save_trajectory_document(document: dict, path: str | Path) -> None:
    """Check a document dict (as ``cpmlang run`` builds it) and write it, atomically."""
    save_trajectory(_parse(document, str(path)), path)


def _too_deep(document: Any, limit: int) -> bool:
    """Whether lists and objects nest deeper than ``limit`` (iterative: no recursion limit)."""
    stack = [(document, 1)]
    while stack:
        value, depth = stack.pop()
        children = value.values() if isinstance(value, dict) else value if isinstance(value, list) else None
        if children is None:
            continue
        if depth > limit:
            return True
        stack.extend((child, depth + 1) for child in children if isinstance(child, (dict, list)))
    return False


def load_trajectory(path: str | Path, max_bytes: int | None = None) -> TrajectoryFile:
    """Read and check a trajectory file; :class:`TrajectoryError` for anything malformed.

    Args:
        path: the ``.json`` file; a regular file (not a FIFO or a device).
        max_bytes: the largest file read; default ``$CPMLANG_MAX_TRAJECTORY_BYTES``, else
            :data:`MAX_TRAJECTORY_BYTES` (64 MiB). Checked before the JSON is parsed.
    """
    from cpmlang.scene import byte_limit

    path = Path(path)
    limit = byte_limit(max_bytes, MAX_BYTES_VARIABLE, MAX_TRAJECTORY_BYTES)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise TrajectoryError(f"{path}: no such trajectory file") from None
    except OSError as error:
        raise TrajectoryError(f"{path}: cannot read the trajectory file ({error.strerror or error})") from None
    if not stat.S_ISREG(mode):
        kind = "a directory" if stat.S_ISDIR(mode) else "not a regular file (a FIFO, socket or device?)"
        raise TrajectoryError(f"{path}: {kind}, not a trajectory file")
    try:
        with open(path, "rb") as file:
            data = file.read(limit + 1)
    except OSError as error:
        raise TrajectoryError(f"{path}: cannot read the trajectory file ({error.strerror or error})") from None
    if len(data) > limit:
        raise TrajectoryError(
            f"{path}: larger than the limit of {limit} bytes for a trajectory file; set ${MAX_BYTES_VARIABLE} "
            f"(bytes) to allow more (see {_DOC})"
        )
    deep = False
    try:
        document = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise TrajectoryError(f"{path}: not a JSON trajectory file ({error})") from None
    except RecursionError:
        deep = True
    if deep or _too_deep(document, MAX_JSON_DEPTH):
        raise TrajectoryError(f"{path}: JSON nested more than {MAX_JSON_DEPTH} levels deep, not a trajectory file (see {_DOC})")
    return _parse(document, str(path))


def _options(where: str, entry: dict, path: str) -> dict | None:
    """An analytic constraint's ``options``: names to finite numbers, or None when absent."""
    options = _field(where, entry, "options", path, (dict,), "an object of option names to numbers", None)
    if options is None:
        return None
    for name, value in options.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise _fail(where, f"{path}.{name}", "a finite number", value)
    return {str(name): float(value) for name, value in options.items()}
