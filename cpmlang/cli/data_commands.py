"""``cpmlang data``: generate demonstrations, their statistics, pictures and training examples."""

from __future__ import annotations

import json

from cpmlang.cli.arguments import non_negative_int, positive_int, seed_int
from cpmlang.tasks import task_names


def register(subparsers) -> None:
    data = subparsers.add_parser("data", help="demonstration datasets and per-primitive training examples")
    verbs = data.add_subparsers(dest="data_command", metavar="VERB", required=True)

    generate = verbs.add_parser("generate", help="simulate expert candidates, keep the successes, write shards")
    generate.add_argument("--task", required=True, choices=task_names())
    generate.add_argument("--num", type=positive_int, required=True, help="candidates to simulate (rounded up to whole shards)")
    generate.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="worker processes (default: 2); with --backend ray, shards in flight at once (default: as many as the cluster runs)",
    )
    generate.add_argument("--out", default="data", help="dataset folder (default: data)")
    generate.add_argument("--seed", type=seed_int, default=0, help="base seed of the candidates")
    generate.add_argument("--shard-size", type=positive_int, default=None)
    generate.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help="local: a process pool on this machine (default); ray: one Ray task per shard, on the cluster at "
        "--ray-address, $RAY_ADDRESS or a new local one (same shards; --out must be on a file system every node shares; "
        "pip install 'cpmlang[ray]')",
    )
    generate.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="with --backend ray: the Ray cluster to join (default: $RAY_ADDRESS, else a new local instance)",
    )
    generate.add_argument(
        "--keyposes",
        type=int,
        choices=[2, 3],
        default=2,
        help="key poses per demonstration: 2 (start, end; default) or 3 (with the expert's middle waypoint); "
        "a dataset folder holds one kind, and its examples train the primitives' models of that many",
    )
    generate.add_argument("--no-examples", action="store_true", help="do not rebuild splits and training examples")
    generate.set_defaults(func=_generate)

    clouds = verbs.add_parser("clouds", help="render part-labelled object clouds for the part segmenter (DIR/clouds)")
    clouds.add_argument(
        "--num",
        type=positive_int,
        default=6000,
        help="scenes to render, two clouds each (default 6000, as the shipped segmenter)",
    )
    clouds.add_argument("--workers", type=positive_int, default=None, help="worker processes (default: 2)")
    clouds.add_argument("--out", default="data", help="dataset folder (default: data)")
    clouds.add_argument("--seed", type=seed_int, default=0, help="base seed of the scenes")
    clouds.add_argument(
        "--function-categories",
        nargs="+",
        default=(),
        metavar="CATEGORY",
        help="draw F from these categories instead of the tasks' (e.g. the segmenter-only spatula ladle); "
        "`cpmlang train segmenter --extra-clouds` adds such a set to the training clouds",
    )
    clouds.set_defaults(func=_clouds)

    stats = verbs.add_parser("stats", help="candidates simulated and kept per category")
    stats.add_argument("dir")
    stats.add_argument("--json", action="store_true")
    stats.set_defaults(func=_stats)

    show = verbs.add_parser("show", help="picture a demonstration: point clouds at start and end")
    show.add_argument("dir")
    show.add_argument("--index", type=non_negative_int, default=0)
    show.add_argument("--task", default=None)
    show.add_argument("-o", "--out", required=True)
    show.set_defaults(func=_show)

    examples = verbs.add_parser("examples", help="build (or list, or picture) the per-primitive training examples and splits")
    examples.add_argument("dir", nargs="?", default="data")
    examples.add_argument("--skills", default=None, help="folder of .cpm skills (default: the shipped skills/)")
    examples.add_argument("--relation", default=None, help="list this relation's examples instead of building")
    examples.add_argument("--index", type=non_negative_int, default=None, help="with --relation: picture this example")
    examples.add_argument("-o", "--out", default=None, help="picture file for --index")
    examples.set_defaults(func=_examples)


def _rebuild_examples(data_dir, skills=None) -> None:
    from cpmlang.data.examples import build_examples, skill_graphs
    from cpmlang.data.generate import load_demonstrations
    from cpmlang.data.splits import write_splits
    from cpmlang.paths import skills_dir

    demos = load_demonstrations(data_dir)
    write_splits(demos, data_dir)
    counts = build_examples(demos, skill_graphs(skills or skills_dir()), data_dir)
    print(
        f"{len(demos)} demonstrations; training examples per relation: "
        + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
    )


def _clouds(args) -> int:
    from collections import Counter

    from cpmlang.data.clouds import generate_clouds, load_clouds
    from cpmlang.data.generate import default_workers

    summary = generate_clouds(
        args.num,
        args.out,
        workers=args.workers or default_workers(),
        base_seed=args.seed,
        function_categories=tuple(args.function_categories),
    )
    clouds = load_clouds(args.out)
    per_category = Counter(clouds.categories.tolist())
    print(
        f"{len(clouds)} clouds from {summary['scenes']} scenes ({summary['new_shards']} new shards) in {args.out}/clouds; "
        + ", ".join(f"{k} {v}" for k, v in sorted(per_category.items()))
    )
    return 0


def _generate(args) -> int:
    from cpmlang.data.generate import DEFAULT_SHARD_SIZE, dataset_statistics, default_workers, generate_dataset

    summary = generate_dataset(
        args.task,
        args.num,
        args.out,
        workers=args.workers or (default_workers() if args.backend == "local" else None),
        shard_size=args.shard_size or DEFAULT_SHARD_SIZE,
        base_seed=args.seed,
        backend=args.backend,
        ray_address=args.ray_address,
        keyposes=args.keyposes,
    )
    stats = dataset_statistics(args.out)[args.task]
    print(
        f"{args.task}: {stats['kept']} kept of {stats['simulated']} simulated ({summary['new_shards']} new shards, {summary['seconds']:.0f} s)"
    )
    if not args.no_examples:
        _rebuild_examples(args.out)
    return 0


def _stats(args) -> int:
    from cpmlang.data.generate import dataset_statistics

    stats = dataset_statistics(args.dir)
    if args.json:
        print(json.dumps(stats, indent=2))
        return 0
    for task, entry in stats.items():
        rate = entry["kept_per_worker_minute"]
        print(
            f"{task}: {entry['kept']} kept / {entry['simulated']} simulated"
            + (f", {rate:.1f} kept per worker-minute" if rate else "")
        )
        print(f"  {'category':<14}{'simulated':>10}{'kept':>8}{'rate':>8}")
        for category, row in sorted(entry["categories"].items()):
            print(f"  {category:<14}{row['simulated']:>10}{row['kept']:>8}{row['success_rate']:>8.0%}")
    return 0


def _show(args) -> int:
    from cpmlang.data.generate import load_demonstrations
    from cpmlang.errors import CpmError
    from cpmlang.sim.pictures import draw_trajectory

    demos = load_demonstrations(args.dir, args.task)
    if not 0 <= args.index < len(demos):
        raise CpmError(f"--index {args.index}: the dataset has {len(demos)} demonstrations (0 .. {len(demos) - 1})")
    demo = demos[args.index]
    draw_trajectory(demo.to_scene(), demo.poses, args.out)
    print(f"{demo.demo_id}: {demo.function_category} -> {demo.anchor_category}, score {demo.score:.0f}; wrote {args.out}")
    return 0


def _examples(args) -> int:
    if args.relation is None:
        _rebuild_examples(args.dir, args.skills)
        return 0
    from pathlib import Path

    import numpy as np

    from cpmlang.errors import CpmError

    path = Path(args.dir) / "examples" / f"{args.relation}.npz"
    if not path.exists():
        raise CpmError(f"{path}: no training examples for '{args.relation}'; run `cpmlang data examples {args.dir}`")
    data = np.load(path)
    if args.index is None:
        print(f"{len(data['demo_ids'])} examples of {args.relation}")
        for i, (demo, skill, fp, ap, fc, ac) in enumerate(
            zip(
                data["demo_ids"],
                data["skill"],
                data["function_part"],
                data["anchor_part"],
                data["function_category"],
                data["anchor_category"],
            )
        ):
            print(f"{i:6d}  {demo}  {skill}: {args.relation}({fp}({fc}), {ap}({ac}))")
        return 0
    if not 0 <= args.index < len(data["demo_ids"]):
        raise CpmError(f"--index {args.index}: {len(data['demo_ids'])} examples of {args.relation}")
    from cpmlang.data.pictures import draw_example

    out = args.out or f"{args.relation}-{args.index}.png"
    draw_example(
        data["anchor_points"][args.index],
        data["function_points"][args.index],
        data["poses"][args.index],
        out,
        title=f"{args.relation}: {data['demo_ids'][args.index]}",
    )
    print(f"wrote {out}")
    return 0
