"""``cpmlang bench``: benchmarks whose results are committed under ``results/``.

Length (~310 lines, over the project's ~300): the arguments of every `cpmlang bench` verb (ten);
each verb's parser is a few lines, and the verbs call into cpmlang.bench.
"""

from __future__ import annotations

from cpmlang.bench.robot import DEFAULT_CACHE as ROBOT_CACHE
from cpmlang.cli.arguments import non_negative_int, positive_int
from cpmlang.models.sampling import SAMPLERS
from cpmlang.tasks import task_names


def register(subparsers) -> None:
    bench = subparsers.add_parser("bench", help="benchmarks: world timings, sampler speed and score")
    verbs = bench.add_subparsers(dest="bench_command", metavar="BENCHMARK", required=True)

    world = verbs.add_parser("world", help="ms per object, per render; s per pour trial; ms per place trial")
    world.add_argument("--out", default=None, help="results folder (default results/)")
    world.add_argument(
        "--sensitivity",
        action="store_true",
        help="instead: the expert's trajectories with the end pose moved 1-4 cm or turned 10-40 degrees (results/world-sensitivity.md)",
    )
    world.add_argument("--seeds", type=positive_int, default=2, help="with --sensitivity: scene seeds per pair (default 2)")
    world.add_argument("--cache", default=None, help="with --sensitivity: per-case results, so a killed run resumes")
    world.set_defaults(func=_world)

    robot = verbs.add_parser("robot", help="CPM's sampled trajectories executed by a simulated Franka Panda (results/robot.md)")
    robot.add_argument("--pour-cases", type=non_negative_int, default=10)
    robot.add_argument("--safe-place-cases", type=non_negative_int, default=10)
    robot.add_argument("--samples", type=positive_int, default=5)
    robot.add_argument("--cache", default=ROBOT_CACHE, help="per-case results, so a killed run resumes")
    robot.add_argument(
        "--hold",
        choices=("friction", "constraint"),
        default="friction",
        help="how the fingers hold F (constraint: welded once grasped; writes results/robot-constraint.md)",
    )
    robot.add_argument("--out", default=None, help="results folder (default results/)")
    robot.set_defaults(func=_robot)

    obstacles = verbs.add_parser(
        "obstacles", help="plain skills against their clear-constrained versions beside a third object (results/obstacles.md)"
    )
    obstacles.add_argument("--tasks", nargs="+", choices=("pour", "safe_place"), default=["pour", "safe_place"])
    obstacles.add_argument("--cases", type=positive_int, default=30, help="test scenes per task")
    obstacles.add_argument(
        "--validation-cases", type=positive_int, default=20, help="scenes per task the guidance scale is chosen on"
    )
    obstacles.add_argument("--samples", type=positive_int, default=5)
    obstacles.add_argument("--cache", default="runs/obstacles", help="per-scene results of this commit, so a killed run resumes")
    obstacles.add_argument("--out", default=None, help="results folder (default results/)")
    obstacles.set_defaults(func=_obstacles)

    keyposes = verbs.add_parser(
        "keyposes", help="pour with a three-pose tilt against a two-pose one, trained alike (results/keyposes.md)"
    )
    keyposes.add_argument("--data", required=True, help="a pour dataset of three key poses (data generate --keyposes 3)")
    keyposes.add_argument("--models", default="runs/keyposes", help="where the two tilt models are trained (resumed)")
    keyposes.add_argument("--cases", type=positive_int, default=30, help="test scenes")
    keyposes.add_argument("--samples", type=positive_int, default=5)
    keyposes.add_argument("--cache", default="runs/keyposes/rows", help="per-scene results of this commit")
    keyposes.add_argument("--out", default=None, help="results folder (default results/)")
    keyposes.set_defaults(func=_keyposes)

    sampler = verbs.add_parser(
        "sampler", help="sampler variants (naive, DDPM-200, few-step, correctors, direct sum): score and time"
    )
    sampler.add_argument("--data", default="data")
    sampler.add_argument("--part", choices=["val", "test"], default="test", help="val: choose the default; test: report it")
    sampler.add_argument("--safe-place-cases", type=positive_int, default=30)
    sampler.add_argument("--pour-cases", type=positive_int, default=20)
    sampler.add_argument("--samples", type=positive_int, default=5)
    sampler.add_argument("--variants", nargs="*", default=None, help="labels of the variants to run (default: all)")
    sampler.add_argument("--time-scenes", type=non_negative_int, default=0, help="scenes per task for the timing pass (0: none)")
    sampler.add_argument("--default", default=None, help="the sampler reported as the default (test part: the shipped default)")
    sampler.add_argument(
        "--categories", nargs="*", default=[], help="held-out categories: their test cases, with primitives trained without them"
    )
    sampler.add_argument(
        "--category-primitives", default="runs/sampler-primitives", help="holds category-<name>/<relation>/ primitive folders"
    )
    sampler.add_argument("--time-only", action="store_true", help="run (or read) the timing pass only")
    sampler.add_argument("--cached-only", action="store_true", help="report the finished results only, run nothing new")
    sampler.add_argument("--tasks", nargs="+", choices=task_names(), default=["safe_place", "pour"])
    sampler.add_argument("--cache", default="runs/sampler", help="finished (part, task, variant) results; a rerun resumes")
    sampler.add_argument("--out", default=None)
    sampler.set_defaults(func=_sampler)

    perception = verbs.add_parser(
        "perception", help="CPM with true vs predicted part masks, with and without depth noise and dropout"
    )
    perception.add_argument("--data", default="data")
    perception.add_argument(
        "--setting",
        default="instance",
        choices=["instance", "category"],
        help="instance: novel instances, shipped segmenter (default); category: novel categories, each with the segmenter that held it out",
    )
    perception.add_argument(
        "--primitives",
        default="shipped",
        choices=["shipped", "tables"],
        help="with --setting category: the shipped primitives (default) or the novel-category CPMs of a `bench tables` run",
    )
    perception.add_argument(
        "--segmenters",
        default=None,
        help="the held-out-group segmenters of `bench segmenter` (default weights/segmenter-held-out)",
    )
    perception.add_argument(
        "--scale", default="cpu", help="the `bench tables` scale whose cached models --setting category uses (default cpu)"
    )
    perception.add_argument("--cache", default=None, help="that run's cache folder (default runs/bench/<scale>)")
    perception.add_argument(
        "--pour-cases", type=positive_int, default=None, help="default: 10 (per category with --setting category)"
    )
    perception.add_argument("--place-cases", type=positive_int, default=None, help="default: 20 (instance) or 10 per category")
    perception.add_argument(
        "--tasks",
        nargs="+",
        choices=["pour", "safe_place"],
        default=None,
        help="only these tasks (default both); the result is then named perception[-category]-<task>",
    )
    perception.add_argument(
        "--handle-rule",
        choices=["wall", "union", "network"],
        default="wall",
        help="the predicted masks' handle: from the container's wall (default, as `run`), with the network's, or the network's "
        "alone; other than wall, the result is named ...-handle-<rule> (an ablation)",
    )
    perception.add_argument("--out", default=None)
    perception.set_defaults(func=_perception)

    segmenter = verbs.add_parser(
        "segmenter", help="the part segmenter: IoU and part centroids on novel instances and on held-out categories"
    )
    segmenter.add_argument("--data", default="data", help="dataset folder with clouds/ (`cpmlang data clouds`)")
    segmenter.add_argument(
        "--cache", default=None, help="the held-out-group segmenters, trained when missing (default weights/segmenter-held-out)"
    )
    segmenter.add_argument(
        "--max-steps", type=positive_int, default=2000, help="their training budget in optimiser steps (default 2000, as shipped)"
    )
    segmenter.add_argument(
        "--compare",
        nargs="+",
        default=None,
        metavar="DIR",
        help="instead: score these trained segmenters on --val clouds (results/segmenter-val.md)",
    )
    segmenter.add_argument("--val", default="data/val", help="with --compare: a validation render (default data/val)")
    segmenter.add_argument(
        "--extra-clouds",
        default=None,
        metavar="DIR",
        help="train the held-out segmenters with DIR/clouds' categories added (`train segmenter --extra-clouds`)",
    )
    segmenter.add_argument(
        "--force", action="store_true", help="allow retraining the shipped held-out segmenters (weights/segmenter-held-out)"
    )
    segmenter.add_argument("--out", default=None)
    segmenter.set_defaults(func=_segmenter)

    gates = verbs.add_parser(
        "gates",
        help="the world's gates: replay, the average pose and the expert on the novel-category pour splits (results/gates.md)",
    )
    gates.add_argument("--data", default="data")
    gates.add_argument("--cases", type=positive_int, default=40, help="test cases a split (default 40)")
    gates.add_argument("--samples", type=positive_int, default=5, help="replay's trajectories a case (default 5)")
    gates.add_argument("--workers", type=positive_int, default=1)
    gates.add_argument("--out", default=None, help="results folder (default results/)")
    gates.set_defaults(func=_gates)

    data = verbs.add_parser("data", help="demonstrations simulated and kept per category, kept per minute")
    data.add_argument("--data", default="data")
    data.add_argument("--out", default=None)
    data.set_defaults(func=_data)

    robustness = verbs.add_parser(
        "robustness",
        help="the probe suite: generated bad inputs, faults and kills, each run as a user would",
        description="Run every probe (bad skill, scene, trajectory, weights and cloud files, bad arguments, "
        "signals, concurrent writers) as its own cpmlang process under a 4 GiB memory cap and a time limit, "
        "and write results/robustness.json and .md: clear errors, tracebacks, hangs, crashes, data lost.",
    )
    robustness.add_argument("--only", default=None, metavar="REGEX", help="only the probes whose name matches, e.g. '^scene/'")
    robustness.add_argument("--workers", type=positive_int, default=2, help="probes at once (default 2)")
    robustness.add_argument("--out", default=None, help="results folder (default results/)")
    robustness.set_defaults(func=_robustness)

    primitives = verbs.add_parser(
        "primitives", help="sample each trained primitive alone on held-out examples; fill its card's quality"
    )
    primitives.add_argument("names", nargs="*", help="primitives (default: every trained one)")
    primitives.add_argument("--data", default="data")
    primitives.add_argument("--cases", type=positive_int, default=40)
    primitives.add_argument("--out", default=None)
    primitives.set_defaults(func=_primitives)

    weights = verbs.add_parser(
        "weights",
        help="composition weights chosen on validation demonstrations, evaluated once on the tables' test cases",
        description="For the CPMs a `bench tables` run trained (one per split), score each candidate weighting of the skill "
        "on the split's validation demonstrations, keep the best, and evaluate it on the test cases (results/bench/weights.md).",
    )
    weights.add_argument(
        "--scale",
        default="cpu",
        choices=["smoke", "cpu", "cpu-2x", "paper"],
        help="the `bench tables` run whose CPMs are used (default cpu)",
    )
    weights.add_argument("--data", default="data", help="that run's dataset (default data/)")
    weights.add_argument("--cache", default=None, help="that run's cache folder (default runs/bench/<scale>)")
    weights.add_argument("--out", default=None, help="results folder (default the scale's, results/bench for cpu)")
    weights.add_argument("--pour-cases", type=positive_int, default=12, help="validation cases for pour (default 12)")
    weights.add_argument("--place-cases", type=positive_int, default=30, help="validation cases for safe_place (default 30)")
    weights.add_argument("--workers", type=positive_int, default=1, help="parallel processes (default 1)")
    weights.set_defaults(func=_weights)

    tables = verbs.add_parser(
        "tables",
        help="the paper's tables 1-4 (and success rates): every baseline, ablation and primitive vs CPM",
        description="Train (or take from the cache) every method of the paper's tables, evaluate it on held-out "
        "test cases in simulation, and write results/bench/REPORT.md beside the paper's numbers. Finished "
        "trainings and evaluations are cached under a key of their inputs; a killed run resumes.",
    )
    tables.add_argument(
        "--scale",
        default="smoke",
        choices=["smoke", "cpu", "cpu-2x", "paper"],
        help="sizes of data, networks and protocol (default smoke)",
    )
    tables.add_argument(
        "--data", default=None, help="dataset folder (default: smoke simulates one into the cache; cpu and paper use data/)"
    )
    tables.add_argument(
        "--out", default=None, help="results folder (default results/bench for cpu, results/bench-<scale> otherwise)"
    )
    tables.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="EXPERIMENT",
        help="tables (table1 .. table4, table1_success, table2_success) or globs over experiment names such as 'pour/category:mug/*'",
    )
    tables.add_argument("--cache", default=None, help="cache folder (default runs/bench/<scale>)")
    tables.add_argument(
        "--archive",
        default=None,
        help="the committed copy of finished results, restored first and added to as experiments finish, "
        "so a run spans sessions (default OUT/archive)",
    )
    tables.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="parallel processes (default 1); with --backend ray, jobs at once (default: as many as the cluster runs)",
    )
    tables.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        help="torch threads per process (default 1); with --backend ray, the CPUs each job reserves",
    )
    tables.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help="local: run the trainings and evaluations here (default); ray: as Ray tasks on the cluster at --ray-address, "
        "$RAY_ADDRESS or a new local one (same cache; the data and cache folders must be on a file system every node "
        "shares; pip install 'cpmlang[ray]')",
    )
    tables.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="with --backend ray: the Ray cluster to join (default: $RAY_ADDRESS, else a new local instance)",
    )
    tables.add_argument(
        "--sampler",
        choices=list(SAMPLERS),
        default=None,
        help="evaluate the diffusion methods with this sampler instead of the scale's (the trainings are reused)",
    )
    tables.add_argument(
        "--sampler-steps", type=positive_int, default=None, help="denoising steps of --sampler (default: the sampler's own)"
    )
    tables.add_argument(
        "--also-sampler",
        choices=list(SAMPLERS),
        default=None,
        help="evaluate the --also-only experiments a second time with this sampler, in the same run: each model is trained "
        "once for both; that sampler's report goes to --also-out and beside this one (issue 16's DDPM-200 column)",
    )
    tables.add_argument("--also-sampler-steps", type=positive_int, default=None, help="denoising steps of --also-sampler")
    tables.add_argument(
        "--also-only",
        nargs="+",
        default=None,
        metavar="PATTERN",
        help="the experiments --also-sampler evaluates (default: all selected)",
    )
    tables.add_argument(
        "--also-out", default=None, metavar="DIR", help="the --also-sampler report's folder (default OUT-<sampler>)"
    )
    tables.add_argument(
        "--beside",
        default=None,
        metavar="DIR",
        help="the report folder of this scale's run with another --sampler: its table 2 goes into this report beside this "
        "one's, paired on the same cases (issue 16's DDPM-200 column)",
    )
    tables.add_argument(
        "--no-gates",
        action="store_true",
        help="run the tables without the world's gates (cpmlang bench gates) first, saying so in the log",
    )
    tables.add_argument("--dry-run", action="store_true", help="list the experiments to train and evaluate, and what is cached")
    tables.add_argument("--scales", action="store_true", help="print the scales' sizes and costs and exit")
    tables.set_defaults(func=_tables)


def _robustness(args) -> int:
    from cpmlang.bench.robustness import run_benchmark

    json_path, md_path = run_benchmark(args.out, args.workers, args.only)
    print(f"wrote {json_path} and {md_path}")
    return 0


def _world(args) -> int:
    if args.sensitivity:
        from cpmlang.bench.sensitivity import run_sensitivity

        run_sensitivity(args.out, args.seeds, args.cache)
        return 0
    from cpmlang.bench.world import run_world_benchmark

    run_world_benchmark(args.out or "results")
    return 0


def _robot(args) -> int:
    from cpmlang.bench.robot import run_robot_benchmark

    cases = {task: count for task, count in (("pour", args.pour_cases), ("safe_place", args.safe_place_cases)) if count}
    run_robot_benchmark(cases, args.samples, args.out, args.cache, log=lambda line: print(line, flush=True), hold=args.hold)
    return 0


def _obstacles(args) -> int:
    from cpmlang.bench.obstacles import run_obstacle_benchmark

    run_obstacle_benchmark(
        tuple(args.tasks),
        args.cases,
        args.validation_cases,
        args.samples,
        args.out,
        args.cache,
        log=lambda line: print(line, flush=True),
    )
    return 0


def _keyposes(args) -> int:
    from cpmlang.bench.keyposes import run_keyposes_benchmark

    run_keyposes_benchmark(
        args.data, args.models, args.cases, args.samples, args.out, args.cache, log=lambda line: print(line, flush=True)
    )
    return 0


def _sampler(args) -> int:
    from cpmlang.bench.commands import sampler_command

    return sampler_command(
        args.data,
        args.part,
        {"safe_place": args.safe_place_cases, "pour": args.pour_cases},
        args.samples,
        args.variants,
        args.time_scenes,
        args.cache,
        args.out,
        args.default,
        tuple(args.tasks),
        tuple(args.categories),
        args.category_primitives,
        time_only=args.time_only,
        cached_only=args.cached_only,
    )


def _weights(args) -> int:
    from cpmlang.bench.commands import weights_command

    return weights_command(
        args.scale,
        args.data,
        cache_dir=args.cache,
        out_dir=args.out,
        validation_cases={"pour": args.pour_cases, "safe_place": args.place_cases},
        workers=args.workers,
    )


def _tables(args) -> int:
    from cpmlang.bench.commands import tables_command

    return tables_command(
        args.scale,
        scales=args.scales,
        data_dir=args.data,
        out_dir=args.out,
        only=args.only,
        cache_dir=args.cache,
        workers=args.workers,
        threads=args.threads,
        dry_run=args.dry_run,
        sampler=args.sampler,
        sampler_steps=args.sampler_steps,
        backend=args.backend,
        ray_address=args.ray_address,
        gates=not args.no_gates,
        archive_dir=args.archive,
        beside=args.beside,
        also_sampler=args.also_sampler,
        also_sampler_steps=args.also_sampler_steps,
        also_only=args.also_only,
        also_out=args.also_out,
    )


def _primitives(args) -> int:
    from cpmlang.bench.commands import primitives_command

    return primitives_command(args.data, args.names, args.cases, args.out)


def _segmenter(args) -> int:
    from cpmlang.bench.commands import segmenter_command

    return segmenter_command(
        args.data, args.cache, args.max_steps, args.out, args.compare, args.val, args.extra_clouds, args.force
    )


def _gates(args) -> int:
    from cpmlang.bench.gates import run_gates

    data = run_gates(args.data, args.out, cases=args.cases, samples=args.samples, workers=args.workers)
    for split, row in data["splits"].items():
        if row["cases"]:
            print(
                f"{split}: replay {row['replay']:.1f}, average pose {row['average_pose']:.1f}, expert {row['expert']:.1f} "
                f"({row['cases']} cases, {row['narrow']['cases']} of them narrow openings)"
            )
    print("all gates hold" if data["passed"] else "gates failed: " + "; ".join(data["failures"]))
    return 0 if data["passed"] else 1


def _data(args) -> int:
    from cpmlang.bench.commands import data_command

    return data_command(args.data, args.out)


def _perception(args) -> int:
    from cpmlang.bench.commands import perception_command

    return perception_command(
        args.data,
        setting=args.setting,
        primitives=args.primitives,
        scale=args.scale,
        pour_cases=args.pour_cases,
        place_cases=args.place_cases,
        out_dir=args.out,
        cache_dir=args.cache,
        segmenter_cache=args.segmenters,
        tasks=tuple(args.tasks) if args.tasks else None,
        handle_rule=None if args.handle_rule == "network" else args.handle_rule,
    )
