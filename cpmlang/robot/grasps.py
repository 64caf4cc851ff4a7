"""Antipodal grasps on F, and the parallel gripper they are checked with.

A grasp is a pose of the gripper's tool frame (:mod:`cpmlang.robot.arm`: z the approach, y the
closing direction) on F as observed, with the opening it needs and the part it holds.
:func:`grasp_candidates` samples them from F's surface mesh: a surface point, its inward normal
as the closing direction, and the pinch two flat parallel pads closing along it would make,
the extent along that line of F's surface within a pad's radius of it, as far as it is
connected to the point through surface or through F's material (:func:`_pinch`: a mug's wall,
not its whole cavity; a solid round handle across its diameter, where the line meets no surface
between its two faces). Before material counted, 4 of the 20 screwdrivers of the robot
benchmark's development scenes had no usable grasp at the table pose (their handles, wider than
a pad, were pinched only across their edges); all 20 have hundreds now. A pinch must be
narrower than the open gripper and antipodal: F's outward normals where the pads touch, averaged
over a pad's patch (so a rounded handle, touched at its extremes, qualifies), within
:data:`ANTIPODAL_ANGLE` of the closing line; on the robot benchmark's development scenes this
test took the expert's pours from 11 to 16 executed of 20, most of the rest having slipped off
sloped walls. Each pinch is tried with :data:`APPROACHES` approach directions about its closing
axis. The first contacts are drawn by area, topped up on F's steep faces until they make
:data:`STEEP_SHARE` of them: a fork or scissors lying flat is nearly all top and bottom, and its
few side contacts are the only pinches the fingers can reach from above. On the robot
benchmark's development scenes this took safe placing from 13 to 14 of 18 cases with an
executable sample (a pair of scissors that had no usable grasp got three) and 28 to 29 of 54
samples executed; pouring, on 12 development cases x 2 samples, kept every outcome (22
executed) and its mean executed score (80.5 against 81.7: two pours held elsewhere).

A thinner pinch was tried and not adopted (`results/robot-development-safe_place-thin-pinch.md`):
with :data:`MIN_COVER` at 2 mm and the fingertips taken down to 1 mm above the table, a fork's
or scissors' handle lying flat (2.5-5 mm thick) had grasps where it had none (no grasp 7 to 3
of 54 development samples), but in physics the fingers then closed on nothing (1 to 6): the
last millimetres of the real fingertip do not press where the box model's do. Executed samples
stayed at 29.

Which part a grasp holds is a rule on the part names, not a model: a contact within
:data:`HEAD_CLEARANCE` of a tool's ``head`` rejects the grasp (a knife is never held by its
blade); a tool is held by its ``body``; a container by its ``handle`` or its ``body`` first,
then its ``rim``, never by its ``bottom`` (the hand would be under the pour). Candidates are
ranked by that preference, then by their distance from F's centre (2 cm bins: the torque the
pads must resist, so a pan is not lifted by the far end of its handle), then by how much of F
the pads press on along the approach (a pinch at the very edge of a handle slips), then by how
nearly they approach from above.

:class:`Gripper` is the hand and its two fingers as three boxes (measured from the Panda's
collision meshes), for checks that do not need the arm: the open gripper against F at the
table pose, and the gripper against A and the table along the trajectory.

Length (~340 lines, a little over the project's ~300): the candidates and the gripper model they
are measured with share the finger's dimensions, and each rule above is a few lines of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.geometry.poses import pose_from

__all__ = ["Grasp", "Gripper", "grasp_candidates", "PART_PREFERENCE"]

PAD_RADIUS = 0.008  # m: the surface a finger pad presses on, about the line of closing
PINCH_GAP = 0.006  # m: a wider gap along the line separates what the pads pinch from what lies beyond
SURFACE_SAMPLES = 6000  # points of F's surface the pinches are measured on
PAD_GAP = 0.072  # m between the Panda's finger pads fully open (collision meshes)
MIN_WIDTH = 0.002  # m: thinner than this is a surface sampled twice, not a pair
OPEN_CLEARANCE = (
    0.02  # m opened beyond the object's width on approach (1 cm each side: a pad that grazes a round handle rolls it away)
)
HEAD_CLEARANCE = 0.01  # m: a contact this near a head sample holds the head
PART_RADIUS = 0.006  # m: a contact this near a part's samples is on that part
APPROACHES = 12  # approach directions tried about each closing axis
# At least this share of the first contacts lies on F's steep faces (normal within 60 degrees
# of level), the rest drawn by area: a thin tool lying flat is nearly all top and bottom, whose
# pinches close vertically with a finger under F, so area alone gives its sides, where the
# fingers can close from above, a few contacts (module docstring).
STEEP_SHARE = 0.5
DEPTHS = (-0.016, -0.012, -0.008, 0.0, 0.008, 0.016)  # m the tool frame sits beyond the contacts' middle along the approach
MIN_COVER = 0.004  # m of F along the approach that the pads must press on
# Antipodal: at each end of the pinch F's outward normal (averaged over what a pad touches)
# lies within this angle of the closing line. A steeper slope (a bowl's rounded foot) is a
# wedge that the squeeze pushes out of the hand as soon as F is lifted.
ANTIPODAL_ANGLE = np.radians(20.0)
CONTACT_DEPTH = 0.002  # m into the pinch from each end: the surface a pad touches first

# The parts each kind may be held by, in tiers of preference (a lower tier is better; a part
# not listed is never held). A container's handle and body are one tier: which of them is
# nearer F's centre decides, so a pan is not lifted by the far end of its handle.
PART_PREFERENCE = {"container": {"handle": 0, "body": 0, "rim": 1}, "tool": {"body": 0}}

# The gripper as boxes in the tool frame: (centre, half extents). Hand behind the fingers; the
# fingers' y span is set by the opening (:meth:`Gripper.boxes`). A finger is its collision
# mesh's convex hull (tool-frame x within 10.5 mm, z from -46.5 to +7.2 mm) grown by the 1 mm
# Bullet keeps around it (a closest-point query from the fingertip reads 1 mm short). These
# were once read off the links' AABBs, which Bullet pads by a further 3 mm: the box fingertips
# then reached 3 mm lower than the real ones, so on a fork or spoon lying flat the fingers
# closed above it ("closed on nothing"); on the robot benchmark's development scenes the
# measured fingers took safe placing from 9 to 12 of 18 cases with an executable sample (3 each).
# The hand's box keeps that padding: a hand taken too large only rejects more grasps.
_HAND = (np.array([0.0, 0.0, -0.085]), np.array([0.036, 0.105, 0.05]))
_FINGER_X, _FINGER_Z = 0.0115, (-0.0475, 0.0082)
_FINGER_THICKNESS = 0.02


@dataclass(frozen=True)
class Grasp:
    """One grasp on F as observed: the tool frame ``pose`` (4, 4, world), the ``width`` of F
    between the contacts (m), the ``part`` held and the two ``contacts`` (2, 3)."""

    pose: np.ndarray
    width: float
    part: str
    contacts: np.ndarray

    @property
    def opening(self) -> float:
        """How far the fingers open on approach (m)."""
        return min(self.width + OPEN_CLEARANCE, PAD_GAP)

    def at(self, transform: np.ndarray) -> np.ndarray:
        """The tool frame's pose once F has moved by the trajectory transform ``transform``."""
        return transform @ self.pose

    def to_dict(self) -> dict:
        return {"part": self.part, "width": round(self.width, 4), "pose": np.round(self.pose, 6).tolist()}


def object_kind(model) -> str:
    """``tool`` or ``container``: the catalogue's kind, else by the parts (a head means a tool)."""
    from cpmlang.objects.catalog import CATEGORIES

    if model.category in CATEGORIES:
        return CATEGORIES[model.category].kind
    return "tool" if "head" in model.parts else "container"


def _part_of(point: np.ndarray, parts: dict[str, np.ndarray], kind: str) -> str:
    """The part a contact point holds (module docstring); ``head`` wins for tools."""

    def near(name: str, radius: float) -> bool:
        samples = parts.get(name)
        return samples is not None and len(samples) and float(np.min(np.linalg.norm(samples - point, axis=1))) <= radius

    if kind == "tool":
        return "head" if near("head", HEAD_CLEARANCE) or near("tip", HEAD_CLEARANCE) else "body"
    for name in ("handle", "bottom", "rim"):
        if near(name, PART_RADIUS):
            return name
    return "body"


def _unit(v) -> np.ndarray:
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


def _line(points: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For the line ``origin + t axis``: each surface point's ``t`` (n,) and whether it lies
    within :data:`PAD_RADIUS` of the line (n,), what a pad closing along it can touch."""
    offset = points - origin
    along = offset @ axis
    near = np.linalg.norm(offset - along[:, None] * axis, axis=1) <= PAD_RADIUS
    return along, near


def _pinch(along: np.ndarray, near: np.ndarray, facing: np.ndarray | None = None) -> tuple[float, float] | None:
    """Where two parallel pads closing along a line (:func:`_line`, from a surface point whose
    inward normal is the line) touch F: the range of ``t`` of the surface points near the line
    that are connected to its origin: no gap wider than :data:`PINCH_GAP` between them, unless
    the gap is F's material (a solid handle between its two faces) rather than air (a mug's
    cavity). With ``facing`` (each point's outward normal along the line), a gap is material
    when the surface just before it, coming from the origin, faces back towards the origin:
    the line enters F there. Without it every wide gap is air."""
    order = np.argsort(along[near], kind="stable")
    t = along[near][order]
    if not len(t):
        return None
    f = facing[near][order] if facing is not None else None

    def material(edge: int, upwards: bool) -> bool:
        if f is None:
            return False
        band = (t >= t[edge] - CONTACT_DEPTH) & (t <= t[edge]) if upwards else (t <= t[edge] + CONTACT_DEPTH) & (t >= t[edge])
        return bool(f[band].mean() < 0) if upwards else bool(f[band].mean() > 0)

    gaps = np.flatnonzero(np.diff(t) > PINCH_GAP)
    start = int(np.searchsorted(t, -PINCH_GAP))  # the samples about the origin itself
    low_gaps = [g for g in gaps[gaps < start][::-1] if not material(g + 1, upwards=False)]
    high_gaps = [g for g in gaps[gaps >= start] if not material(g, upwards=True)]
    low = t[low_gaps[0] + 1] if low_gaps else t[0]
    high = t[high_gaps[0]] if high_gaps else t[-1]
    return float(low), float(high)


def _antipodal(normals: np.ndarray, along: np.ndarray, near: np.ndarray, axis: np.ndarray, pinch: tuple[float, float]) -> bool:
    """Whether F's outward normals at both ends of ``pinch`` (from :func:`_pinch`, on the same
    line) are within :data:`ANTIPODAL_ANGLE` of the closing line: ``-axis`` where the first pad
    touches, ``axis`` at the other (module docstring)."""
    low, high = pinch
    depth = min(CONTACT_DEPTH, (high - low) / 3)  # a thin wall's two faces stay apart
    cosine = np.cos(ANTIPODAL_ANGLE)
    for side, band in ((-1.0, (along >= low) & (along <= low + depth)), (1.0, (along <= high) & (along >= high - depth))):
        touched = normals[near & band]
        if not len(touched):
            return False
        mean = touched.sum(axis=0)
        if side * (mean @ axis) < cosine * np.linalg.norm(mean):
            return False
    return True


def grasp_candidates(model, seed: int = 0, samples: int = 300) -> list[Grasp]:
    """Parallel-jaw grasps on ``model`` (an :class:`~cpmlang.sim.bodies.ObjectModel`, world frame
    as observed), best first (module docstring).

    Args:
        model: F's physical model; its surface mesh is sampled.
        seed: the surface samples' seed (the same seed gives the same candidates).
        samples: surface points tried as the first contact, by area (more are added on steep
            faces up to :data:`STEEP_SHARE` of them).
    """
    from cpmlang.geometry.points import sample_surface

    kind = object_kind(model)
    preference = PART_PREFERENCE[kind]
    vertices, faces = np.asarray(model.vertices, np.float64), np.asarray(model.faces)
    if len(faces) == 0:
        raise CpmError("F has no surface mesh to find grasps on")
    rng = np.random.default_rng(seed)
    cloud, cloud_faces = sample_surface(vertices, faces, SURFACE_SAMPLES, rng, return_faces=True)
    points, hit = sample_surface(vertices, faces, samples, rng, return_faces=True)
    face_normals = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]])
    face_normals /= np.maximum(np.linalg.norm(face_normals, axis=1, keepdims=True), 1e-12)
    steep = np.flatnonzero(np.abs(face_normals[:, 2]) < 0.5)
    missing = int(STEEP_SHARE * samples) - int(np.isin(hit, steep).sum())
    if missing > 0 and len(steep):
        more, more_hit = sample_surface(vertices, faces[steep], missing, rng, return_faces=True)
        points, hit = np.concatenate([points, more]), np.concatenate([hit, steep[more_hit]])
    cloud_normals, normals = face_normals[cloud_faces], face_normals[hit]
    centre = cloud.mean(axis=0)
    up = np.array([0.0, 0.0, 1.0])
    candidates: list[tuple[tuple, Grasp]] = []
    pairs = [(index, point, -normal) for index, (point, normal) in enumerate(zip(points, normals))]
    # Flat pads close on a slanted or rounded side level as well: the horizontal closing too.
    pairs += [
        (index, point, _unit([-normal[0], -normal[1], 0.0]))
        for index, (point, normal) in enumerate(zip(points, normals))
        if abs(normal[2]) < 0.8
    ]
    for index, point, closing in pairs:
        along, near = _line(cloud, point, closing)
        pinch = _pinch(along, near, cloud_normals @ closing)
        if pinch is None:
            continue
        width = pinch[1] - pinch[0]
        if not (MIN_WIDTH <= width <= PAD_GAP - OPEN_CLEARANCE) or not _antipodal(cloud_normals, along, near, closing, pinch):
            continue
        contacts = np.stack([point + pinch[0] * closing, point + pinch[1] * closing])
        labels = [_part_of(c, model.parts, kind) for c in contacts]
        if any(label not in preference for label in labels):
            continue
        part = max(labels, key=lambda label: (preference[label], label == "body"))  # the worse contact names it
        middle = contacts.mean(axis=0)
        # Approach directions about the closing axis, the first the most nearly from above.
        down = np.array([0.0, 0.0, -1.0]) - closing * -closing[2]
        a = _unit(down) if np.linalg.norm(down) > 1e-6 else _unit(np.cross(closing, [1.0, 0.0, 0.0]))
        b = np.cross(closing, a)
        # F's surface between the two pads' planes: what the pads can press on.
        slab = cloud[np.abs((cloud - middle) @ closing) <= width / 2 + 1e-3]
        for k in range(APPROACHES):
            angle = 2 * np.pi * k / APPROACHES
            approach = np.cos(angle) * a + np.sin(angle) * b
            rotation = np.column_stack([np.cross(closing, approach), closing, approach])
            sideways = np.abs((slab - middle) @ rotation[:, 0]) <= _FINGER_X
            along = (slab[sideways] - middle) @ approach
            for depth in DEPTHS:
                # How far along the approach the pads press on F (their z range in the tool frame).
                pressed = along[(along - depth >= _FINGER_Z[0]) & (along - depth <= _FINGER_Z[1])]
                cover = float(pressed.max() - pressed.min()) if len(pressed) else 0.0
                if cover < MIN_COVER:
                    continue
                grasp = Grasp(pose_from(rotation, middle + depth * approach), width, part, contacts)
                # Best first (module docstring): the part's tier, nearness to F's centre, the
                # pads' cover, approaching from above.
                distance = int(np.linalg.norm(middle - centre) / 0.02)
                key = (preference[part], distance, -int(cover / 0.005), -round(float(approach @ -up), 2), index, k, depth)
                candidates.append((key, grasp))
    candidates.sort(key=lambda item: item[0])
    return [grasp for _, grasp in candidates]


class Gripper:
    """The hand and fingers as a body of boxes in a kinematic session, at a given opening."""

    def __init__(self, sim, opening: float):
        self.sim = sim
        boxes = self.boxes(opening)
        shape = sim.createCollisionShapeArray(
            [sim.p.GEOM_BOX] * len(boxes),
            halfExtents=[h.tolist() for _, h in boxes],
            collisionFramePositions=[c.tolist() for c, _ in boxes],
        )
        self.body = sim.createMultiBody(0, shape)
        sim.changeDynamics(self.body, -1, collisionMargin=0.0)

    @staticmethod
    def boxes(opening: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """(centre, half extents) of the hand and the two fingers in the tool frame."""
        z_low, z_high = _FINGER_Z
        half = np.array([_FINGER_X, _FINGER_THICKNESS / 2, (z_high - z_low) / 2])
        fingers = [
            (np.array([0.0, side * (opening / 2 + _FINGER_THICKNESS / 2), (z_high + z_low) / 2]), half) for side in (-1.0, 1.0)
        ]
        return [_HAND, *fingers]

    @staticmethod
    def enclosing(poses: np.ndarray, openings: np.ndarray, points: np.ndarray, tolerance: float = 1e-3) -> np.ndarray:
        """For each tool pose (n, 4, 4) with its opening (n,), whether any of ``points`` (m, 3)
        lies inside the gripper deeper than ``tolerance``: a quick, vectorised test on surface
        samples, before the exact one."""
        local = np.matmul(points[None] - poses[:, None, :3, 3], poses[:, :3, :3])  # (n, m, 3) in each tool frame
        inside = np.zeros(len(poses), bool)
        for box, (centre, half) in enumerate(Gripper.boxes(0.0)):
            centres = np.broadcast_to(centre, (len(poses), 3)).copy()
            if box:  # a finger: its y centre moves out with the opening
                centres[:, 1] = np.sign(centre[1]) * (openings / 2 + _FINGER_THICKNESS / 2)
            inside |= np.all(np.abs(local - centres[:, None]) < half - tolerance, axis=2).any(axis=1)
        return inside

    @staticmethod
    def lowest(pose: np.ndarray, opening: float) -> float:
        """The lowest height (m) of the gripper at tool pose ``pose``: below 0 it is in the table."""
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        return min(
            float(((centre + corners * half) @ pose[:3, :3].T + pose[:3, 3])[:, 2].min())
            for centre, half in Gripper.boxes(opening)
        )

    def touches(self, pose: np.ndarray, other: int, tolerance: float = 1e-3) -> bool:
        """Whether the gripper at tool pose ``pose`` penetrates body ``other``."""
        self.sim.set_pose(self.body, pose)
        return any(c[8] < -tolerance for c in self.sim.getClosestPoints(self.body, other, 0.0))
