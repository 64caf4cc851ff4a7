"""The issue-7 studies side by side: novel-category task scores of CPM and the baselines under
each thing tried (sampler, training budget, composition weights), from the harness's caches.

Reads only cached evaluations (nothing is trained, sampled or simulated here):

* `cpu`, DDIM-20: the committed tables (`cpmlang bench tables --scale cpu`);
* `cpu`, DDPM-200: the same trainings, evaluated with the paper's sampler
  (`cpmlang bench tables --scale cpu --sampler ddpm --only ...`);
* `cpu-2x`: CPM and the best baseline of each task trained for 1000 instead of 500 steps
  (`cpmlang bench tables --scale cpu-2x --only ...`), with DDIM-20 and with DDPM-200
  (`... --sampler ddpm`);
* weights: CPM with the composition weights chosen on validation demonstrations
  (`cpmlang bench weights --scale cpu`).

Transformer-BC, TAX-Pose and replay are deterministic (no diffusion sampler), so their DDPM
cells are their DDIM cells, marked "=". Each cell: mean over the held-out categories, then
mean ± std of that average over the 3 seeds.

Run from the repository root:
    python studies/bench_studies.py > results/bench/studies.md
"""

import json
from pathlib import Path

import numpy as np

from cpmlang.bench.cache import Cache
from cpmlang.bench.experiments import BASELINES, Experiment
from cpmlang.bench.report import provenance
from cpmlang.bench.scales import SCALES
from cpmlang.bench.weights import WeightedCache

DETERMINISTIC = {"transformer_bc", "taxpose", "replay"}
LABELS = {
    "replay": "Replay",
    "transformer_bc": "Transformer-BC",
    "taxpose": "TAX-Pose",
    "pc_ddpm": "PC-DDPM",
    "part_aware_pc_ddpm": "Part-Aware PC-DDPM",
    "cpm": "CPM",
}
cpu = SCALES["cpu"]
configs = {
    "cpu, DDIM-20 (the tables)": (Cache("runs/bench/cpu", cpu, "data"), None),
    "cpu, DDPM-200": (Cache("runs/bench/cpu", cpu.with_changes(sampler="ddpm", sampler_steps=None), "data"), "ddpm"),
    "cpu-2x (1000 steps), DDIM-20": (Cache("runs/bench/cpu-2x", SCALES["cpu-2x"], "data"), None),
    "cpu-2x (1000 steps), DDPM-200": (
        Cache("runs/bench/cpu-2x", SCALES["cpu-2x"].with_changes(sampler="ddpm", sampler_steps=None), "data"),
        "ddpm",
    ),
}
weights_file = Path("results/bench/weights.json")
chosen = (
    {(r["task"], r["split"]): r["chosen"] for r in json.loads(weights_file.read_text())["rows"]} if weights_file.is_file() else {}
)


def cell(cache, task, splits, method, metric="score"):
    per_split = []
    for split in splits:
        experiment = Experiment(task, split, method)
        if cache.trained(experiment) is None:
            return None
        seeds = [cache.evaluated(experiment, s) for s in cache.scale.seeds]
        if any(s is None or s.get(metric) is None for s in seeds):
            return None
        per_split.append([s[metric] for s in seeds])
    averages = np.mean(per_split, axis=0)  # per seed, over the splits
    return float(averages.mean()), float(averages.std(ddof=1))


def fmt(value, mark=""):
    return "n/a" if value is None else f"{mark}{value[0]:.1f} ± {value[1]:.1f}"


print("# Issue 7 studies: what was tried, novel categories (and novel instances)\n")
print(__doc__.split("Run from")[0].strip().replace("\n\n", "\n\n"))
for setting in ("category", "instance"):
    for metric in ("score", "success_rate"):
        print(
            f"\n## {'Novel categories, averaged over held-out categories' if setting == 'category' else 'Novel instances'}: {'task score' if metric == 'score' else 'success rate (%)'}\n"
        )
        print("| configuration | task | " + " | ".join(LABELS[m] for m in BASELINES) + " |")
        print("|---|---|" + "---:|" * len(BASELINES))
        for task, categories in cpu.categories.items():
            splits = [f"category:{c}" for c in categories] if setting == "category" else ["instance"]
            for name, (cache, sampler) in configs.items():
                cells = []
                for method in BASELINES:
                    if sampler and method in DETERMINISTIC:
                        ddim = Cache(cache.root, cache.scale.with_changes(sampler="ddim", sampler_steps=20), "data")
                        cells.append(fmt(cell(ddim, task, splits, method, metric), "= "))
                    else:
                        cells.append(fmt(cell(cache, task, splits, method, metric)))
                print(f"| {name} | {task} | " + " | ".join(cells) + " |")
            if chosen and metric == "score":
                per_split = []
                for split in splits:
                    weights = chosen.get((task, split))
                    c = WeightedCache("runs/bench/cpu", cpu, "data", weights=weights or None)
                    seeds = [c.evaluated(Experiment(task, split, "cpm"), s) for s in cpu.seeds]
                    per_split.append([s["score"] for s in seeds] if all(seeds) else None)
                value = (
                    None
                    if any(p is None for p in per_split)
                    else (float(np.mean(per_split, axis=0).mean()), float(np.mean(per_split, axis=0).std(ddof=1)))
                )
                label = "; ".join(
                    f"{s.split(':')[-1]}: {', '.join(f'{r} {w:g}' for r, w in chosen[(task, s)].items()) or 'skill'}"
                    for s in splits
                    if (task, s) in chosen
                )
                print(
                    f"| cpu, DDIM-20, weights chosen on validation ({label}) | {task} | "
                    + " | ".join(["·"] * (len(BASELINES) - 1))
                    + f" | {fmt(value)} |"
                )

print("\n## Per held-out category, task score (CPM and the best baseline of each task)\n")
print("| configuration | task | category | CPM | best baseline |")
print("|---|---|---|---:|---:|")
best = {"pour": "transformer_bc", "safe_place": "part_aware_pc_ddpm"}
for task, categories in cpu.categories.items():
    for category in categories:
        for name, (cache, sampler) in configs.items():
            baseline_cache = (
                Cache(cache.root, cache.scale.with_changes(sampler="ddim", sampler_steps=20), "data")
                if sampler and best[task] in DETERMINISTIC
                else cache
            )
            ours = cell(cache, task, [f"category:{category}"], "cpm")
            theirs = cell(baseline_cache, task, [f"category:{category}"], best[task])
            print(f"| {name} | {task} | {category} | {fmt(ours)} | {LABELS[best[task]]} {fmt(theirs)} |")

meta = provenance("python studies/bench_studies.py > results/bench/studies.md")
print(f"\nProduced by `{meta['command']}` at commit `{meta['commit']}` on {meta['machine']}, {meta['date']}.")
