"""Diagnostic: does the composed sampler's reference constraint change what it samples?

The composed sampler's state is the pose in the part frames and normalisation of one
*reference* constraint, the skill's first with a non-zero weight (cpmlang/compose/sampler.py).
In exact arithmetic the composed distribution does not depend on that choice: the pull-back
maps every primitive's score into the same coordinates. The reverse diffusion does: its noise is
isotropic in the reference's normalised coordinates, and the other primitives see that noise
through the map between part frames, scaled by their own spreads and coupled with the rotation
through the offsets between part centroids. This script samples safe placing on validation
cases with each of the skill's constraints as the reference (the same seeds, the same sampler,
no ranking) and scores every sample in the simulator.

Run from the repository root on the dataset of world v1 (the shipped primitives' world):
    python studies/sampler_reference.py --data DATA --cases 50
It writes results/sampler-reference.{json,md}.
"""

import argparse

import numpy as np
import torch

from cpmlang.bench.intervals import bootstrap_interval, verdict
from cpmlang.bench.report import write_result
from cpmlang.bench.sampler import cases
from cpmlang.compose.pipeline import build_terms, load_primitives
from cpmlang.compose.sampler import ComposedSampler
from cpmlang.lang import select_constraints
from cpmlang.models.sampling import DEFAULT_SAMPLER, get_sampler
from cpmlang.tasks import load_task_skill, score_trajectories

SAMPLER = get_sampler(DEFAULT_SAMPLER)
SAMPLES = 5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--data", default="data")
    parser.add_argument("--cases", type=int, default=50)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    graph = load_task_skill("safe_place")
    primitives = load_primitives(["contain", "touch", "place"])
    drawn = cases(args.data, "safe_place", "val", 144)[: args.cases]
    scores: dict[str, list[float]] = {}
    skill_reference = set()
    for index, (_, scene) in enumerate(drawn):
        used, _ = select_constraints(graph, scene.function.part_names, scene.anchor.part_names)
        terms = build_terms(used, scene, primitives, index)
        skill_reference.add(terms[0].relation)
        for reference in [term.relation for term in terms]:
            ordered = sorted(terms, key=lambda term: term.relation != reference)
            poses = ComposedSampler(ordered).sample(SAMPLES, seed=index, sampler=SAMPLER)
            trials = score_trajectories(scene, "safe_place", poses)
            scores.setdefault(reference, []).append(float(np.mean([t.score for t in trials])))
    if len(skill_reference) != 1:
        raise SystemExit(f"the skill's reference differs between cases: {sorted(skill_reference)}")
    first = sorted(skill_reference)
    rows = {}
    for reference, values in scores.items():
        values = np.asarray(values)
        base = np.asarray(scores[first[0]])
        rows[reference] = {
            "mean": float(values.mean()),
            "ci": bootstrap_interval(values),
            "diff": float((values - base).mean()),
            "diff_ci": bootstrap_interval(values - base),
        }
    lines = [
        "# Composed sampler: which constraint is the reference (safe_place, validation)",
        "",
        f"Protocol: the shipped primitives; the first {len(drawn)} of the instance split's safe_place validation cases "
        f"(drawn as `cpmlang bench sampler` draws them); sampler `{SAMPLER.name}` (the default); K = {SAMPLES} samples per case, seed = case index, no ranking; each sample "
        "simulated and scored. The same constraints and seeds in every row; only the reference changes. "
        "[a, b] = 95% bootstrap interval over cases; the difference is paired against the skill's own reference "
        f"(`{first[0]}`, its first constraint).",
        "",
        "| reference | mean score [95% CI] | vs the skill's reference |",
        "|---|---|---|",
    ]
    for reference, row in rows.items():
        low, high = row["ci"]
        dlow, dhigh = row["diff_ci"]
        diff = "-" if reference == first[0] else f"{row['diff']:+.1f} [{dlow:+.1f}, {dhigh:+.1f}] {verdict((dlow, dhigh))}"
        lines.append(f"| {reference} | {row['mean']:.1f} [{low:.1f}, {high:.1f}] | {diff} |")
    data = {"sampler": SAMPLER.to_dict(), "cases": len(drawn), "samples": SAMPLES, "rows": rows, "per_case": scores}
    write_result(
        "sampler-reference",
        data,
        "\n".join(lines),
        args.out,
        command=f"python studies/sampler_reference.py --data DATA --cases {args.cases}",
    )


if __name__ == "__main__":
    main()
