"""``cpmlang bench sampler``: which sampler `cpmlang run` should use, measured.

Protocol (fixed before the run; the report prints it at its top):

* Primitives: the shipped ones (``primitives/``), trained on the instance split's training set.
* Cases: the instance split of both tasks, drawn as the benchmark harness draws them
  (:func:`cpmlang.bench.experiments.draw_cases`, seed 0): **validation** demonstrations to
  choose the default (``--part val``), **test** demonstrations to report it (``--part test``).
  Never the other way round.
* Per case: K = 5 samples, sample seed ``100003 * 0 + case index`` as the harness, every sample
  simulated and scored (``cpmlang.sim``); "all K" is the mean over the five samples, "rank 0"
  the sample the ranking puts first.
* Intervals: 95% bootstrap over cases (2000 resamples); "vs ddpm-200" is the paired difference
  on the same cases, with its interval.
* Time: one thread, a separate timing pass (``--time-scenes`` scenes per task, every variant
  run on each scene in turn so that load on the machine falls on all variants alike);
  seconds of one ``run`` (sampling and ranking), median over scenes.

Each (part, task, variant) result is written to ``--cache`` as soon as it is done, so a killed
run resumes where it stopped.

Length (~530 lines, over the project's ~300): one experiment's whole protocol: the variants, the
cases, scoring, the intervals and the rule that picks the default, and its report (the timing
pass is :mod:`cpmlang.bench.sampler_timing`); a reader checks the protocol in one place.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import torch

from cpmlang.bench.intervals import bootstrap_interval, verdict
from cpmlang.bench.sampler_timing import TIME_BUDGET, time_variants, timing_key, timing_markdown, timing_rows
from cpmlang.errors import CpmError
from cpmlang.files import atomic_write_text
from cpmlang.models.sampling import SAMPLERS, SamplerSpec, get_sampler

TASKS = ("safe_place", "pour")  # the sampler study's protocol: safe placing first, where composition matters most


@dataclass(frozen=True)
class Variant:
    """One sampler configuration of the study."""

    label: str
    spec: SamplerSpec
    naive: bool = False
    composition: str = "pullback"
    ranking: str = "start"


def _named(name: str, update: str, steps: int | None, **options) -> Variant:
    return Variant(name, SamplerSpec(name, update, steps, **options))


def _corrected(steps: int, size: float, count: int = 1) -> SamplerSpec:
    return SamplerSpec(f"ddpm-{steps}+ula{count}x{size:g}", "ddpm", steps, corrector_steps=count, corrector_size=size)


# Everything tried, in two rounds on validation cases (round 2 chosen after round 1's numbers);
# the default is picked from these on validation only.
VARIANTS = [
    Variant("ddpm-200", get_sampler("ddpm")),
    Variant("ddim-20", get_sampler("ddim", 20)),
    Variant("ddim-40", get_sampler("ddim", 40)),
    Variant("ddim-40-eta0.5", SamplerSpec("ddim-40-eta0.5", "ddim", 40, eta=0.5)),
    Variant("ddpm-40", get_sampler("ddpm", 40)),
    Variant("ddpm-40-quadratic", SamplerSpec("ddpm-40-quadratic", "ddpm", 40, spacing=2.0)),
    Variant("dpmpp-2m-40", get_sampler("dpmpp-2m", 40)),
    Variant("dpmpp-2m-sde-40", get_sampler("dpmpp-2m-sde", 40)),
    Variant("ddpm-20+ula1x0.05", _corrected(20, 0.05)),
    # Round 2, after round 1's validation numbers: DDIM with eta > 0 at a budget of 30-35 steps.
    Variant("ddim-35-eta0.3", SamplerSpec("ddim-35-eta0.3", "ddim", 35, eta=0.3)),
    Variant("ddim-35-eta0.5", SamplerSpec("ddim-35-eta0.5", "ddim", 35, eta=0.5)),
    Variant("ddim-35-eta0.7", SamplerSpec("ddim-35-eta0.7", "ddim", 35, eta=0.7)),
    Variant("ddim-30-eta0.5", SamplerSpec("ddim-30-eta0.5", "ddim", 30, eta=0.5)),
    # Round 3: the largest step count under one fifth of DDPM-200's time (38 + ranking).
    Variant("ddim-38-eta0.3", SamplerSpec("ddim-38-eta0.3", "ddim", 38, eta=0.3)),
    Variant("ddim-38-eta0.5", SamplerSpec("ddim-38-eta0.5", "ddim", 38, eta=0.5)),
    # Round 4 (validation only; prompted by the test run, so it does not change the default this
    # round): draw twice the samples with fewer steps and keep the best ranked half.
    Variant("ddim-30-eta0.5-x2", SamplerSpec("ddim-30-eta0.5-x2", "ddim", 30, eta=0.5, oversample=2)),
    Variant("ddim-25-eta0.5-x2", SamplerSpec("ddim-25-eta0.5-x2", "ddim", 25, eta=0.5, oversample=2)),
    # Round 5 (session 6, validation): the step budget spent more at high noise (spacing below
    # 1), where the composition picks the mode; quadratic spacing (more at low noise) was worse.
    Variant("ddim-35-eta0.5-s0.5", SamplerSpec("ddim-35-eta0.5-s0.5", "ddim", 35, eta=0.5, spacing=0.5)),
    Variant("ddim-35-eta0.5-s0.7", SamplerSpec("ddim-35-eta0.5-s0.7", "ddim", 35, eta=0.5, spacing=0.7)),
    Variant("ddim-35-eta0.5-s0.85", SamplerSpec("ddim-35-eta0.5-s0.85", "ddim", 35, eta=0.5, spacing=0.85)),
    # Round 6 (session 10, validation): the composition divides by the standard-normal prior
    # that every primitive's normalised coordinates share (Bayes' rule for independent
    # constraints), so that at high noise the sum is one prior's noise, not C of them.
    Variant("ddpm-200 ratio", get_sampler("ddpm"), composition="ratio"),
    Variant("ddim-20 ratio", get_sampler("ddim", 20), composition="ratio"),
    Variant("ddim-35 ratio", get_sampler("ddim", 35), composition="ratio"),
    Variant("ddim-35-eta0.5 ratio", SamplerSpec("ddim-35-eta0.5", "ddim", 35, eta=0.5), composition="ratio"),
    Variant("ddim-40-eta0.5 ratio", SamplerSpec("ddim-40-eta0.5", "ddim", 40, eta=0.5), composition="ratio"),
    Variant("ddpm-40 ratio", get_sampler("ddpm", 40), composition="ratio"),
    # Round 7 (session 10, validation): the data prediction clamped to the data's range
    # (|x0| <= c in the reference's normalised coordinates; validation data reach 3.1).
    _named("ddim-35-eta0.5-clip4", "ddim", 35, eta=0.5, clip=4.0),
    _named("ddim-35-eta0.5-clip6", "ddim", 35, eta=0.5, clip=6.0),
    _named("ddim-35-clip4", "ddim", 35, clip=4.0),
    _named("ddim-20-eta0.5-clip4", "ddim", 20, eta=0.5, clip=4.0),
    _named("ddpm-40-clip4", "ddpm", 40, clip=4.0),
    _named("ddpm-200-clip4", "ddpm", None, clip=4.0),
    # Round 8 (session 10, all 144 validation cases): around the respaced DDPM with clip 4.
    _named("ddpm-35-clip4", "ddpm", 35, clip=4.0),
    _named("ddpm-40-clip3", "ddpm", 40, clip=3.0),
    _named("ddpm-40-clip5", "ddpm", 40, clip=5.0),
    _named("ddim-40-eta0.8-clip4", "ddim", 40, eta=0.8, clip=4.0),
    # Round 9 (session 10, 144 validation cases): 36 steps (a fifth of DDPM-200's time with
    # the ranking), tighter clips.
    _named("ddpm-36-clip3", "ddpm", 36, clip=3.0),
    _named("ddpm-36-clip2.5", "ddpm", 36, clip=2.5),
    _named("ddim-36-eta0.8-clip3", "ddim", 36, eta=0.8, clip=3.0),
    _named("ddpm-200-clip3", "ddpm", None, clip=3.0),
    _named("ddpm-36-clip3-s1.3", "ddpm", 36, clip=3.0, spacing=1.3),
    # Round 10 (session 10, 144 validation cases): the last steps the schedule's own (their
    # failures differ from DDPM-200's mostly in paths that touch A near the end pose), and
    # more noise than the posterior's (DDIM eta above 1).
    _named("ddpm-36-clip3-tail8", "ddpm", 36, clip=3.0, tail=8),
    _named("ddpm-36-clip3-tail16", "ddpm", 36, clip=3.0, tail=16),
    _named("ddim-36-eta0.8-clip3-tail12", "ddim", 36, eta=0.8, clip=3.0, tail=12),
    _named("ddim-36-eta1.3-clip3", "ddim", 36, eta=1.3, clip=3.0),
    # Round 11 (session 10, 144 validation cases): after ddpm-36-clip3-s1.3 (81.9, DDPM-200
    # 81.4): spacing past 1 once the data prediction is clipped, and fewer steps.
    _named("ddpm-36-clip3-s1.5", "ddpm", 36, clip=3.0, spacing=1.5),
    _named("ddpm-36-clip3-s2", "ddpm", 36, clip=3.0, spacing=2.0),
    _named("ddpm-30-clip3-s1.3", "ddpm", 30, clip=3.0, spacing=1.3),
    _named("ddpm-30-clip3-s1.5", "ddpm", 30, clip=3.0, spacing=1.5),
    _named("ddim-36-eta0.8-clip3-s1.3", "ddim", 36, eta=0.8, clip=3.0, spacing=1.3),
    _named("ddpm-36-clip4-s1.3", "ddpm", 36, clip=4.0, spacing=1.3),
    Variant("ddpm-36-clip3 ratio", SamplerSpec("ddpm-36-clip3", "ddpm", 36, clip=3.0), composition="ratio"),
    Variant("ddpm-40-clip4 ratio", SamplerSpec("ddpm-40-clip4", "ddpm", 40, clip=4.0), composition="ratio"),
]
# Reported beside them on the test cases: the naive loop (speed), the paper's direct sum
# (ablation), the default with the path-contact ranking.
EXTRA = [
    Variant("ddpm-200 naive", get_sampler("ddpm"), naive=True),
    Variant("ddpm-200 direct sum", get_sampler("ddpm"), composition="sum"),
]


# What the test report shows (DEFAULT: the shipped default sampler).
TEST_VARIANTS = (
    "ddpm-200",
    "ddpm-200 naive",
    "default (DEFAULT)",
    "ddim-35-eta0.5",
    "ddim-20",
    "ddpm-200-clip3",
    "default (DEFAULT) path ranking",
    "default (DEFAULT) direct sum",
    "ddpm-200 direct sum",
)


def all_variants(default: str | None = None) -> dict[str, Variant]:
    variants = {v.label: v for v in VARIANTS + EXTRA}
    if default:
        spec = get_sampler(default)
        variants[f"default ({default})"] = Variant(f"default ({default})", spec)
        variants[f"default ({default}) direct sum"] = Variant(f"default ({default}) direct sum", spec, composition="sum")
        variants[f"default ({default}) path ranking"] = Variant(f"default ({default}) path ranking", spec, ranking="path")
    return variants


@cache
def cases(data_dir: str, task: str, part: str, count: int, split: str = "instance") -> list:
    """The (demo, scene) cases of a split's ``part``, as the benchmark draws them (seed 0).

    Cached: every variant of a run is scored on the same cases (read, not modified)."""
    from cpmlang.baselines.data import split_demonstrations
    from cpmlang.bench.experiments import draw_cases
    from cpmlang.tasks import load_task_skill, skill_supported

    graph = load_task_skill(task)
    split = split.replace("category-", "category:", 1)
    demos = split_demonstrations(data_dir, task, split)[part]
    order_split = split if part == "test" else f"{split}/{part}"
    return draw_cases(demos, task, order_split, 0, count, lambda scene: skill_supported(graph, scene))


def _run(variant: Variant, graph, scene, samples: int, seed: int, primitives: dict):
    from cpmlang.compose.pipeline import run_skill

    return run_skill(
        graph,
        scene,
        samples,
        seed=seed,
        sampler=variant.spec,
        naive=variant.naive,
        primitives=primitives,
        composition=variant.composition,
        ranking=variant.ranking,
    )


def score_variant(
    variant: Variant, task: str, part: str, data_dir: str, count: int, samples: int, primitives: dict[str, dict]
) -> dict:
    """Scores of one variant on one task's cases: per case all K scores, in rank order.

    ``primitives`` maps each split (``instance``, ``category-fork``, ...) to the primitives
    evaluated on its cases; ``count`` cases are drawn from each split and pooled.
    """
    from cpmlang.tasks import load_task_skill

    graph = load_task_skill(task)
    records = []
    drawn = [(split, case) for split in primitives for case in cases(data_dir, task, part, count, split)]
    for index, (split, (demo, scene)) in enumerate(drawn):
        result = _run(variant, graph, scene, samples, index, primitives[split])
        scores, successes, diverged = _score_samples(scene, task, result.poses)
        records.append(
            {
                "split": split,
                "demo_id": demo.demo_id,
                "function_category": demo.function_category,
                "scores": scores,
                "successes": successes,
                "seconds": round(result.seconds, 4),
                **({"diverged": diverged} if diverged else {}),
            }
        )
    return {
        "variant": variant.label,
        "sampler": variant.spec.to_dict(),
        "naive": variant.naive,
        "composition": variant.composition,
        "ranking": variant.ranking,
        "task": task,
        "part": part,
        "cases": records,
    }


def _score_samples(scene, task: str, poses) -> tuple[list[float], list[bool], int]:
    """Scores and successes of K samples; a sample whose key pose lies beyond the scorer's
    travel limit (a sampler that diverged) scores 0 instead of stopping the study."""
    from cpmlang.tasks import score_trajectories

    try:
        trials = score_trajectories(scene, task, poses)
        return [float(t.score) for t in trials], [bool(t.success) for t in trials], 0
    except CpmError:
        scores, successes, diverged = [], [], 0
        for sample in poses:
            try:
                (trial,) = score_trajectories(scene, task, sample[None])
                scores.append(float(trial.score))
                successes.append(bool(trial.success))
            except CpmError:
                scores.append(0.0)
                successes.append(False)
                diverged += 1
        return scores, successes, diverged


def summarise(result: dict, reference: dict | None) -> dict:
    """Mean, interval and paired difference (vs ``reference``, same cases) of all-K and rank-0 scores."""
    scores = np.asarray([case["scores"] for case in result["cases"]])
    out = {"cases": len(scores)}
    for key, values in (("all", scores.mean(axis=1)), ("rank0", scores[:, 0])):
        out[key] = float(values.mean())
        out[f"{key}_ci"] = bootstrap_interval(values)
        if reference is not None:
            ref = np.asarray([case["scores"] for case in reference["cases"]])
            ref_values = ref.mean(axis=1) if key == "all" else ref[:, 0]
            diff = values - ref_values
            out[f"{key}_diff"] = float(diff.mean())
            out[f"{key}_diff_ci"] = bootstrap_interval(diff)
    out["success_all"] = float(np.mean([case["successes"] for case in result["cases"]]))
    if reference is not None:
        # e.g. the naive loop against the cached one: the same samples give the same scores
        out["max_score_change_vs_reference"] = float(np.abs(scores - np.asarray([c["scores"] for c in reference["cases"]])).max())
    return out


def choose_default(rows: dict[str, dict[str, dict]]) -> dict:
    """The rule that picks the default sampler, fixed before the timing pass: among the variants
    run on every task that draw only the samples asked for and whose time per run is at most
    TIME_BUDGET of DDPM-200's on every task, the one with the best mean all-K score over the
    tasks (validation cases only)."""
    tasks = list(rows)
    labels = [label for label in rows[tasks[0]] if all(label in rows[task] for task in tasks)]
    candidates = []
    for label in labels:
        if any(rows[task][label].get("time_vs_ddpm200", 1e9) > TIME_BUDGET for task in tasks):
            continue
        if rows[tasks[0]][label].get("oversample", 1) > 1:
            continue
        candidates.append((float(np.mean([rows[task][label]["all"] for task in tasks])), label))
    candidates.sort(reverse=True)
    rule = choose_default.__doc__.split(":", 1)[1].strip().replace("\n    ", " ").replace("TIME_BUDGET", f"{TIME_BUDGET:g}")
    return {
        "rule": rule,
        "budget": TIME_BUDGET,
        "ranking": [{"variant": label, "mean_all": score} for score, label in candidates],
        "chosen": candidates[0][1] if candidates else None,
    }


def _rechoose(timing: dict, known: dict[str, Variant], folder: Path) -> dict | None:
    """The default's rule applied again with a new timing pass to the validation scores already
    reported (``sampler-val.json`` in ``folder``), or None without that report: whether new
    times (e.g. after a faster pull-back) would change the choice."""
    path = folder / "sampler-val.json"
    if not path.is_file():
        return None
    report = json.loads(path.read_text())
    rows = {}
    for task, by_label in report["rows"].items():
        if task not in timing:
            return None
        reference = timing[task][timing_key(known["ddpm-200"])]["median"]
        rows[task] = {}
        for label, row in by_label.items():
            key = timing_key(known[label]) if label in known else None
            retimed = {k: v for k, v in row.items() if k not in ("seconds_per_run", "time_vs_ddpm200")}
            if key in timing[task]:
                retimed["time_vs_ddpm200"] = timing[task][key]["median"] / reference
            rows[task][label] = retimed
    choice = choose_default(rows)
    return {"validation_report": path.name, "was": report.get("choice", {}).get("chosen"), **choice}


def run_sampler_benchmark(
    data_dir: str = "data",
    part: str = "val",
    cases_per_task: dict[str, int] | None = None,
    samples: int = 5,
    variants: list[str] | None = None,
    time_scenes: int = 0,
    cache: str = "runs/sampler",
    out_dir=None,
    default: str | None = None,
    tasks: tuple[str, ...] = TASKS,
    categories: tuple[str, ...] = (),
    category_primitives: str | None = None,
    time_only: bool = False,
    cached_only: bool = False,
) -> dict:
    """Score (and optionally time) sampler variants; writes ``results/sampler[-val|-category].{json,md}``.

    With ``categories`` the cases are those categories' held-out test demonstrations, pooled,
    each evaluated with primitives trained without that category
    (``<category_primitives>/category-<name>/<relation>/``), never the shipped ones.
    """
    from cpmlang.bench.report import write_result
    from cpmlang.compose.pipeline import load_primitives
    from cpmlang.models.sampling import DEFAULT_SAMPLER
    from cpmlang.paths import results_dir

    torch.set_num_threads(1)
    counts = cases_per_task or {"safe_place": 30, "pour": 20}
    default = default or (DEFAULT_SAMPLER if part == "test" else None)
    known = all_variants(default)
    if not variants:
        variants = [v.label for v in VARIANTS] + ["ddpm-200 direct sum"] if part == "val" else list(TEST_VARIANTS)
        if part == "test":
            variants = [label.replace("DEFAULT", default) for label in variants]
    unknown = [label for label in variants if label not in known]
    if unknown:
        raise CpmError(f"unknown sampler variant {unknown[0]!r}; known: {', '.join(known)}")
    chosen = [known[label] for label in variants]
    reference_label = "ddpm-200"
    if reference_label not in [v.label for v in chosen]:
        chosen.insert(0, known[reference_label])
    relations = {"align", "tilt", "facing_up", "contain", "touch", "place"}
    if categories:
        from cpmlang.models.io import load_primitive

        root = Path(category_primitives or "runs/sampler-primitives")
        primitives = {}
        for category in categories:
            folder = root / f"category-{category}"
            primitives[f"category-{category}"] = {
                p.name: load_primitive(p) for p in sorted(folder.iterdir()) if (p / "config.json").is_file()
            }
        if part != "test":
            raise CpmError("category splits are for reporting: use --part test (choose on the instance split's validation cases)")
    else:
        primitives = {"instance": load_primitives(sorted(relations))}
    split_label = "category-" + "+".join(categories) if categories else "instance"
    folder = Path(cache) / split_label / part
    folder.mkdir(parents=True, exist_ok=True)
    timing = {}
    if time_scenes:
        # Timed on the instance split's validation scenes, every variant the study knows.
        timing_path = Path(cache) / f"timing__{'-'.join(tasks)}__{time_scenes}x{samples}.json"
        if timing_path.is_file():
            timing = json.loads(timing_path.read_text())
        else:
            shipped = primitives if "instance" in primitives else {"instance": load_primitives(sorted(relations))}
            timing = time_variants(
                list(all_variants(default or DEFAULT_SAMPLER).values()), data_dir, time_scenes, samples, shipped, tasks
            )
            atomic_write_text(timing_path, json.dumps(timing) + "\n")
        if time_only:
            naive = known.get("ddpm-200 naive")
            rows = timing_rows(timing, timing_key(known[reference_label]), timing_key(naive) if naive else None)
            rechosen = _rechoose(timing, known, Path(out_dir) if out_dir else results_dir())
            command = f"cpmlang bench sampler --data {data_dir} --tasks {' '.join(tasks)} --time-scenes {time_scenes} --time-only"
            write_result(
                "sampler-timing",
                {"scenes": time_scenes, "samples": samples, "rows": rows, "rechosen": rechosen, "timing": timing},
                timing_markdown(rows, timing, time_scenes, samples, rechosen),
                out_dir,
                command=command,
            )
            return {"timing": timing, "rows": rows}
    results: dict[str, dict[str, dict]] = {task: {} for task in tasks}
    for task in tasks:
        for variant in chosen:
            path = (
                folder
                / f"{task}__{variant.label.replace(' ', '_').replace('(', '').replace(')', '')}__{counts[task]}x{samples}.json"
            )
            if path.is_file():
                results[task][variant.label] = json.loads(path.read_text())
                continue
            if cached_only:  # a report of what was run (e.g. a variant run on one task only)
                continue
            start = time.perf_counter()
            result = score_variant(variant, task, part, data_dir, counts[task], samples, primitives)
            result["split"] = split_label
            result["wall_seconds"] = round(time.perf_counter() - start, 1)
            atomic_write_text(path, json.dumps(result) + "\n")
            results[task][variant.label] = result
            print(
                f"{part} {task} {variant.label}: {np.mean([c['scores'] for c in result['cases']]):.1f} ({result['wall_seconds']} s)",
                flush=True,
            )
    rows = {
        task: {
            label: summarise(r, results[task][reference_label] if label != reference_label else None) for label, r in by.items()
        }
        for task, by in results.items()
    }
    for task in tasks:
        for label, row in rows[task].items():
            row["evaluations"] = known[label].spec.evaluations(200)
            row["oversample"] = known[label].spec.oversample
            key = timing_key(known[label])
            if timing and key in timing.get(task, {}):
                row["seconds_per_run"] = timing[task][key]["median"]
                row["time_vs_ddpm200"] = row["seconds_per_run"] / timing[task][timing_key(known[reference_label])]["median"]
    choice = choose_default(rows) if part == "val" and timing else None
    data = {
        "part": part,
        "split": split_label,
        "choice": choice,
        "cases": {t: counts[t] for t in tasks},
        "samples": samples,
        "reference": reference_label,
        "rows": rows,
        "variants": {
            v.label: {"sampler": v.spec.to_dict(), "naive": v.naive, "composition": v.composition, "ranking": v.ranking}
            for v in chosen
        },
    }
    name = "sampler" if part == "test" else f"sampler-{part}"
    if categories:
        name = f"sampler-category-{'-'.join(tasks)}"
    command = (
        f"cpmlang bench sampler --data {data_dir} --part {part} --tasks {' '.join(tasks)} --time-scenes {time_scenes}"
        + "".join(f" --{task.replace('_', '-')}-cases {counts[task]}" for task in tasks)
        + (f" --categories {' '.join(categories)}" if categories else "")
        + (f" --default {default}" if default and part != "test" else "")
    )
    write_result(name, data, _markdown(data, timing), out_dir, command=command)
    return data


def _markdown(data: dict, timing: dict) -> str:
    part = "validation" if data["part"] == "val" else "test"
    if data["split"] == "instance":
        where = f"shipped primitives; instance split (novel instances), {part} demonstrations"
    else:
        names = data["split"].removeprefix("category-").split("+")
        where = (
            f"held-out categories {', '.join(names)} (novel categories), each with primitives trained without "
            f"it (`runs/sampler-primitives/category-<name>`, 1,500 steps each), {part} demonstrations, per category"
        )
    lines = [
        f"# Composed sampler: score and time by variant ({part} cases, {data['split']})",
        "",
        f"Protocol: {where} drawn as the benchmark draws them "
        f"(seed 0): safe_place {data['cases'].get('safe_place', '-')} cases, pour {data['cases'].get('pour', '-')} cases; K = {data['samples']} "
        'samples per case, each simulated and scored; "all K" = mean over the samples, "rank 0" = the ranked-first '
        'sample. [a, b] = 95% bootstrap interval over cases; "vs ddpm-200" = paired difference on the same cases '
        "(ahead / tie / behind by whether its interval excludes 0). Evaluations = noise predictions of the composition "
        "per run (ranking not counted)."
        + (
            " Time: median seconds of one `run` (sampling + ranking) on one thread, variants interleaved over the same scenes."
            if timing
            else ""
        ),
        "",
    ]
    if data.get("choice"):
        choice = data["choice"]
        ranked = ", ".join(f"{c['variant']} {c['mean_all']:.1f}" for c in choice["ranking"])
        lines += [
            "## Choice of the default",
            "",
            "Variants were run in rounds on validation cases, each round chosen after the rounds before (see "
            "`VARIANTS` in `cpmlang/bench/sampler.py`, whose comments give each round's cases). Only the variants "
            "run on every task compete; pour ran the candidates of each round only. Oversampling variants "
            "(`-x2`: twice the samples drawn, the best ranked half kept) do not compete: their all-K score is "
            "raised by that selection. No test case was used for the choice.",
            "",
            f"Rule: {choice['rule']}",
            "",
            f"Within the budget (mean all-K over the tasks): {ranked}.",
            "",
            f"Chosen: **{choice['chosen']}**.",
            "",
        ]
    for task in data["rows"]:
        lines += [
            f"## {task}",
            "",
            "| variant | evals | s / run | time / ddpm-200 | all K [95% CI] | vs ddpm-200 | rank 0 [95% CI] | vs ddpm-200 |",
            "|---|---:|---:|---:|---|---|---|---|",
        ]
        for label, row in data["rows"][task].items():

            def cell(key):
                low, high = row[f"{key}_ci"]
                return f"{row[key]:.1f} [{low:.1f}, {high:.1f}]"

            def diff(key):
                if f"{key}_diff" not in row:
                    return "reference"
                low, high = row[f"{key}_diff_ci"]
                return f"{row[f'{key}_diff']:+.1f} [{low:+.1f}, {high:+.1f}] {verdict((low, high))}"

            seconds = f"{row['seconds_per_run']:.2f}" if "seconds_per_run" in row else "-"
            ratio = f"{row['time_vs_ddpm200']:.2f}" if "time_vs_ddpm200" in row else "-"
            lines.append(
                f"| {label} | {row['evaluations']} | {seconds} | {ratio} | {cell('all')} | {diff('all')} | {cell('rank0')} | {diff('rank0')} |"
            )
        lines.append("")
    return "\n".join(lines)


__all__ = ["SAMPLERS", "VARIANTS", "Variant", "run_sampler_benchmark"]
