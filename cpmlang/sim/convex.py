"""Convex decomposition of foreign meshes (scenes cpmlang did not make), cached on disk.

A mesh from elsewhere is any triangle soup, often not watertight, so its own convex hull would
fill a vessel's cavity. We use PyBullet's V-HACD (voxel-based, so holes and open edges are no
problem; it ships inside pybullet, ~2 s for a mug), which keeps a vessel's cavity at a
resolution of 200k voxels. Results are cached by a hash of the mesh in
``$CPMLANG_CACHE/convex/<sha>.npz`` (default ``~/.cache/cpmlang``), so a scene is decomposed once.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np

from cpmlang.files import atomic_writer
from cpmlang.sim.bullet import pybullet, quiet

__all__ = ["decompose", "cache_dir"]

_RESOLUTION = 200_000  # voxels; V-HACD's default 100k closes a mug's 4 mm wall gaps less reliably
_VERSION = b"vhacd-1"  # part of the hash: bump when the parameters change


def cache_dir() -> Path:
    """Where decompositions are kept: ``$CPMLANG_CACHE/convex`` or ``~/.cache/cpmlang/convex``."""
    root = os.environ.get("CPMLANG_CACHE") or Path.home() / ".cache" / "cpmlang"
    return Path(root) / "convex"


def _digest(vertices: np.ndarray, faces: np.ndarray) -> str:
    h = hashlib.sha256(_VERSION)
    h.update(np.ascontiguousarray(vertices, np.float32).tobytes())
    h.update(np.ascontiguousarray(faces, np.int32).tobytes())
    return h.hexdigest()[:32]


def decompose(vertices: np.ndarray, faces: np.ndarray) -> list[np.ndarray]:
    """Convex pieces (list of (k, 3) float64 vertex arrays) approximating a triangle mesh."""
    path = cache_dir() / f"{_digest(vertices, faces)}.npz"
    if path.exists():
        try:
            with np.load(path, allow_pickle=False) as data:
                return np.split(data["points"], data["offsets"][1:-1])
        except Exception:  # noqa: BLE001 - a damaged cache entry is recomputed
            pass
    pieces = _vhacd(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
    offsets = np.concatenate([[0], np.cumsum([len(p) for p in pieces])])
    with atomic_writer(path) as file:
        np.savez(file, points=np.concatenate(pieces), offsets=offsets)
    return pieces


def _vhacd(vertices: np.ndarray, faces: np.ndarray) -> list[np.ndarray]:
    p = pybullet()
    with tempfile.TemporaryDirectory(prefix="cpmlang-vhacd-") as folder:
        source, target, log = (os.path.join(folder, name) for name in ("in.obj", "out.obj", "log.txt"))
        with open(source, "w") as file:
            file.writelines(f"v {x:.7f} {y:.7f} {z:.7f}\n" for x, y, z in vertices)
            file.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)
        with quiet():  # V-HACD logs its progress to fd 1
            p.vhacd(source, target, log, resolution=_RESOLUTION)
        pieces = _read_obj_groups(target)
    if not pieces:
        raise RuntimeError("V-HACD produced no convex pieces")
    return pieces


def _read_obj_groups(path: str) -> list[np.ndarray]:
    """The vertices used by each ``o`` group of a V-HACD output file."""
    vertices: list[list[float]] = []
    groups: list[list[int]] = []
    with open(path) as file:
        for line in file:
            if line.startswith("o "):
                groups.append([])
            elif line.startswith("v "):
                vertices.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f ") and groups:
                groups[-1].extend(int(token.split("/")[0]) - 1 for token in line.split()[1:])
    table = np.array(vertices, dtype=np.float64)
    return [table[np.unique(g)] for g in groups if len(np.unique(g)) >= 4]
