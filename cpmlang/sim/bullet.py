"""PyBullet hygiene: quiet DIRECT sessions, compound bodies of convex pieces, exact contact tests.

Three PyBullet habits this module exists to contain:

* Its C code prints to file descriptors 1 and 2 (V-HACD logs, the build banner on import),
  which ``sys.stdout`` redirection cannot catch and which would corrupt ``--json`` output; we
  point both at /dev/null around those calls.
* A mesh loaded by *file name* is cached for the life of the connection, even across
  ``resetSimulation``; visual shapes are built from in-memory vertices, and the compound
  collision shapes (which PyBullet builds only from a file) from files whose names are never
  reused in the process, deleted as soon as they are loaded.
* PyBullet's default collision margin (1 mm per convex shape, so 2 mm between two) reads
  gaps as contacts; every shape here gets margin 0, and ``getClosestPoints(distance=0)`` then reports true penetration as a negative
  distance.
"""

from __future__ import annotations

import ctypes
import itertools
import os
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import numpy as np

from cpmlang.geometry.poses import quaternion_xyzw

__all__ = ["quiet", "pybullet", "session", "Session", "Compound", "PENETRATION_TOLERANCE"]

# Penetration deeper than this is interpenetration (docs/formats.md, Task scores): surfaces that merely touch
# (a tip resting on a floor) do not count. Margin-0 EPA can under-read a flat face-on-face
# overlap (by up to 1/sqrt(3) for boxes), so this is 1 to 1.7 mm of true overlap.
PENETRATION_TOLERANCE = 1e-3

_libc = ctypes.CDLL(None)


@contextmanager
def quiet() -> Iterator[None]:
    """Silence file descriptors 1 and 2 (C-level prints) for the duration of the block."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        _libc.fflush(None)  # C stdio buffers must drain into /dev/null, not into the restored fds
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


_module = None


def pybullet():
    """The pybullet module, imported once without its build banner."""
    global _module
    if _module is None:
        with quiet():
            import pybullet as module
        _module = module
    return _module


_names = itertools.count()


def _write_fresh_file(text: str) -> str:
    """Write ``text`` to a new file whose name this process never used before (the counter),
    so no connection can have a mesh of that name cached; the caller deletes it."""
    handle, name = tempfile.mkstemp(prefix=f"cpmlang-{os.getpid()}-{next(_names)}-", suffix=".obj")
    with os.fdopen(handle, "w") as file:
        file.write(text)
    return name


class Compound:
    """Convex pieces (each (k, 3), local frame) as the OBJ text PyBullet loads, made once."""

    def __init__(self, pieces: Sequence[np.ndarray]):
        chunks, base = [], 0
        for k, v in enumerate(pieces):
            v = np.asarray(v, np.float64)
            # Any faces that mention every vertex will do: Bullet takes the hull of the points.
            fan = np.column_stack([np.full(len(v) - 2, base + 1), np.arange(2, len(v)) + base, np.arange(3, len(v) + 1) + base])
            chunks.append(
                f"o piece{k}\n"
                + ("v %.8f %.8f %.8f\n" * len(v)) % tuple(v.ravel())
                + ("f %d %d %d\n" * len(fan)) % tuple(fan.ravel())
            )
            base += len(v)
        self.obj_text = "".join(chunks)
        # Inertia per kg of a box of the pieces' extent: the moving body is servoed, so only
        # the order matters, and Bullet's guess for a compound ignores where its children sit.
        points = np.concatenate([np.asarray(v) for v in pieces])
        x, y, z = points.max(0) - points.min(0)
        self.unit_inertia = np.array([y * y + z * z, x * x + z * z, x * x + y * y]) / 12


class Session:
    """One DIRECT PyBullet connection; every call goes to this client."""

    def __init__(self, client: int):
        self.p = pybullet()
        self.client = client

    def close(self) -> None:
        with quiet():
            self.p.disconnect(physicsClientId=self.client)

    def __getattr__(self, name):
        # Forward ``session.stepSimulation()`` etc. with this session's client id.
        function = getattr(self.p, name)
        if not callable(function):
            return function
        return lambda *args, **kwargs: function(*args, physicsClientId=self.client, **kwargs)

    # -- bodies ---------------------------------------------------------------------------------

    def convex_body(self, compound: Compound, mass: float = 0.0, pose: np.ndarray | None = None, friction: float = 0.5) -> int:
        """One rigid body whose collision shape is ``compound`` (its local origin is the centre
        of mass, so the reported base pose is the pose of its local frame); mass 0 is static.

        A true compound (one rigid body, ~10x cheaper to step than a multibody of fixed links)
        can only be built from a file: ``createCollisionShapeArray`` keeps at most 16 children
        and a URDF gives each child a 1 mm margin, but an OBJ file with one ``o`` group per
        piece becomes a compound of their hulls whose margin ``changeDynamics`` can set to 0.
        The file name is never reused in this process.
        """
        name = _write_fresh_file(compound.obj_text)
        try:
            shape = self.createCollisionShape(self.p.GEOM_MESH, fileName=name)
        finally:
            os.unlink(name)  # parsed by now
        pose = np.eye(4) if pose is None else pose
        body = self.createMultiBody(
            baseMass=mass,
            baseCollisionShapeIndex=shape,
            basePosition=pose[:3, 3].tolist(),
            baseOrientation=quaternion_xyzw(pose[:3, :3]),
        )
        self.changeDynamics(body, -1, collisionMargin=0.0, lateralFriction=friction, restitution=0.0)
        if mass > 0:
            self.changeDynamics(body, -1, localInertiaDiagonal=(mass * compound.unit_inertia).tolist())
        return body

    def set_pose(self, body: int, pose: np.ndarray) -> None:
        self.resetBasePositionAndOrientation(body, pose[:3, 3].tolist(), quaternion_xyzw(pose[:3, :3]))

    def get_pose(self, body: int) -> np.ndarray:
        position, orientation = self.getBasePositionAndOrientation(body)
        pose = np.eye(4)
        pose[:3, :3] = np.reshape(self.p.getMatrixFromQuaternion(orientation), (3, 3))
        pose[:3, 3] = position
        return pose

    def penetration(self, body_a: int, body_b: int) -> float:
        """Deepest penetration (m, >= 0) between two bodies at their current poses."""
        contacts = self.getClosestPoints(body_a, body_b, 0.0)
        if not contacts:
            return 0.0
        return max(0.0, -min(c[8] for c in contacts))

    def interpenetrate(self, body_a: int, body_b: int) -> bool:
        return self.penetration(body_a, body_b) > PENETRATION_TOLERANCE


@contextmanager
def session() -> Iterator[Session]:
    """A fresh DIRECT connection, always disconnected on exit (also on errors)."""
    p = pybullet()
    with quiet():
        client = p.connect(p.DIRECT)
    sim = Session(client)
    try:
        yield sim
    finally:
        sim.close()
