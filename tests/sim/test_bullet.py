"""PyBullet hygiene: quiet connections, compound bodies, exact gaps and penetrations."""

from __future__ import annotations

import os

import numpy as np
import pytest

from cpmlang.sim.bullet import Compound, quiet, session


def _box(half: float, centre) -> np.ndarray:
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    return corners * half + np.asarray(centre, float)


def test_fd_1_is_silenced_and_restored(capfd):
    with quiet():
        os.write(1, b"from C\n")
    print("from Python")
    out = capfd.readouterr().out
    assert "from C" not in out and "from Python" in out


def test_session_prints_nothing_and_disconnects_on_error(capfd):
    from cpmlang.sim.bullet import pybullet

    with pytest.raises(RuntimeError):
        with session() as sim:
            client = sim.client
            raise RuntimeError("boom")
    assert not pybullet().isConnected(physicsClientId=client)
    captured = capfd.readouterr()
    assert captured.out == "" and "pybullet" not in captured.err


@pytest.mark.parametrize("gap", [0.01, 0.002, 0.0005, -0.002, -0.01])
def test_compound_gaps_are_exact_with_margin_0(gap):
    # 20 pieces: more than the 16 children createCollisionShapeArray would keep.
    pieces = [_box(0.05, [0, 0.2 * k, 0]) for k in range(20)]
    with session() as sim:
        a = sim.convex_body(Compound(pieces))
        b = sim.convex_body(Compound([p + [0.1 + gap, 0, 0] for p in pieces[-2:]]), mass=1.0)
        distance = min(c[8] for c in sim.getClosestPoints(a, b, 0.05))
        if gap > 0:
            assert distance == pytest.approx(gap, abs=1e-6)
            assert not sim.interpenetrate(a, b)
        else:
            assert distance < 0 and sim.penetration(a, b) > 0
        assert sim.interpenetrate(a, b) == (gap < -0.001 * np.sqrt(3))


def test_base_pose_is_the_local_frame():
    pose = np.eye(4)
    pose[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    pose[:3, 3] = [0.3, -0.2, 0.5]
    with session() as sim:
        body = sim.convex_body(Compound([_box(0.02, [0.1, 0, 0])]), mass=1.0, pose=pose)
        np.testing.assert_allclose(sim.get_pose(body), pose, atol=1e-7)
