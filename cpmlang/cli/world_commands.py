"""``cpmlang objects``, ``cpmlang scene make|show`` and ``cpmlang eval``: the simulated world."""

from __future__ import annotations

import json
import sys

from cpmlang.cli.arguments import positive_int, seed_int
from cpmlang.tasks import task_names


def register(subparsers) -> None:
    objects = subparsers.add_parser("objects", help="object categories: kind, parts, and the tasks that use them")
    objects.add_argument("--json", action="store_true", help="print JSON instead of a table")
    objects.add_argument(
        "--sizes",
        type=positive_int,
        default=None,
        metavar="N",
        help="also measure each category's size range over instances 0..N-1 (containers: width and height, "
        "opening radius; tools: length), in cm",
    )
    objects.set_defaults(func=_objects)

    tasks = subparsers.add_parser("tasks", help="the tasks: their skill files and the categories that play F and A")
    tasks.add_argument("--json", action="store_true", help="print JSON instead of a table")
    tasks.set_defaults(func=_tasks)

    scene = subparsers.add_parser("scene", help="make or show a scene file (docs/formats.md, Scene file)")
    verbs = scene.add_subparsers(dest="scene_command", metavar="VERB", required=True)
    make = verbs.add_parser("make", help="render a procedural scene: partial point clouds with part masks, and meshes")
    make.add_argument("--function", required=True, metavar="CATEGORY", help="the moved object F, e.g. mug")
    make.add_argument("--anchor", required=True, metavar="CATEGORY", help="the static object A, e.g. bowl")
    make.add_argument("--seed", type=seed_int, default=0)
    make.add_argument("--noise", type=float, default=0.0, metavar="S", help="depth noise standard deviation (m)")
    make.add_argument("--dropout", type=float, default=0.0, metavar="P", help="fraction of points removed at random")
    make.add_argument("--cameras", type=positive_int, default=3, help="number of depth cameras (default 3)")
    make.add_argument(
        "--obstacle",
        default=None,
        metavar="CATEGORY",
        help="a third object standing beside A, role B (scene.extras; for skills such as pour_past), e.g. wine_glass",
    )
    make.add_argument("-o", "--out", required=True, help="scene file to write (.npz)")
    make.add_argument(
        "--raw",
        default=None,
        metavar="TABLE.ply",
        help="also write the raw cloud a depth camera would give: the objects on a sampled table plane, "
        "no part labels (.ply or .npz), for `cpmlang run --cloud`",
    )
    make.set_defaults(func=_scene_make)
    show = verbs.add_parser("show", help="draw a scene's points coloured by part (PNG)")
    show.add_argument("scene", help="scene file (.npz)")
    show.add_argument("-o", "--out", required=True, help="picture to write (.png)")
    show.set_defaults(func=_scene_show)

    evaluate = subparsers.add_parser("eval", help="simulate a trajectory file's samples in PyBullet and print their task scores")
    evaluate.add_argument("--scene", required=True, help="scene file (.npz)")
    evaluate.add_argument("--traj", required=True, help="trajectory file (.json, docs/formats.md, Trajectory file)")
    evaluate.add_argument(
        "--task",
        choices=task_names(),
        default=None,
        help="default: the trajectory's skill if it is a task, else the one the scene's categories take part in",
    )
    evaluate.add_argument(
        "--max-travel",
        type=_metres,
        default=None,
        metavar="METRES",
        help="the farthest a key pose may move F's centroid (default: max(2 m, 5 x the scene's extent); "
        "docs/formats.md, Task scores)",
    )
    evaluate.add_argument("--json", action="store_true", help="print JSON")
    evaluate.set_defaults(func=_eval)


def _metres(text: str) -> float:
    """A positive, finite distance in metres (argparse type)."""
    import argparse
    import math

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number of metres, got {text!r}")
    return value


def _tasks(args) -> int:
    from cpmlang.tasks import all_tasks

    tasks = all_tasks()
    if args.json:
        data = {
            t.name: {
                "description": t.description,
                "skill": t.skill,
                "function_categories": list(t.function_categories),
                "anchor_categories": list(t.anchor_categories),
            }
            for t in tasks
        }
        print(json.dumps(data, indent=1))
        return 0
    for t in tasks:
        print(f"{t.name}: {t.description} (skills/{t.skill})")
        print(f"  F: {', '.join(t.function_categories)}")
        print(f"  A: {', '.join(t.anchor_categories)}")
    return 0


def _objects(args) -> int:
    from cpmlang.objects.catalog import CATEGORIES
    from cpmlang.tasks import roles

    played = {name: roles(name) for name in CATEGORIES}
    sizes = _size_ranges(args.sizes) if args.sizes else None
    if args.json:
        print(
            json.dumps(
                {
                    name: {
                        "kind": c.kind,
                        "parts": list(c.parts),
                        "function_in": list(played[name][0]),
                        "anchor_in": list(played[name][1]),
                        **({"sizes_cm": sizes[name]} if sizes else {}),
                    }
                    for name, c in CATEGORIES.items()
                },
                indent=1,
            )
        )
        return 0
    rows = [("category", "kind", "parts", "function object in", "anchor in")]
    rows += [
        (c.name, c.kind, ", ".join(c.parts), ", ".join(played[c.name][0]) or "-", ", ".join(played[c.name][1]) or "-")
        for c in CATEGORIES.values()
    ]
    if sizes:
        rows[0] += (f"sizes over {args.sizes} instances (cm)",)
        for k, name in enumerate(CATEGORIES, start=1):
            rows[k] += (", ".join(f"{key} {low:g}-{high:g}" for key, (low, high) in sizes[name].items()),)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for k, row in enumerate(rows):
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
        if k == 0:
            print("  ".join("-" * w for w in widths))
    return 0


def _size_ranges(count: int) -> dict[str, dict[str, tuple[float, float]]]:
    """Per category, the (min, max) in cm over instances 0..count-1 of its generator's sizes:
    containers' width (outer diameter), height (to the rim) and opening (inner rim radius);
    tools' length."""
    from cpmlang.objects import generate
    from cpmlang.objects.catalog import CATEGORIES

    ranges = {}
    for name, info in CATEGORIES.items():
        keys = ("width", "height", "opening") if info.kind == "container" else ("length",)
        values: dict[str, list[float]] = {key: [] for key in keys}
        for seed in range(count):
            i = generate(name, seed).info
            measured = (
                {"width": 2 * i["max_radius"], "height": i["rim_height"], "opening": i["inner_radius_top"]}
                if info.kind == "container"
                else {"length": i["length"]}
            )
            for key in keys:
                values[key].append(100 * measured[key])
        ranges[name] = {key: (round(min(v), 1), round(max(v), 1)) for key, v in values.items()}
    return ranges


def _scene_make(args) -> int:
    from cpmlang.scene import save_scene
    from cpmlang.sim import make_scene

    scene = make_scene(
        args.function,
        args.anchor,
        args.seed,
        num_cameras=args.cameras,
        noise=args.noise,
        dropout=args.dropout,
        obstacle=args.obstacle,
    )
    save_scene(scene, args.out)
    for role in ("function", "anchor", *scene.extras):
        o = scene.role(role)
        counts = ", ".join(f"{name} {int(o.part_masks[:, j].sum())}" for j, name in enumerate(o.part_names))
        print(f"{role:<8} {o.category:<12} {len(o.points):5d} points ({counts})")
    print(f"wrote {args.out}")
    if args.raw:
        from cpmlang.perception.raw_scene import save_cloud, table_cloud

        cloud = table_cloud(scene, seed=args.seed)
        save_cloud(cloud, args.raw)
        print(f"wrote {args.raw} ({len(cloud)} points: the table and the objects, unlabelled)")
    return 0


def _scene_show(args) -> int:
    from cpmlang.scene import load_scene
    from cpmlang.sim import draw_scene

    draw_scene(load_scene(args.scene, require_parts=False), args.out)
    print(f"wrote {args.out}")
    return 0


def _eval(args) -> int:
    from cpmlang.errors import CpmError
    from cpmlang.scene import load_scene
    from cpmlang.trajectory import load_trajectory

    scene = load_scene(args.scene, require_parts=False)  # both files checked before the simulator loads
    trajectory = load_trajectory(args.traj)
    from cpmlang.sim import TaskSimulator
    from cpmlang.tasks import get_task, task_of
    from cpmlang.tasks.scoring import obstacle_summary, score_on

    task = get_task(args.task or task_of(trajectory.skill, scene))
    simulator = TaskSimulator(scene, max_travel=args.max_travel)
    for sample in trajectory.samples:  # every sample's poses before the first simulation
        try:
            simulator.check_poses(sample.poses)
        except CpmError as error:
            raise CpmError(f"{args.traj}: samples[{sample.rank}]: {error.render()}") from None
    rows = []
    for sample in trajectory.samples:
        result = score_on(simulator, task, sample.poses)
        rows.append({"rank": sample.rank, "score": round(result.score, 2), "success": result.success, "details": result.details})
        if not args.json:
            summary = task.summary(result.details) + obstacle_summary(result.details)
            print(f"rank {sample.rank}: score {result.score:5.1f}  {'success' if result.success else 'failure'}  {summary}")
            sys.stdout.flush()
    mean = sum(r["score"] for r in rows) / len(rows)
    rate = sum(r["success"] for r in rows) / len(rows)
    if args.json:
        print(
            json.dumps(
                {
                    "scene": args.scene,
                    "trajectory": args.traj,
                    "task": task.name,
                    "samples": rows,
                    "mean_score": round(mean, 2),
                    "success_rate": rate,
                },
                indent=1,
            )
        )
    else:
        print(f"{task.name}: mean score {mean:.1f}, success {100 * rate:.0f}% over {len(rows)} samples")
    return 0
