"""A container's cavity: the volume that counts as "inside" for both scores.

A cavity is a solid of revolution about the z axis of its own frame: an inner radius profile
``radii(heights)`` between the floor and the rim. The profile is always measured on the mesh
by horizontal rays from the axis (the shortest of several directions at each level), because
the ``info`` frustum (``inner_radius_bottom`` to ``inner_radius_top``) lies well inside a curved
bowl: particles resting on its wall would count as outside. For a cpmlang-made container the
axis, floor and rim come from ``info`` (:meth:`Cavity.from_info`); for a foreign mesh they are
measured too (:meth:`Cavity.from_mesh`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

__all__ = ["Cavity"]


@dataclass(frozen=True)
class Cavity:
    """Inside of a container.

    Attributes:
        pose: (4, 4) cavity frame to world; the cavity's axis is the frame's z axis.
        floor_height: z (cavity frame) of the cavity's floor.
        rim_height: z of the rim (top of the opening).
        heights: (K,) increasing heights from ``floor_height`` to ``rim_height``.
        radii: (K,) inner radius at each height.
    """

    pose: np.ndarray
    floor_height: float
    rim_height: float
    heights: np.ndarray
    radii: np.ndarray

    @classmethod
    def from_info(cls, info: dict, pose: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> Cavity:
        """From a generated container: ``info`` (canonical frame), its canonical mesh and its
        canonical-to-world pose."""
        floor, rim = float(info["floor_height"]), float(info["rim_height"])
        heights, radii = _radius_profile(_mesh(vertices, faces), np.zeros(2), floor, rim)
        if not np.isfinite(radii).all():  # a ray escaped: fall back on the (inner) frustum
            radii = np.interp(heights, [floor, rim], [info["inner_radius_bottom"], info["inner_radius_top"]])
        return cls(np.asarray(pose, np.float64), floor, rim, heights, radii)

    @classmethod
    def from_mesh(cls, vertices: np.ndarray, faces: np.ndarray, levels: int = 12, directions: int = 24) -> Cavity | None:
        """Measure the cavity of an upright container mesh (world frame, any triangle soup).

        The rule, for meshes cpmlang did not make (no ``info``), with the container's axis
        assumed vertical (it stands on the table):

        1. rim height = the mesh's highest z.
        2. Vertical rays from above on a 40 x 40 grid over the footprint; a ray whose first hit
           lies more than 30% of the height below the rim looks into the opening, and the
           opening is the largest connected patch of such rays (so that rays slipping past a
           handle do not count). The axis passes through the patch's mean (x, y).
        3. floor height = the median first hit of the opening rays within half the opening's
           radius of the axis (the lowest interior surface along the axis).
        4. radius at each of ``levels`` heights between floor and rim = the shortest of
           ``directions`` horizontal rays from the axis to the first wall they hit
           (conservative: the cavity is the largest cylinder slice that fits).

        Returns None when no opening is found (the object holds nothing).
        """
        mesh = _mesh(vertices, faces)
        low, high = mesh.bounds
        rim = float(high[2])
        height = rim - float(low[2])
        step = max((high[0] - low[0]), (high[1] - low[1])) / 40
        xs = np.arange(low[0] + step / 2, high[0], step)
        ys = np.arange(low[1] + step / 2, high[1], step)
        grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
        origins = np.column_stack([grid, np.full(len(grid), rim + 0.01)])
        depth = _first_hit_distance(mesh, origins, np.tile([0.0, 0.0, -1.0], (len(grid), 1))) - 0.01
        first = rim - depth  # height of the first surface under each ray
        deep = (np.isfinite(depth) & (depth > 0.3 * height)).reshape(len(xs), len(ys))
        labels, count = ndimage.label(deep)
        if count == 0:
            return None
        sizes = ndimage.sum(deep, labels, index=np.arange(1, count + 1))
        opening = (labels == 1 + int(np.argmax(sizes))).reshape(-1)
        if opening.sum() < 3:
            return None
        centre = grid[opening].mean(axis=0)
        spread = np.linalg.norm(grid[opening] - centre, axis=1)
        central = opening.copy()
        central[opening] = spread <= 0.5 * spread.max() + 1e-9
        floor = float(np.median(first[central]))
        if rim - floor < 0.005:
            return None
        heights, radii = _radius_profile(mesh, centre, floor, rim, levels, directions)
        finite = np.isfinite(radii)
        if not finite.any():
            return None
        # A level whose rays all escape (a gap in a non-watertight mesh) takes the narrowest.
        radii = np.where(finite, radii, radii[finite].min())
        pose = np.eye(4)
        pose[:2, 3] = centre
        return cls(pose, floor, rim, heights, radii)

    def moved(self, transform: np.ndarray) -> Cavity:
        """The same cavity after the rigid motion ``transform`` of its container."""
        return Cavity(transform @ self.pose, self.floor_height, self.rim_height, self.heights, self.radii)

    def radius_at(self, z: np.ndarray) -> np.ndarray:
        """Inner radius at heights ``z`` (cavity frame), held constant beyond the ends."""
        return np.interp(z, self.heights, self.radii)

    def local(self, points: np.ndarray) -> np.ndarray:
        """World points (n, 3) in the cavity frame."""
        inverse_rot = self.pose[:3, :3].T
        return (np.asarray(points, np.float64) - self.pose[:3, 3]) @ inverse_rot.T

    def contains(
        self, points: np.ndarray, radial_margin: float = 0.0, above_rim: float = 0.0, below_floor: float = 0.0
    ) -> np.ndarray:
        """(n,) bool: which world points lie inside the cavity (with optional slack)."""
        local = self.local(points)
        z = local[:, 2]
        r = np.linalg.norm(local[:, :2], axis=1)
        return (
            (z >= self.floor_height - below_floor) & (z <= self.rim_height + above_rim) & (r <= self.radius_at(z) + radial_margin)
        )

    def world(self, local: np.ndarray) -> np.ndarray:
        """Cavity-frame points (n, 3) in the world."""
        return np.asarray(local, np.float64) @ self.pose[:3, :3].T + self.pose[:3, 3]


def _mesh(vertices: np.ndarray, faces: np.ndarray):
    import trimesh

    return trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False)


def _radius_profile(mesh, centre: np.ndarray, floor: float, rim: float, levels: int = 12, directions: int = 24):
    """Heights (levels,) from floor to rim and the shortest horizontal ray from the axis
    through ``centre`` to the wall at each (inf where every ray escapes; rays that escape
    through a spout or a gap are ignored)."""
    heights = np.linspace(floor, rim, levels)
    angles = np.linspace(0, 2 * np.pi, directions, endpoint=False)
    rays = np.tile(np.column_stack([np.cos(angles), np.sin(angles), np.zeros(directions)]), (levels, 1))
    z = heights.copy()
    z[0] += min(0.002, (rim - floor) / 4)  # a ray along the floor itself would graze it
    z[-1] -= min(0.002, (rim - floor) / 4)  # and one at the rim's top would miss a round lip
    origins = np.column_stack([np.full((levels * directions, 2), centre), np.repeat(z, directions)])
    return heights, _first_hit_distance(mesh, origins, rays).reshape(levels, directions).min(axis=1)


def _first_hit_distance(mesh, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Distance along each (unit) ray to the first surface it hits; inf for a miss."""
    locations, index_ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=True)
    out = np.full(len(origins), np.inf)
    if len(index_ray):
        distance = np.einsum("ij,ij->i", locations - origins[index_ray], directions[index_ray])
        keep = distance > 1e-9
        np.minimum.at(out, index_ray[keep], distance[keep])
    return out
