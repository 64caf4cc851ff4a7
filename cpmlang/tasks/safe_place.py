"""Placing a sharp tool F head-down into a holder A, for safety (paper, section 4; skills/safe_place.cpm).

Expert (it samples the task, not the answer): head down into A, a lean of up to 40 degrees in
a random direction, any yaw, the head's footprint up to A's floor radius off A's axis,
the tip ending 0.3-3 cm above A's floor and starting 1-8 cm above its rim
(:func:`cpmlang.sim.reference_poses.good_place_poses`). Leaning tools and off-centre heads hit
A's wall and rim: only the successes are kept.

Score (docs/formats.md, Task scores): interpenetration at the start pose scores 0. F is swept
kinematically from start towards end in steps of at most :data:`SWEEP_STEP` m /
:data:`SWEEP_ANGLE` rad until it first penetrates A (the contact point is refined by bisection).
If at that executed pose F's tip (at least :data:`TIP_INSIDE_FRACTION` of its surface) is not in
A's cavity, or less than :data:`HEAD_INSIDE_FRACTION` of its head is, the orientation is wrong and
the score is 0; otherwise score = percentage of the path executed. Success: score >= 70, no
interpenetration and the head inside.
"""

from __future__ import annotations

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.tasks.base import Task

# "Head inside A" (the orientation is right): the tip in A's cavity and at least half of the
# head; a knife's blade may be longer than a mug is deep and stick out over the rim.
TIP_INSIDE_FRACTION = 0.9  # of the tip's surface samples
HEAD_INSIDE_FRACTION = 0.5  # of the head's surface samples
HEAD_ABOVE_RIM = 0.01  # head samples this far above the rim (a blade's heel) still count
HEAD_BELOW_FLOOR = 0.003  # a tip resting on the floor may dip into it by the tolerance

SWEEP_STEP = 0.002  # m of F's centroid per collision check along a placement
SWEEP_ANGLE = np.radians(1.0)


class SafePlace(Task):
    name = "safe_place"
    description = "place the tool F head-down into the holder A"
    skill = "safe_place.cpm"
    function_categories = ("knife", "can_opener", "scissors", "screwdriver", "fork", "spoon", "marker", "pen", "flashlight")
    anchor_categories = ("mug", "cup")

    def draw_params(self, rng: np.random.Generator) -> dict[str, float]:
        return {
            "lean": float(np.radians(rng.uniform(0, 40))),
            "lean_direction": float(rng.uniform(0, 2 * np.pi)),
            "yaw": float(rng.uniform(0, 2 * np.pi)),
            "tip_gap": float(rng.uniform(0.003, 0.03)),
            "start_height": float(rng.uniform(0.01, 0.08)),
            "offset": float(rng.uniform(0, 1.0)),
            "offset_direction": float(rng.uniform(0, 2 * np.pi)),
        }

    def expert_poses(self, scene, keyposes: int = 2, **params: float) -> np.ndarray:
        from cpmlang.sim.reference_poses import good_place_poses

        return good_place_poses(scene, keyposes=keyposes, **params)

    def summary(self, details: dict) -> str:
        if details.get("interpenetration"):
            return super().summary(details)
        inside = "head inside A" if details["head_inside"] else "head NOT inside A"
        return f"({100 * details['executed']:.0f}% executed, {inside})"

    def score(self, simulator, poses):
        from cpmlang.geometry.poses import transform_points
        from cpmlang.sim.bullet import session
        from cpmlang.sim.trials import RADIAL_SLACK, SUCCESS_SCORE, TrialResult

        poses = simulator.check_poses(poses)
        cavity = simulator.anchor.cavity
        if cavity is None:
            raise CpmError("safe_place needs an anchor object with a cavity (a container)")
        head = simulator.function.parts.get("head")
        if head is None or len(head) == 0:
            raise CpmError("safe_place needs the function object's 'head' part")
        with session() as sim:
            anchor, function = simulator.bodies(sim, function_mass=0.0)
            sim.set_pose(function, simulator.body_pose(poses[0]))
            if sim.interpenetrate(anchor, function):
                return TrialResult(0.0, False, {"interpenetration": True, "executed": 0.0, "head_inside": False})
            contact = simulator.first_contact(sim, anchor, function, poses, SWEEP_STEP, SWEEP_ANGLE)
        executed = 1.0 if contact is None else contact
        final = simulator.waypoints(poses, np.array([executed]))[0]

        def inside(points: np.ndarray) -> float:
            return float(
                cavity.contains(
                    transform_points(final, points),
                    radial_margin=RADIAL_SLACK,
                    above_rim=HEAD_ABOVE_RIM,
                    below_floor=HEAD_BELOW_FLOOR,
                ).mean()
            )

        head_fraction = inside(head)
        tip = simulator.function.parts.get("tip")
        tip_fraction = inside(tip) if tip is not None and len(tip) else head_fraction
        head_inside = tip_fraction >= TIP_INSIDE_FRACTION and head_fraction >= HEAD_INSIDE_FRACTION
        score = 100.0 * executed if head_inside else 0.0
        details = {
            "interpenetration": False,
            "executed": float(executed),
            "head_inside": head_inside,
            "head_inside_fraction": head_fraction,
            "tip_inside_fraction": tip_fraction,
        }
        return TrialResult(score, head_inside and score >= SUCCESS_SCORE, details)


TASK = SafePlace()
