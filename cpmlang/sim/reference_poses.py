"""Hand-computed good trajectories: the expert demonstrations' (and the tests') key poses.

Both constructors read the objects' geometry (the regenerated instances, or for foreign
objects their measured cavity and observed parts) and return world-frame key poses (2, 4, 4)
as in docs/formats.md, Conventions, parametrised by the task's natural spread:

* :func:`good_pour_poses`: pour from any side of A at any tilt. F starts upright above (or
  beside and above) where it ends, and ends tilted by ``tilt`` about the horizontal axis
  that turns its opening towards A, its rim over A's opening and its lowest point
  ``clearance`` above A's top. The handle
  (where F has one) starts pointing away from A, so the tilt carries it over the top.
* :func:`good_place_poses`: a tool head-down into A, leaning by ``lean`` towards
  ``lean_direction``, turned by ``yaw`` about the vertical, its head ``offset`` from A's axis;
  the tip ends ``tip_gap`` above A's floor, and the start is the same pose lifted until the tip
  is ``start_height`` above A's rim.

With ``keyposes=3`` each adds the expert's middle waypoint (docs/formats.md, Key poses and
waypoints): a pour carries F upright to right above where it tilts (at the start's height,
its centroid over where it ends) and then tilts it in place; a placement passes the pose at
which the tip reaches A's rim (the straight descent, with the moment the head enters A marked).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from cpmlang.errors import CpmError
from cpmlang.geometry.poses import pose_from, transform_points
from cpmlang.geometry.se3 import keypose_path
from cpmlang.scene import Scene
from cpmlang.sim.bodies import ObjectModel, object_model

__all__ = ["good_pour_poses", "good_place_poses"]


def _horizontal(v: np.ndarray) -> np.ndarray:
    v = np.array([v[0], v[1], 0.0])
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


def _canonical_frame(model: ObjectModel, forward_part: str, origin: np.ndarray) -> np.ndarray:
    """Canonical-to-world pose of an object: the generator's, or for a foreign object one with
    z up and x towards ``forward_part`` (a container's handle, a tool's head)."""
    if model.generated:
        return model.frame
    forward = model.parts.get(forward_part)
    x = _horizontal(forward.mean(axis=0) - origin) if forward is not None and len(forward) else np.array([1.0, 0, 0])
    z = np.array([0.0, 0.0, 1.0])
    return pose_from(np.column_stack([x, np.cross(z, x), z]), origin)


def _check_keyposes(keyposes: int) -> None:
    if keyposes not in (2, 3):
        raise CpmError(f"the experts demonstrate 2 or 3 key poses (start, [middle,] end), not {keyposes}")


def _to_trajectory(target: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Trajectory transform T (x_target = T x_scene) that puts the canonical frame at ``target``."""
    return target @ np.linalg.inv(frame)


def good_pour_poses(
    scene: Scene,
    side_angle: float = 0.0,
    tilt: float = np.radians(120),
    *,
    offset: float = 0.3,
    aim: float = 0.0,
    clearance: float = 0.015,
    lateral: float = 0.0,
    start_shift: float = 0.0,
    start_bearing: float = 0.0,
    start_rise: float = 0.0,
    keyposes: int = 2,
) -> np.ndarray:
    """Key poses (``keyposes``, 4, 4) of a pour from F into A (module docstring).

    Args:
        scene: a scene whose F and A are containers.
        side_angle: bearing (rad, world frame) of F as seen from A's axis.
        tilt: final tilt of F's axis from vertical (rad), e.g. 95 to 135 degrees.
        offset: F's aim point ends this fraction of A's opening radius from A's axis towards
            F's side (negative: towards the far side).
        lateral: and this fraction of A's opening radius across (to the left seen from F).
        aim: F's aim point, from its rim centre (0) to its lip (1, the rim point facing A,
            the lowest point of the rim once tilted). Aiming the rim centre scored best in a
            sweep over F and A categories (fast tilts throw particles out of the whole opening).
        clearance: F's lowest point stays this far (m) above A's highest point throughout.
        start_shift: F starts this far (m, horizontally) from right above where its centroid
            ends ...
        start_bearing: ... in this direction (rad from the outward bearing ``side_angle``,
            positive anticlockwise) ...
        start_rise: ... and this much (m) higher than its lowest point's clearance needs.
        keyposes: 2 (start, end) or 3 (start, upright over where F tilts, end).
    """
    _check_keyposes(keyposes)
    anchor, function = object_model(scene.anchor, "anchor"), object_model(scene.function, "function")
    if anchor.cavity is None or function.cavity is None:
        raise CpmError("a pour needs two containers (F and A with cavities)")
    frame = _canonical_frame(function, "handle", function.cavity.pose[:3, 3])
    canonical = transform_points(np.linalg.inv(frame), function.vertices)
    # F's aim point: on the segment from its rim centre to the lip, the rim point that faces A
    # (canonical -x, the side opposite the handle).
    rim = function.cavity.rim_height
    aim_point = transform_points(
        np.linalg.inv(frame), function.cavity.world(np.array([[-aim * float(function.cavity.radius_at(rim)), 0, rim]]))
    )[0]
    outward = np.array([np.cos(side_angle), np.sin(side_angle), 0.0])  # from A's axis towards F
    towards_a = -outward
    yaw = Rotation.from_rotvec([0, 0, side_angle]).as_matrix()  # canonical +x (handle) -> outward
    tilt_axis = np.cross([0.0, 0.0, 1.0], towards_a)  # turning z about it by +tilt leans z towards A
    end_rotation = Rotation.from_rotvec(tilt_axis * tilt).as_matrix() @ yaw

    axis = anchor.cavity.pose[:3, 3]
    opening = float(anchor.cavity.radius_at(anchor.cavity.rim_height))
    top = float(anchor.vertices[:, 2].max())
    across = np.array([-outward[1], outward[0]])
    aim_target = axis[:2] + opening * (offset * outward[:2] + lateral * across)
    end_xy = aim_target - (end_rotation @ aim_point)[:2]
    end_z = top + clearance - (canonical @ end_rotation.T)[:, 2].min()
    end = _to_trajectory(pose_from(end_rotation, [*end_xy, end_z]), frame)

    # Start: upright, same yaw, F's centroid `start_shift` from over where it ends, bottom
    # `clearance + start_rise` above A's top.
    centre = scene.function.centroid
    end_centre = transform_points(end, centre[None])[0]
    start_canonical_centre = transform_points(np.linalg.inv(frame), centre[None])[0]
    shift = start_shift * np.array([np.cos(side_angle + start_bearing), np.sin(side_angle + start_bearing)])
    start_xy = end_centre[:2] + shift - (yaw @ start_canonical_centre)[:2]
    start_z = top + clearance + start_rise - canonical[:, 2].min()
    start = _to_trajectory(pose_from(yaw, [*start_xy, start_z]), frame)

    keys = [start, end]
    if keyposes == 3:  # upright at the start's height, the centroid right over where it ends
        middle = start.copy()
        middle[:2, 3] += end_centre[:2] - transform_points(start, centre[None])[0, :2]
        keys = [start, middle, end]
    # The path turns F about its centroid; lift every pose if any waypoint dips below the
    # clearance (F's support towards -z can dip between the two ends).
    keys = np.stack(keys)
    waypoints = keypose_path(keys, np.linspace(0, 1, 24 * (keyposes - 1) + 1), center=centre)
    lowest = min(transform_points(w, function.vertices)[:, 2].min() for w in waypoints)
    keys[:, 2, 3] += max(0.0, top + clearance - lowest)
    return keys


def good_place_poses(
    scene: Scene,
    lean: float = 0.0,
    lean_direction: float = 0.0,
    yaw: float = 0.0,
    *,
    tip_gap: float = 0.005,
    start_height: float = 0.03,
    offset: float = 0.0,
    offset_direction: float = 0.0,
    keyposes: int = 2,
) -> np.ndarray:
    """Key poses (``keyposes``, 4, 4) of placing the tool F head-down into the container A.

    Args:
        scene: a scene whose F is a tool with a ``head`` part and A a container.
        lean: tilt of the tool from vertical (rad), e.g. up to 12 degrees.
        lean_direction: bearing (rad) towards which the tool's upper end leans.
        yaw: turn of the tool about its own (vertical) length axis (rad).
        tip_gap: the tip's final height (m) above A's floor.
        start_height: at the start the tip is this far (m) above A's rim.
        offset: the head's footprint ends this fraction of A's floor radius from A's axis ...
        offset_direction: ... in this direction (rad, world frame).
        keyposes: 2 (start, end) or 3 (start, the tip at A's rim, end).
    """
    _check_keyposes(keyposes)
    anchor, function = object_model(scene.anchor, "anchor"), object_model(scene.function, "function")
    cavity = anchor.cavity
    if cavity is None:
        raise CpmError("a placement needs an anchor object with a cavity (a container)")
    head = function.parts.get("head")
    if head is None or not len(head):
        raise CpmError("a placement needs the function object's 'head' part")
    frame = _canonical_frame(function, "head", function.vertices.mean(axis=0))
    to_canonical = np.linalg.inv(frame)
    # Canonical x (towards the head) points straight down, then the turn and the lean.
    down = Rotation.from_rotvec([0, np.pi / 2, 0]).as_matrix()
    lean_axis = np.cross([0.0, 0.0, 1.0], [np.cos(lean_direction), np.sin(lean_direction), 0.0])
    rotation = Rotation.from_rotvec(lean_axis * lean).as_matrix() @ Rotation.from_rotvec([0, 0, yaw]).as_matrix() @ down
    vertices = transform_points(to_canonical, function.vertices) @ rotation.T
    head_points = transform_points(to_canonical, head) @ rotation.T
    # Centre the head's footprint on A's axis, at A's floor height.
    floor = cavity.world(np.array([[0.0, 0.0, cavity.floor_height]]))[0]
    footprint = 0.5 * (head_points[:, :2].min(axis=0) + head_points[:, :2].max(axis=0))
    shift = offset * float(cavity.radius_at(cavity.floor_height)) * np.array([np.cos(offset_direction), np.sin(offset_direction)])
    translation = [*(floor[:2] + shift - footprint), floor[2] + tip_gap - vertices[:, 2].min()]
    end = _to_trajectory(pose_from(rotation, translation), frame)
    start = end.copy()
    start[2, 3] += cavity.rim_height - cavity.floor_height + start_height
    if keyposes == 2:
        return np.stack([start, end])
    middle = end.copy()
    middle[2, 3] += cavity.rim_height - cavity.floor_height
    return np.stack([start, middle, end])
