"""Diagnostic behind READING.md: do the methods fail where F must rotate by nearly pi?

CPM diffuses each key pose in so(3) x R^3 tangent coordinates (paper, section 3.2). The log map
is cut at a rotation of pi: two rotations just either side of pi have tangent vectors ~2 pi
apart. F's observed yaw on the table and the demonstrated yaw are both random, so many
demonstrated end poses rotate F by more than 150 degrees. This script buckets the `cpu` run's
cached test evaluations (no sampling, no simulation: the per-case scores in
`runs/bench/cpu/evaluations`) by the rotation angle of the test demonstration's end pose, and
prints each method's mean task score per bucket, on novel instances and novel categories.

Run from the repository root after `cpmlang bench tables --scale cpu`:
    python studies/diagnose_rotation.py > results/bench/diagnose_rotation.txt
"""

import json
from collections import defaultdict

import numpy as np

from cpmlang.baselines.data import split_demonstrations
from cpmlang.bench.cache import Cache
from cpmlang.bench.experiments import Experiment
from cpmlang.bench.scales import SCALES, default_cache

BUCKETS = [(0, 120), (120, 150), (150, 181)]
METHODS = ["cpm", "cpm_6d", "transformer_bc", "part_aware_pc_ddpm", "pc_ddpm", "taxpose", "replay"]
scale = SCALES["cpu"]
cache = Cache(default_cache("cpu"), scale, "data")


def angle(pose: np.ndarray) -> float:
    cosine = np.clip((np.trace(pose[:3, :3]) - 1) / 2, -1.0, 1.0)
    return float(np.degrees(np.arccos(cosine)))


for task, categories in scale.categories.items():
    for setting, splits in (("novel instances", ["instance"]), ("novel categories", [f"category:{c}" for c in categories])):
        angles = {}
        for split in splits:
            for demo in split_demonstrations("data", task, split)["test"]:
                angles[demo.demo_id] = angle(demo.poses[1])
        rows = defaultdict(lambda: defaultdict(list))
        for method in METHODS:
            for split in splits:
                experiment = Experiment(task, split, method)
                for seed in scale.seeds:
                    record = cache.evaluated(experiment, seed) if cache.trained(experiment) else None
                    for case in (record or {}).get("records", []):
                        a = angles[case["demo_id"]]
                        bucket = next(i for i, (lo, hi) in enumerate(BUCKETS) if lo <= a < hi)
                        rows[method][bucket] += case["scores"]
        counts = [sum(lo <= a < hi for a in angles.values()) for lo, hi in BUCKETS]
        print(
            f"\n{task}, {setting}: test demonstrations per end-pose rotation bucket "
            + ", ".join(f"{lo}-{min(hi, 180)} deg: {n}" for (lo, hi), n in zip(BUCKETS, counts))
        )
        print(f"  {'method':<20}" + "".join(f"{f'{lo}-{min(hi, 180)} deg':>22}" for lo, hi in BUCKETS))
        for method in METHODS:
            if method not in rows:
                continue
            cells = [
                f"{np.mean(rows[method][b]):6.1f} ({len(rows[method][b]):3d} trials)" if rows[method][b] else f"{'n/a':>20}"
                for b in range(len(BUCKETS))
            ]
            print(f"  {method:<20}" + "".join(f"{c:>22}" for c in cells))

print("\nFraction of training rotations above 150 degrees, per relation (the primitives' examples, end pose):")
for relation in ("align", "tilt", "facing_up", "contain", "touch", "place"):
    with np.load(f"data/examples/{relation}.npz") as examples:
        poses = examples["poses"] if "poses" in examples.files else None
    if poses is None:
        continue
    end = [angle(p[1]) for p in poses]
    print(f"  {relation:<10} {np.mean(np.array(end) > 150):.2f} of {len(end)}")
print(json.dumps({"buckets_deg": BUCKETS}))
