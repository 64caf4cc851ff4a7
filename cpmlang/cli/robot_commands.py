"""``cpmlang execute``: a trajectory file's samples executed by a simulated robot arm."""

from __future__ import annotations

import json
import sys

from cpmlang.cli.arguments import seed_int
from cpmlang.robot import ROBOTS
from cpmlang.tasks import task_names


def register(subparsers) -> None:
    execute = subparsers.add_parser(
        "execute", help="execute a trajectory file's samples with a simulated Franka Panda: grasp F, plan, move, score"
    )
    execute.add_argument("--scene", required=True, help="scene file (.npz)")
    execute.add_argument("--traj", required=True, help="trajectory file (.json, docs/formats.md, Trajectory file)")
    execute.add_argument(
        "--sample", type=int, default=None, metavar="K", help="execute only the sample of rank K (default: every sample)"
    )
    execute.add_argument("--robot", choices=ROBOTS, default="panda", help="the arm (default panda, from pybullet_data)")
    execute.add_argument("--task", choices=task_names(), default=None, help="default: as cpmlang eval chooses")
    execute.add_argument(
        "--base", default=None, metavar="X,Y", help="the arm's base on the table, facing the scene (default: chosen)"
    )
    execute.add_argument(
        "--hold",
        choices=("friction", "constraint"),
        default="friction",
        help="friction: the closed fingers hold F (default); constraint: F is welded to the hand once grasped (a fallback)",
    )
    execute.add_argument("--seed", type=seed_int, default=0, help="grasp sampling and motion planning seed")
    execute.add_argument(
        "--video",
        default=None,
        metavar="OUT.gif",
        help="video of the execution (.gif; .mp4 with imageio); rank K's is OUT-rankK.gif",
    )
    execute.add_argument("--json", action="store_true", help="print JSON")
    execute.set_defaults(func=_execute)


def _base_pose(text: str, scene):
    import numpy as np

    from cpmlang.errors import CpmError
    from cpmlang.robot.arm import base_pose_facing

    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise CpmError(f"--base: expected X,Y in metres, got {text!r}") from None
    centre = np.concatenate([scene.anchor.points, scene.function.points]).mean(axis=0)
    return base_pose_facing(np.array([x, y]), centre[:2])


def _execute(args) -> int:
    from pathlib import Path

    from cpmlang.errors import CpmError
    from cpmlang.scene import load_scene
    from cpmlang.trajectory import load_trajectory

    scene = load_scene(args.scene, require_parts=False)
    trajectory = load_trajectory(args.traj)
    samples = trajectory.samples
    if args.sample is not None:
        samples = [s for s in samples if s.rank == args.sample]
        if not samples:
            ranks = ", ".join(str(s.rank) for s in trajectory.samples)
            raise CpmError(f"{args.traj}: no sample of rank {args.sample} (ranks: {ranks})")
    from cpmlang.robot import execute_trajectory
    from cpmlang.tasks import get_task, task_of

    task = get_task(args.task or task_of(trajectory.skill, scene))
    base = _base_pose(args.base, scene) if args.base else None
    rows = []
    for sample in samples:
        video = args.video
        if video and len(samples) > 1:
            path = Path(video)
            video = str(path.with_name(f"{path.stem}-rank{sample.rank}{path.suffix}"))
        result = execute_trajectory(scene, sample.poses, task, base=base, seed=args.seed, hold=args.hold, video=video)
        rows.append({"rank": sample.rank, **result.to_dict()})
        if not args.json:
            print(f"rank {sample.rank}: {result.summary()}  ({sum(result.seconds.values()):.1f} s)")
            sys.stdout.flush()
    executed = [r for r in rows if r["outcome"] == "executed"]
    if args.json:
        print(json.dumps({"scene": args.scene, "trajectory": args.traj, "task": task.name, "samples": rows}, indent=1))
    else:
        share = f"{len(executed)}/{len(rows)} executable"
        mean = f", mean executed score {sum(r['score'] for r in executed) / len(executed):.1f}" if executed else ""
        print(f"{task.name} on the {args.robot}: {share}{mean}")
    return 0
