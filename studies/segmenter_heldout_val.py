"""Issue 14 (perception v2): a segmenter training recipe that generalises to categories it never saw,
chosen on validation categories only.

Protocol (fixed before any recipe was trained or measured):

* **validation group**: knife, spoon, marker (tools) and cup (a container), held out of training
  (``--holdout``); none of them is in any test group of ``HOLDOUT_GROUPS`` (fork+mug, pen+pan,
  scissors+wine_glass+bowl), whose categories choose nothing here (the script refuses a group that
  meets them);
* **training**: ``train_segmenter`` on ``data/clouds`` with the validation group held out, the
  same budget in optimiser steps for every recipe (1000 unless ``--steps``), seed 0, batch 16,
  two torch threads, a 30-minute clock cap as a safety net only;
* **primary measure**: every cloud of the validation group in the validation render
  ``data/val/clouds`` (``cpmlang data clouds --num 800 --seed 1``), segmented as ``run`` segments
  (``segment_object``'s default rules): mean IoU over (category, part), mean IoU of head and of
  tip over the three tools, and the tools' head/tip centroid error (median over (tool, part) of
  the per-cloud medians, as ``cpmlang bench segmenter`` reports it);
* **secondary measure**: the same on every validation-group cloud of ``data/clouds`` (a larger
  sample, also never trained on); and, as a guard not used for the choice, mean IoU on novel
  instances of trained non-test categories (pot, can_opener, screwdriver, flashlight) of the
  validation render, and ms per object on one thread;
* **decision rule**: the winner is the recipe of highest primary mean IoU; a recipe is *ahead*
  of the baseline when its primary mean IoU is higher by more than 0.02, *behind* when lower by
  more than 0.02, else a *tie* (one seed per recipe: differences under 0.02 are not read);
  head/tip centroid error is reported beside it, ahead/behind when it differs by more than
  0.25 cm.

Recipes (each one option of the recipe or the segmenter config; the default is the baseline):

* ``baseline``: the current recipe;
* ``frame-features``: ``frame="pca"`` (principal horizontal axis as x, random sign flips in
  training) and ``point_features=("axial", "height", "shape")``;
* ``aniso``: ``anisotropic_scale=(0.7, 1.4)``;
* ``all``: frame-features, aniso and ``global_dropout=0.5`` together;
* ``global-dropout``: ``global_dropout=0.5`` alone;
* ``splice``: half of the tool draws are spliced tools, one tool's head on another category's
  body (``splice=0.5``, :mod:`cpmlang.perception.splicing`; added in a second round, on world
  v2's clouds, against a baseline retrained on them);
* ``wide-tools``: the clouds of two tools no task plays, whose head is their wide end
  (spatula, ladle; :mod:`cpmlang.objects.wide_tools`), added from ``data/wide`` (``cpmlang data
  clouds --num 800 --seed 21 --function-categories spatula ladle --out data/wide``; a third
  round, against the second round's baseline, with run's rules).

Rules: ``--rules network-tip`` (the default, as the first round was measured) segments with the
network's own tip; ``--rules default`` with ``segment_object``'s defaults of the time (the tip
derived from the head, and what else became a default since), as ``run`` segments.

Usage (resumable: a recipe whose trained model exists under ``--runs`` is not trained again)::

    nohup python studies/segmenter_heldout_val.py > logs/segval.log 2>&1 &
    python studies/segmenter_heldout_val.py --report-only      # the report from what is trained
    # the second round (world v2 clouds; the splice recipe; run's rules):
    python studies/segmenter_heldout_val.py --runs runs/segval-v2 --recipes baseline,splice \\
        --rules default --name segmenter-val-splice
    # the third round (the wide-headed tools added; run's rules; the second round's baseline):
    python studies/segmenter_heldout_val.py --runs runs/segval-v2 --recipes baseline,wide-tools \
        --rules default --name segmenter-val-wide

Writes ``results/<name>.{json,md}`` (default ``segmenter-val-heldout``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

VALIDATION_GROUP = ("knife", "spoon", "marker", "cup")
GUARD_CATEGORIES = ("pot", "can_opener", "screwdriver", "flashlight")  # trained, not in any test group
TIE_IOU = 0.02
TIE_CM = 0.25

RECIPES: dict[str, dict] = {
    "baseline": {},
    "frame-features": {"config": {"frame": "pca", "point_features": ("axial", "height", "shape")}},
    "aniso": {"anisotropic_scale": (0.7, 1.4)},
    "all": {
        "config": {"frame": "pca", "point_features": ("axial", "height", "shape"), "global_dropout": 0.5},
        "anisotropic_scale": (0.7, 1.4),
    },
    "global-dropout": {"config": {"global_dropout": 0.5}},
    "splice": {"splice": 0.5},
    "wide-tools": {"extra_clouds": "data/wide"},
}


def log(message: str) -> None:
    print(time.strftime("%H:%M:%S"), message, flush=True)


def check_group() -> None:
    from cpmlang.objects.catalog import CATEGORIES
    from cpmlang.perception.training import HOLDOUT_GROUPS

    test = {c for group in HOLDOUT_GROUPS.values() for c in group}
    for category in (*VALIDATION_GROUP, *GUARD_CATEGORIES):
        if category not in CATEGORIES:
            sys.exit(f"unknown category {category}")
        if category in test:
            sys.exit(f"{category} is a test category ({HOLDOUT_GROUPS}); it may not choose a recipe")
    tools = [c for c in VALIDATION_GROUP if CATEGORIES[c].kind == "tool"]
    if len(tools) < 2:
        sys.exit("the validation group needs at least two tools")


def train(name: str, recipe: dict, args) -> dict:
    from cpmlang.perception.segmenter import SegmenterConfig
    from cpmlang.perception.training import train_segmenter

    folder = Path(args.runs) / name
    metrics = folder / "metrics.json"
    if metrics.exists() and (folder / "model.safetensors").exists():
        result = json.loads(metrics.read_text())
        if result.get("max_steps") == args.steps and result.get("holdout") == list(VALIDATION_GROUP):
            log(f"{name}: trained already ({folder})")
            return result
    log(f"{name}: training {args.steps} steps with {', '.join(VALIDATION_GROUP)} held out -> {folder}")
    result = train_segmenter(
        args.data,
        folder,
        VALIDATION_GROUP,
        max_steps=args.steps,
        max_time_minutes=30.0,
        config=SegmenterConfig(**recipe.get("config", {})),
        seed=args.seed,
        progress=False,
        evaluate=False,
        anisotropic_scale=recipe.get("anisotropic_scale"),
        splice=recipe.get("splice", 0.0),
        extra_clouds=recipe.get("extra_clouds"),
    )
    log(f"{name}: {result['steps']} steps in {result['seconds'] / 60:.1f} min")
    return result


def measure(name: str, args, val_clouds, train_clouds) -> dict:
    import numpy as np

    from cpmlang.bench.segmenter import held_out_summary
    from cpmlang.perception.segmenter import load_segmenter
    from cpmlang.perception.training import evaluate_segmenter, mean_iou, segmentation_milliseconds

    folder = Path(args.runs) / name
    cache = folder / ("val_heldout.json" if args.rules == "network-tip" else f"val_heldout-{args.rules}.json")
    if cache.exists():
        return json.loads(cache.read_text())
    model = load_segmenter(folder)
    # network-tip: the network's own tip, as when the first recipes were chosen (before the tip
    # rule of studies/segmenter_tip_rule.py became segment_object's default), so a rerun
    # reproduces them; default: segment_object's defaults.
    rules = {"tip_band": None} if args.rules == "network-tip" else {}
    primary = held_out_summary(model, val_clouds, VALIDATION_GROUP, **rules)
    secondary = held_out_summary(model, train_clouds, VALIDATION_GROUP, **rules)
    guard_clouds = val_clouds.select(np.isin(val_clouds.categories, list(GUARD_CATEGORIES)))
    guard = evaluate_segmenter(model, guard_clouds, GUARD_CATEGORIES, **rules)
    row = {
        "primary": primary,
        "secondary": secondary,
        "guard_mean_iou": mean_iou(guard),
        "guard_table": guard,
        "ms_per_object": segmentation_milliseconds(model, guard_clouds),
    }
    from cpmlang.files import atomic_write_text

    atomic_write_text(cache, json.dumps(row, indent=1))
    return row


def verdict(value, base, band, higher_is_better=True) -> str:
    if value is None or base is None:
        return "n/a"
    diff = (value - base) if higher_is_better else (base - value)
    return "ahead" if diff > band else "behind" if diff < -band else "tie"


def report(names: list[str], trained: dict, rows: dict, args) -> None:
    from cpmlang.bench.report import protocol_bullets, write_result

    def fmt(value, pattern="{:.3f}"):
        return pattern.format(value) if value is not None else "n/a"

    base = rows.get("baseline")
    lines = [
        "# Part segmenter: a recipe for held-out categories, chosen on validation categories (issue 14)",
        "",
        "Protocol (fixed before the run; `studies/segmenter_heldout_val.py`'s docstring):",
        "",
        *protocol_bullets(__doc__, "Protocol (fixed before any recipe was trained or measured):", "Recipes"),
        "",
        f"Validation group (held out of every training here): {', '.join(VALIDATION_GROUP)}. "
        "Only validation numbers: nothing here measures the test groups, so nothing here says whether "
        "the issue's targets are met.",
        "",
        "Primary: validation-group clouds of the validation render (`data/val/clouds`).",
        "",
        "| recipe | options | steps | minutes | mean IoU | head IoU | tip IoU | tool head/tip centroid error (cm, median) "
        "| vs baseline (IoU) | vs baseline (centroid) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    from cpmlang.perception.training import _recipe_options

    for name in names:
        t, p = trained[name], rows[name]["primary"]
        b = base["primary"] if base else {}
        lines.append(
            f"| {name} | {'; '.join(_recipe_options(t)) or 'current recipe'} | {t['steps']} | {t['seconds'] / 60:.1f} | "
            f"{fmt(p['mean_iou'])} | {fmt(p['tool_part_iou'].get('head'))} | {fmt(p['tool_part_iou'].get('tip'))} | "
            f"{fmt(p['tool_head_tip_centroid_error_cm'], '{:.2f}')} | "
            + ("(baseline)" if name == "baseline" else verdict(p["mean_iou"], b.get("mean_iou"), TIE_IOU))
            + " | "
            + (
                "(baseline)"
                if name == "baseline"
                else verdict(p["tool_head_tip_centroid_error_cm"], b.get("tool_head_tip_centroid_error_cm"), TIE_CM, False)
            )
            + " |"
        )
    lines += [
        "",
        "Secondary: validation-group clouds of `data/clouds` (never trained on: the group is held out), "
        "and the guard (novel instances of trained non-test categories of the validation render; not used for the choice).",
        "",
        "| recipe | clouds | mean IoU | head IoU | tip IoU | tool head/tip centroid error (cm) | guard mean IoU | ms per object (one thread) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name in names:
        s, r = rows[name]["secondary"], rows[name]
        lines.append(
            f"| {name} | {s['clouds']} | {fmt(s['mean_iou'])} | {fmt(s['tool_part_iou'].get('head'))} | "
            f"{fmt(s['tool_part_iou'].get('tip'))} | {fmt(s['tool_head_tip_centroid_error_cm'], '{:.2f}')} | "
            f"{fmt(r['guard_mean_iou'])} | {fmt(r['ms_per_object'], '{:.0f}')} |"
        )
    lines += [
        "",
        "Per category and part (primary):",
        "",
        "| category | part | " + " | ".join(f"{n} IoU / cm" for n in names) + " |",
        "|---|---|" + "---:|" * len(names),
    ]
    first = rows[names[0]]["primary"]["table"]
    for category, parts in sorted(first.items()):
        for part in parts:
            cells = []
            for n in names:
                e = rows[n]["primary"]["table"].get(category, {}).get(part)
                cells.append(f"{fmt(e['iou'])} / {fmt(e['centroid_error_cm'], '{:.2f}')}" if e else "n/a")
            lines.append(f"| {category} | {part} | " + " | ".join(cells) + " |")
    ranked = sorted(names, key=lambda n: rows[n]["primary"]["mean_iou"] or -1, reverse=True)
    lines += [
        "",
        f"Highest primary mean IoU: `{ranked[0]}` "
        + (
            f"({verdict(rows[ranked[0]]['primary']['mean_iou'], base['primary']['mean_iou'], TIE_IOU)} of the baseline "
            f"by the rule above)."
            if base and ranked[0] != "baseline"
            else "."
        ),
    ]
    data = {
        "protocol": {
            "validation_group": list(VALIDATION_GROUP),
            "guard_categories": list(GUARD_CATEGORIES),
            "data": f"{args.data}/clouds",
            "validation": f"{args.val}/clouds",
            "steps": args.steps,
            "seed": args.seed,
            "threads": args.threads,
            "tie_iou": TIE_IOU,
            "tie_cm": TIE_CM,
            "rules": args.rules,
        },
        "recipes": {
            n: {
                "options": _recipe_options(trained[n]),
                "config": trained[n].get("config"),
                "anisotropic_scale": trained[n].get("anisotropic_scale"),
                "splice": trained[n].get("splice", 0.0),
                "steps": trained[n]["steps"],
                "seconds": trained[n]["seconds"],
                "train_clouds": trained[n]["train_clouds"],
                "clock_cap_bound": trained[n]["clock_cap_bound"],
                **rows[n],
            }
            for n in names
        },
        "winner": ranked[0],
    }
    command = "python studies/segmenter_heldout_val.py " + " ".join(sys.argv[1:])
    write_result(args.name, data, "\n".join(lines), args.out, command=command.strip())
    log(f"wrote results/{args.name}.{{json,md}}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default="data")
    parser.add_argument("--val", default="data/val")
    parser.add_argument("--runs", default="runs/segval")
    parser.add_argument("--out", default=None, help="results folder (default results/)")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--recipes", default=",".join(r for r in RECIPES if r not in ("splice", "wide-tools")), help="comma-separated, in order"
    )
    parser.add_argument("--rules", choices=("network-tip", "default"), default="network-tip", help="segment_object's rules")
    parser.add_argument("--name", default="segmenter-val-heldout", help="the results' file name (without extension)")
    parser.add_argument("--report-only", action="store_true", help="no training: report the recipes already trained")
    args = parser.parse_args()
    check_group()
    import torch

    from cpmlang.data.clouds import load_clouds

    torch.set_num_threads(min(args.threads, 2))
    names = [n for n in args.recipes.split(",") if n]
    unknown = [n for n in names if n not in RECIPES]
    if unknown:
        sys.exit(f"unknown recipe {unknown[0]}; known: {', '.join(RECIPES)}")
    val_clouds, train_clouds = load_clouds(args.val), load_clouds(args.data)
    trained, rows = {}, {}
    for name in names:
        folder = Path(args.runs) / name
        if args.report_only:
            if not (folder / "metrics.json").exists():
                continue
            trained[name] = json.loads((folder / "metrics.json").read_text())
        else:
            trained[name] = train(name, RECIPES[name], args)
        rows[name] = measure(name, args, val_clouds, train_clouds)
        p = rows[name]["primary"]
        log(
            f"{name}: val-group mean IoU {p['mean_iou']:.3f}, head {p['tool_part_iou'].get('head', float('nan')):.3f}, "
            f"tip {p['tool_part_iou'].get('tip', float('nan')):.3f}, head/tip centroid error "
            f"{p['tool_head_tip_centroid_error_cm']} cm"
        )
        report(list(trained), trained, rows, args)


if __name__ == "__main__":
    main()
