"""Where two pads pinch F along a closing line (:func:`cpmlang.robot.grasps._pinch`)."""

from __future__ import annotations

import numpy as np

from cpmlang.robot.grasps import _pinch


def _band(start: float, end: float, facing: float, step: float = 0.0005):
    t = np.arange(start, end + 1e-9, step)
    return t, np.full(len(t), facing)


def _line(*bands):
    t = np.concatenate([b[0] for b in bands])
    facing = np.concatenate([b[1] for b in bands])
    return t, np.ones(len(t), bool), facing


def test_a_solid_handle_is_pinched_across_its_material():
    # A round handle 30 mm across: the line enters at 0 (outward normal against it) and leaves
    # at 30 mm; between the two faces lies material, no surface.
    t, near, facing = _line(_band(0.0, 0.002, -1.0), _band(0.028, 0.030, 1.0))
    low, high = _pinch(t, near, facing)
    assert low == 0.0 and abs(high - 0.03) < 1e-9
    # Without the normals, every wide gap is air (the rule before the normals were used).
    assert _pinch(t, near)[1] < 0.003


def test_a_wall_is_pinched_alone_not_across_the_cavity():
    # A mug's wall 4 mm thick, then 60 mm of cavity, then the far wall.
    t, near, facing = _line(
        _band(0.0, 0.001, -1.0), _band(0.003, 0.004, 1.0), _band(0.064, 0.065, -1.0), _band(0.067, 0.068, 1.0)
    )
    low, high = _pinch(t, near, facing)
    assert low == 0.0 and abs(high - 0.004) < 1e-9


def test_what_lies_behind_the_first_contact_is_across_air():
    # The first pad touches at 0 (the line enters F there), so behind it is air: another
    # surface 2 cm behind is not pinched, whatever way it faces.
    for behind in (-1.0, 1.0):
        t, near, facing = _line(_band(-0.022, -0.02, behind), _band(0.0, 0.002, -1.0), _band(0.008, 0.01, 1.0))
        low, high = _pinch(t, near, facing)
        assert low == 0.0 and abs(high - 0.01) < 1e-9


def test_a_thin_tool_lying_flat_gets_its_pinches_from_above(monkeypatch):
    # A bar 16 cm x 16 mm x 4 mm on the table: its sides are a fifth of its area, and only
    # pinches across its width (closing level, approaching from above) keep a finger out of
    # the table. The steep top-up (STEEP_SHARE) draws more of its first contacts there.
    from types import SimpleNamespace

    import trimesh

    import cpmlang.robot.grasps as grasps

    box = trimesh.creation.box(extents=(0.16, 0.016, 0.004))
    box.apply_translation((0.0, 0.0, 0.002))
    along = np.linspace(-0.08, 0.08, 200)
    line = np.column_stack([along, np.zeros_like(along), np.full_like(along, 0.002)])
    bar = SimpleNamespace(
        vertices=box.vertices, faces=box.faces, parts={"head": line[along > 0.06], "body": line[along <= 0.04]}, category="bar"
    )

    def pinches_from_above() -> int:
        candidates = grasps.grasp_candidates(bar, 0)
        assert all(g.part == "body" for g in candidates)  # never within a centimetre of the head
        above = [
            g
            for g in candidates
            if g.pose[2, 2] < -0.8 and abs(g.pose[2, 1]) < 0.1 and grasps.Gripper.lowest(g.pose, g.opening) >= -1e-3
        ]
        assert all(abs(g.width - 0.016) < 1e-3 for g in above)  # across the width, not the thickness
        return len({tuple(np.round(g.contacts[0], 3)) for g in above})

    topped_up = pinches_from_above()
    monkeypatch.setattr(grasps, "STEEP_SHARE", 0.0)
    by_area = pinches_from_above()
    assert by_area > 0 and topped_up > 1.5 * by_area
