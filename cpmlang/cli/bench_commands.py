"""``cpmlang bench``: benchmarks whose results are committed under ``results/``."""

from __future__ import annotations


def register(subparsers) -> None:
    bench = subparsers.add_parser("bench", help="benchmarks: world timings, sampler speed and score")
    verbs = bench.add_subparsers(dest="bench_command", metavar="BENCHMARK", required=True)

    world = verbs.add_parser("world", help="ms per object, per render; s per pour trial; ms per place trial")
    world.add_argument("--out", default=None, help="results folder (default results/)")
    world.set_defaults(func=_world)

    sampler = verbs.add_parser("sampler", help="naive 200-step DDPM vs cached/batched vs DDIM on held-out pour scenes")
    sampler.add_argument("--data", default="data")
    sampler.add_argument("--scenes", type=int, default=20)
    sampler.add_argument("--samples", type=int, default=5)
    sampler.add_argument("--threads", type=int, default=1)
    sampler.add_argument("--out", default=None)
    sampler.set_defaults(func=_sampler)


def _world(args) -> int:
    from cpmlang.bench.world import run_world_benchmark

    run_world_benchmark(args.out or "results")
    return 0


def _sampler(args) -> int:
    from cpmlang.bench.sampler import run_sampler_benchmark

    data = run_sampler_benchmark(args.data, args.scenes, args.samples, args.threads, args.out)
    for row in data["rows"]:
        print(f"{row['method']:<58} {row['seconds_per_run']:7.2f} s  {row['speedup_vs_naive']:6.1f}x  score {row['task_score_all_samples']:5.1f}")
    return 0
