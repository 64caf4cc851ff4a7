"""Which inverse kinematics for the Panda (issue 17, item 3): PyBullet's against ikpy's.

Protocol (fixed before the run):

* targets: tool-frame poses the Panda can reach, from forward kinematics of joint angles drawn
  uniformly within the limits (seed 0), kept when the tool is above the table (z > 2 cm) and
  within 0.25-0.75 m of the base horizontally (a table-top workspace); ``TARGETS`` of them;
* cases per target: a *far* start (the arm's home pose); *far, 3 starts*: home and home with
  the waist turned by +-0.6 rad, tried in turn as ``cpmlang execute`` does for a first pose
  (:data:`cpmlang.robot.motion.HOME_SEEDS`); and a *near* start (the target's own joint angles
  plus uniform noise of 0.15 rad per joint), the case of consecutive waypoints;
* solvers: :meth:`cpmlang.robot.arm.Panda.solve` (PyBullet's damped least squares with
  null-space rest poses, refined from the pose it reaches) and ikpy's ``inverse_kinematics``
  (its scipy optimiser over the same URDF's chain, position and full orientation) from the
  same start;
* success: within the arm's tolerances (3 mm, 2 degrees) and the joint limits; time per solve
  in one process; for the near case also the largest joint change from the start (a solver
  that jumps branches breaks continuity).

Usage: ``pip install ikpy`` then ``python studies/ik_solvers.py``; writes
``results/robot-ik.{json,md}``.
"""

from __future__ import annotations

import time

import numpy as np

from cpmlang.bench.report import protocol_bullets, write_result
from cpmlang.robot.arm import HOME, Panda, ikpy_chain
from cpmlang.sim.bullet import session

TARGETS = 200


def _targets(arm: Panda, rng) -> list[tuple[np.ndarray, np.ndarray]]:
    targets = []
    while len(targets) < TARGETS:
        q = rng.uniform(arm.lower, arm.upper)
        arm.set_joints(q)
        pose = arm.tool_pose()
        reach = np.linalg.norm(pose[:2, 3])
        if pose[2, 3] > 0.02 and 0.25 <= reach <= 0.75 and arm.self_collision() is None:
            targets.append((q, pose))
    return targets


def main() -> None:
    rng = np.random.default_rng(0)
    from cpmlang.robot.motion import HOME_SEEDS

    rows = {"pybullet": {"far": [], "far, 3 starts": [], "near": []}, "ikpy": {"far": [], "far, 3 starts": [], "near": []}}
    chain, revolute = ikpy_chain()
    with session() as sim:
        arm = Panda(sim, np.eye(4))
        for q_true, target in _targets(arm, rng):
            near = np.clip(q_true + rng.uniform(-0.15, 0.15, 7), arm.lower, arm.upper)
            for case, starts in (("far", [HOME]), ("far, 3 starts", HOME_SEEDS), ("near", [near])):
                start = starts[0]
                clock = time.perf_counter()
                q = next((q for q in (arm.solve(target, s) for s in starts) if q is not None), None)
                seconds = time.perf_counter() - clock
                jump = float(np.max(np.abs(q - start))) if q is not None else None
                rows["pybullet"][case].append({"ok": q is not None, "s": seconds, "jump": jump})
                clock = time.perf_counter()
                for start in starts:
                    initial = np.zeros(len(chain.links))
                    initial[revolute] = start
                    solution = chain.inverse_kinematics(
                        target[:3, 3], target[:3, :3], orientation_mode="all", initial_position=initial
                    )
                    q = np.asarray(solution)[revolute]
                    arm.set_joints(q)
                    ok = arm.pose_error(target) is None and arm.within_limits(q)
                    if ok:
                        break
                seconds = time.perf_counter() - clock
                rows["ikpy"][case].append(
                    {"ok": bool(ok), "s": seconds, "jump": float(np.max(np.abs(q - start))) if ok else None}
                )
    summary = {
        solver: {
            case: {
                "success": float(np.mean([r["ok"] for r in results])),
                "ms_median": 1000 * float(np.median([r["s"] for r in results])),
                "largest_jump_rad_median": float(np.median([r["jump"] for r in results if r["jump"] is not None]))
                if any(r["ok"] for r in results)
                else None,
            }
            for case, results in cases.items()
        }
        for solver, cases in rows.items()
    }
    lines = [
        "# Inverse kinematics for the Panda: PyBullet against ikpy",
        "",
        "Protocol (fixed before the run; `studies/ik_solvers.py`):",
        "",
    ]
    lines += protocol_bullets(__doc__, "Protocol (fixed before the run):", "Usage:")
    lines += [
        "",
        "| solver | start | success | ms per solve (median) | largest joint change from the start (rad, median) |",
        "|---|---|---:|---:|---:|",
    ]
    for solver, cases in summary.items():
        for case, s in cases.items():
            jump = f"{s['largest_jump_rad_median']:.2f}" if s["largest_jump_rad_median"] is not None else "n/a"
            lines.append(f"| {solver} | {case} | {100 * s['success']:.0f}% | {s['ms_median']:.1f} | {jump} |")
    write_result("robot-ik", {"targets": TARGETS, "summary": summary}, "\n".join(lines), command="python studies/ik_solvers.py")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
