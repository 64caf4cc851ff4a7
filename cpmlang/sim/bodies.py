"""The physical model of an observed object: collision pieces, cavity, dense part samples.

Two sources, one result (:class:`ObjectModel`, everything in the world frame as observed):

* a cpmlang-made object (category, seed and pose in the scene): regenerated with
  :func:`cpmlang.objects.generate`; its exact ``convex_pieces``, its ``info`` cavity and dense
  samples of its labelled faces are used;
* a foreign object (only a mesh): V-HACD pieces (:mod:`cpmlang.sim.convex`), a cavity measured
  from the mesh (:meth:`Cavity.from_mesh`) and the scene's observed part points.

If a scene carries a mesh that does not match what the generator now produces (an older
generator), the mesh wins and the object is treated as foreign.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.geometry.points import sample_surface, triangle_areas
from cpmlang.geometry.poses import transform_points
from cpmlang.scene import ObjectObservation
from cpmlang.sim.cavity import Cavity

__all__ = ["ObjectModel", "object_model", "generated", "transform_points", "sample_faces"]

_PART_SAMPLES = 400  # surface samples per part for the containment test


@lru_cache(maxsize=64)
def generated(category: str, seed: int):
    """``cpmlang.objects.generate(category, seed)``, memoised: scene making and scoring share it."""
    from cpmlang.objects import generate

    return generate(category, int(seed))


@lru_cache(maxsize=64)
def _canonical_cavity(category: str, seed: int) -> Cavity | None:
    """A generated container's cavity in its canonical frame (measured once per instance)."""
    obj = generated(category, seed)
    if "rim_height" not in obj.info:
        return None
    return Cavity.from_info(obj.info, np.eye(4), obj.vertices, obj.faces)


# ``count`` points uniformly on the surface of the triangles ``faces`` (area-weighted); the name
# and ``transform_points`` stay here for the modules and tests that import them from sim.
sample_faces = sample_surface


@dataclass
class ObjectModel:
    """What the simulator needs of one object, in the world frame as observed.

    Attributes:
        pieces: convex vertex arrays (k_i, 3) for collision.
        vertices, faces: the surface mesh.
        frame: (4, 4) canonical-to-world pose (generated objects) or the cavity frame /
            identity (foreign ones); its z axis is the object's up axis.
        cavity: the inside of a container, or None.
        parts: part name -> (n, 3) points on that part's surface.
        info: the generator's ``info`` in the canonical frame (empty for foreign objects).
        category: the category, or None.
    """

    pieces: list[np.ndarray]
    vertices: np.ndarray
    faces: np.ndarray
    frame: np.ndarray
    cavity: Cavity | None
    parts: dict[str, np.ndarray]
    info: dict = field(default_factory=dict)
    category: str | None = None

    @property
    def generated(self) -> bool:
        return bool(self.info)

    def moved(self, transform: np.ndarray) -> ObjectModel:
        """The same object after ``x -> transform @ x`` (poses as in docs/formats.md, Conventions)."""
        cavity = None if self.cavity is None else self.cavity.moved(transform)
        return ObjectModel(
            [transform_points(transform, p) for p in self.pieces],
            transform_points(transform, self.vertices),
            self.faces,
            transform @ self.frame,
            cavity,
            {k: transform_points(transform, v) for k, v in self.parts.items()},
            self.info,
            self.category,
        )


def object_model(observation: ObjectObservation, role: str = "object") -> ObjectModel:
    """Build the physical model of an observation (see the module docstring for the rules)."""
    if observation.is_generated:
        obj = generated(observation.category, int(observation.seed))
        pose = np.asarray(observation.pose, np.float64)
        vertices = transform_points(pose, obj.vertices)
        if not observation.has_mesh or _same_mesh(vertices, obj.faces, observation):
            rng = np.random.default_rng(0)
            parts = {
                name: transform_points(pose, sample_faces(obj.vertices, obj.faces[mask], _PART_SAMPLES, rng))
                for name, mask in obj.face_parts.items()
                if mask.any()
            }
            cavity = _canonical_cavity(obj.category, obj.seed)
            cavity = None if cavity is None else cavity.moved(pose)
            return ObjectModel(
                [transform_points(pose, p) for p in obj.convex_pieces],
                vertices,
                np.asarray(obj.faces, np.int64),
                pose,
                cavity,
                parts,
                dict(obj.info),
                obj.category,
            )
    if not observation.has_mesh:
        raise CpmError(
            f"the scene's {role} object has no mesh and is not a cpmlang-made object (category, seed, pose): "
            f"simulation needs {role}_mesh_vertices and {role}_mesh_faces (see docs/formats.md, Scene file)"
        )
    from cpmlang.sim.convex import decompose

    vertices = observation.mesh_vertices.astype(np.float64)
    faces = observation.mesh_faces.astype(np.int64)
    _check_mesh(vertices, faces, role)
    cavity = Cavity.from_mesh(vertices, faces)
    parts = {name: observation.part_points(name).astype(np.float64) for name in observation.part_names}
    frame = cavity.pose if cavity is not None else np.eye(4)
    return ObjectModel(decompose(vertices, faces), vertices, faces, frame, cavity, parts, {}, observation.category)


def _check_mesh(vertices: np.ndarray, faces: np.ndarray, role: str) -> None:
    """A mesh the simulator can use: at least one triangle of non-zero area."""
    keys = f"{role}_mesh_vertices and {role}_mesh_faces"
    if len(vertices) == 0 or len(faces) == 0:
        raise CpmError(
            f"the scene's {role} object has an empty mesh ({len(vertices)} vertices, {len(faces)} faces): "
            f"simulation needs a triangle mesh in {keys} (see docs/formats.md, Scene file)"
        )
    area = triangle_areas(vertices, faces).sum()
    if not area > 0:
        raise CpmError(
            f"the scene's {role} object's mesh has no area ({len(faces)} degenerate faces): "
            f"simulation needs a triangle mesh in {keys} (see docs/formats.md, Scene file)"
        )


def _same_mesh(vertices: np.ndarray, faces: np.ndarray, observation: ObjectObservation) -> bool:
    return (
        observation.mesh_vertices.shape == vertices.shape
        and observation.mesh_faces.shape == faces.shape
        and np.abs(observation.mesh_vertices - vertices).max() < 1e-4
        and np.array_equal(observation.mesh_faces, faces)
    )
