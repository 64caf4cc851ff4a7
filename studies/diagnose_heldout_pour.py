"""Why CPM trails on held-out mug and pan pours in the v2 `cpu` run (issue 16's "why").

Protocol (fixed before the run; nothing here is chosen or fed back into the tables):

* models: the v2 `cpu` run's `pour/category:<c>/cpm` primitives, from the benchmark's cache
  (`cpmlang.bench.cache.Cache`, never retrained), for each held-out category named;
* scenes: fresh scenes of the current world (`make_scene`) with the held-out category as F
  and, where it is also an anchor category, as A; the other role's categories taken in turn;
  seeds `SEED_BASE` + i, which no dataset and no benchmark draws (the tables' test cases are
  the split's test demonstrations, untouched here);
* variants: the pour skill as benchmarked, and the same primitives without `facing_up`
  (weight 0): of pour's function categories only mug and pan have a handle, so with one held
  out, `facing_up` was trained on the other alone;
* sampling: the `cpu` scale's sampler, `--samples` per scene, seed = the scene's index, the
  same for both variants; scored by `score_trajectories` as the tables score;
* measures: the mean task score per variant, and the paired difference (without - with) per
  scene with its 95% bootstrap interval over scenes.

Usage: ``python studies/diagnose_heldout_pour.py --categories mug pan --scenes 20 --samples 5``
(~10 minutes on one core); writes ``results/bench-v2/diagnose-heldout-pour.{json,md}``.
"""

from __future__ import annotations

import argparse

import numpy as np

SEED_BASE = 960_000


def _scenes(category: str, count: int):
    from cpmlang.sim import make_scene
    from cpmlang.tasks import get_task

    task = get_task("pour")
    pairs = [(category, anchor) for anchor in task.anchor_categories]
    if category in task.anchor_categories:
        pairs += [(function, category) for function in task.function_categories if function != category]
    for index in range(count):
        function, anchor = pairs[index % len(pairs)]
        yield index, function, anchor, make_scene(function, anchor, SEED_BASE + index)


def run(categories: list[str], scenes: int, samples: int, data_dir: str, cache_root: str) -> dict:
    import torch

    from cpmlang.baselines import build_method
    from cpmlang.bench.cache import Cache
    from cpmlang.bench.experiments import Experiment
    from cpmlang.bench.intervals import bootstrap_interval, verdict
    from cpmlang.bench.scales import get_scale
    from cpmlang.compose.pipeline import run_skill
    from cpmlang.tasks import load_task_skill, score_trajectories

    torch.set_num_threads(1)
    scale = get_scale("cpu")
    cache = Cache(cache_root, scale, data_dir)
    graph = load_task_skill("pour")
    variants = {"pour skill": graph, "without facing_up": graph.reweighted({"facing_up": 0.0})}
    out = {}
    for category in categories:
        experiment = Experiment("pour", f"category:{category}", "cpm")
        folder = cache.model_folder(experiment) / "artifacts"
        cpm = build_method("cpm").load(folder)
        rows = []
        for index, function, anchor, scene in _scenes(category, scenes):
            row = {"scene": index, "function": function, "anchor": anchor}
            for name, skill in variants.items():
                poses = run_skill(
                    skill, scene, samples, seed=index, sampler=scale.sampler, steps=scale.sampler_steps,
                    primitives=cpm.primitives, rank=False,
                ).poses  # fmt: skip
                row[name] = float(np.mean([r.score for r in score_trajectories(scene, "pour", poses)]))
            rows.append(row)
            print(category, index, function, anchor, {k: round(row[k], 1) for k in variants}, flush=True)
        difference = np.array([r["without facing_up"] - r["pour skill"] for r in rows])
        interval = bootstrap_interval(difference)
        out[category] = {
            "models": str(folder),
            "rows": rows,
            "means": {name: float(np.mean([r[name] for r in rows])) for name in variants},
            "difference": float(difference.mean()),
            "interval": list(interval),
            "verdict": verdict(interval),
        }
    return out


def _markdown(data: dict) -> str:
    lines = [
        "# Held-out pour categories: CPM with and without `facing_up` (fresh scenes, not test cases)",
        "",
        "Protocol (fixed before the run; `studies/diagnose_heldout_pour.py`):",
        "",
        *data["protocol"],
        "",
        "| held-out | scenes | pour skill | without facing_up | without - with |",
        "|---|---:|---:|---:|---|",
    ]
    for category, result in data["categories"].items():
        low, high = result["interval"]
        lines.append(
            f"| {category} | {len(result['rows'])} | {result['means']['pour skill']:.1f} | {result['means']['without facing_up']:.1f} "
            f"| {result['difference']:+.1f} [{low:+.1f}, {high:+.1f}] ({result['verdict']}) |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    from cpmlang.bench.report import protocol_bullets, write_result

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--categories", nargs="+", default=["mug", "pan"])
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--samples", type=int, default=5)
    parser.add_argument("--data", default="data")
    parser.add_argument("--cache", default="runs/bench/cpu")
    parser.add_argument("--out", default="results/bench-v2")
    args = parser.parse_args()
    categories = run(args.categories, args.scenes, args.samples, args.data, args.cache)
    command = (
        f"python studies/diagnose_heldout_pour.py --categories {' '.join(args.categories)} "
        f"--scenes {args.scenes} --samples {args.samples}"
    )
    data = {
        "protocol": protocol_bullets(
            __doc__, "Protocol (fixed before the run; nothing here is chosen or fed back into the tables):", "Usage:"
        ),
        "categories": categories,
    }
    write_result("diagnose-heldout-pour", data, _markdown(data), args.out, command=command)


if __name__ == "__main__":
    main()
