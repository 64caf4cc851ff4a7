"""Issue 14: a container's handle from its geometry (``segment_object(handle_rule=...)``) against
the network's own handle, chosen on validation clouds only.

Protocol (fixed before the run):

* **rule**: :func:`cpmlang.perception.vessels.handle_outside_wall`, the points outside the
  container's wall (a surface of revolution about a RANSAC axis); its two lengths, the thickest
  wall (``WALL_GAP``) and the margin outside it (``MARGIN``), are chosen on the validation
  render's mugs and pans by the rule's handle IoU against the truth (no network involved), over
  the grid of the first table;
* **modes**: ``network`` (the network's handle), ``wall`` (the rule's handle replaces it) and
  ``union`` (both), each removing handle points from body, rim and bottom where the rule applies;
* **validation sets**, all from the validation render ``data/val/clouds`` (fresh instances, no
  test cloud): (a) mugs and pans with the shipped segmenter (it saw both categories); (b) the
  containers without a handle (cup, bowl, pot, wine glass) with the shipped segmenter, a guard
  against handles found where there are none; (c) every container with ``runs/segval-v2/baseline``
  (``studies/segmenter_heldout_val.py``'s second round; it never saw cups);
* **measures**: mean IoU over the sets' (category, part) and handle IoU per category;
* **decision**: the default is the mode of the highest mean IoU over the three sets' (category,
  part) pairs together; ``network`` stays unless another mode is higher by more than 0.01. No
  set measures a category that no segmenter saw with a handle (mug and pan are both test
  categories), so the held-out effect is for ``cpmlang bench segmenter`` to report.

Round 1 (the protocol above) chose ``network``: ``wall`` was ahead on every handle number and
behind on none, but by 0.004 in the pooled mean, where the parts the rule does not touch (rim,
bottom, the containers without a handle) dilute it. That rule measured the wrong thing, so a
second round, with the rule below stated before it ran, decides on fresh validation clouds
(``--round 2``):

* **round 2 data**: a new validation render, ``data/val3`` (``cpmlang data clouds --num 800
  --seed 3``), never used before; the same three sets and modes; ``WALL_GAP`` and ``MARGIN`` as
  round 1 chose them (no grid);
* **round 2 decision**: the mode of the highest mean handle IoU over the (set, category) pairs
  that have a handle, provided no body, rim or bottom IoU of any (set, category) is lower than
  ``network``'s by more than 0.01; else ``network``.

Usage (after ``studies/segmenter_heldout_val.py --runs runs/segval-v2`` has trained its baseline)::

    python studies/segmenter_handle_rule.py        # results/segmenter-handle-rule.{json,md}
    python studies/segmenter_handle_rule.py --round 2 --val data/val3   # results/segmenter-handle-rule-round2.*
"""

from __future__ import annotations

import sys

import numpy as np

GRID = [(gap, margin) for gap in (0.006, 0.008, 0.012) for margin in (0.003, 0.005)]
HANDLED = ("mug", "pan")
UNHANDLED = ("cup", "bowl", "pot", "wine_glass")
SETS = {
    "(a) mugs and pans (weights/segmenter)": ("weights/segmenter", HANDLED),
    "(b) containers without a handle (weights/segmenter)": ("weights/segmenter", UNHANDLED),
    "(c) every container (runs/segval-v2/baseline)": ("runs/segval-v2/baseline", HANDLED + UNHANDLED),
}
MODES = {"network": {"handle_rule": None}, "wall": {"handle_rule": "wall"}, "union": {"handle_rule": "union"}}
TIE = 0.01


def rule_alone(val, gap: float, margin: float) -> dict[str, float]:
    """The rule's handle IoU against the truth, per category of :data:`HANDLED`."""
    from cpmlang.objects.catalog import PART_NAMES
    from cpmlang.perception.vessels import handle_outside_wall

    column = PART_NAMES.index("handle")
    totals = {c: [0, 0] for c in HANDLED}
    for c in range(len(val)):
        category = str(val.categories[c])
        if category not in totals:
            continue
        points, truth = val.cloud(c)
        predicted = handle_outside_wall(points, wall_gap=gap, margin=margin)
        totals[category][0] += int((predicted & truth[:, column]).sum())
        totals[category][1] += int((predicted | truth[:, column]).sum())
    return {c: i / u if u else 0.0 for c, (i, u) in totals.items()}


def main() -> None:
    import argparse

    from cpmlang.bench.report import protocol_bullets, write_result
    from cpmlang.data.clouds import load_clouds
    from cpmlang.perception.segmenter import load_segmenter
    from cpmlang.perception.training import evaluate_segmenter

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--round", type=int, choices=(1, 2), default=1)
    parser.add_argument("--val", default="data/val", help="the validation render")
    args = parser.parse_args()
    val = load_clouds(args.val)
    data: dict = {"round": args.round, "validation": f"{args.val}/clouds", "grid": [], "sets": {}}
    lines = [
        "# Part segmenter: a container's handle from its geometry (issue 14, validation only)"
        + (", round 2" if args.round == 2 else ""),
        "",
        "Protocol (fixed before the run):",
        "",
        *protocol_bullets(__doc__, "Protocol (fixed before the run):", "Round 1 (the protocol above)"),
        "",
    ]
    if args.round == 2:
        why = "Round 1 (the protocol above)" + __doc__.split("Round 1 (the protocol above)", 1)[1].split("* **round 2 data**")[0]
        lines += [" ".join(why.replace("``", "`").split()), "", *protocol_bullets(__doc__, "(``--round 2``):", "Usage"), ""]
    lines += [
        f"Validation render: `{args.val}/clouds`.",
        "",
    ]
    if args.round == 1:
        lines += _grid(val, data)
    lines += [
        "The three modes with the segmenters:",
        "",
        "| validation set | clouds | mode | mean IoU | handle IoU per category | body IoU per category |",
        "|---|---:|---|---:|---|---|",
    ]
    pooled: dict[str, list[float]] = {m: [] for m in MODES}
    for name, (folder, categories) in SETS.items():
        model = load_segmenter(folder)
        chosen = val.select(np.isin(val.categories, list(categories)))
        data["sets"][name] = {"segmenter": folder, "categories": list(categories), "clouds": len(chosen), "modes": {}}
        for mode, options in MODES.items():
            table = evaluate_segmenter(model, chosen, categories, **options)
            values = [e["iou"] for parts in table.values() for e in parts.values() if e["iou"] is not None]
            pooled[mode] += values
            data["sets"][name]["modes"][mode] = {"mean_iou": float(np.mean(values)), "table": table}

            def per(part):
                return ", ".join(f"{c} {e[part]['iou']:.3f}" for c, e in sorted(table.items()) if part in e) or "n/a"

            lines.append(f"| {name} | {len(chosen)} | {mode} | {np.mean(values):.3f} | {per('handle')} | {per('body')} |")
    lines += [""] + (_decide_round1(pooled, data) if args.round == 1 else _decide_round2(data))
    write_result(
        "segmenter-handle-rule" if args.round == 1 else "segmenter-handle-rule-round2",
        data,
        "\n".join(lines),
        command="python studies/segmenter_handle_rule.py " + " ".join(sys.argv[1:]),
    )


def _grid(val, data: dict) -> list[str]:
    lines = [
        "The rule alone against the truth, on the validation render's mugs and pans:",
        "",
        "| thickest wall (mm) | margin (mm) | mug handle IoU | pan handle IoU | mean |",
        "|---:|---:|---:|---:|---:|",
    ]
    for gap, margin in GRID:
        ious = rule_alone(val, gap, margin)
        mean = float(np.mean(list(ious.values())))
        data["grid"].append({"wall_gap": gap, "margin": margin, "handle_iou": ious, "mean": mean})
        lines.append(f"| {gap * 1000:.0f} | {margin * 1000:.0f} | {ious['mug']:.3f} | {ious['pan']:.3f} | {mean:.3f} |")
    best = max(data["grid"], key=lambda row: row["mean"])
    data["chosen"] = {"wall_gap": best["wall_gap"], "margin": best["margin"]}
    return lines + [
        "",
        f"Highest mean: a {best['wall_gap'] * 1000:.0f} mm wall and a {best['margin'] * 1000:.0f} mm margin "
        "(`cpmlang.perception.vessels.WALL_GAP`, `MARGIN`).",
        "",
    ]


def _decide_round1(pooled: dict, data: dict) -> list[str]:
    means = {m: float(np.mean(v)) for m, v in pooled.items()}
    winner = max(means, key=means.get)
    if winner != "network" and means[winner] <= means["network"] + TIE:
        winner = "network"
    data["pooled_mean_iou"], data["decision"] = means, winner
    return [
        "Mean IoU over the three sets' (category, part) pairs: "
        + ", ".join(f"{m} {v:.3f}" for m, v in means.items())
        + f". Decision: `{winner}`."
    ]


def _decide_round2(data: dict) -> list[str]:
    handle: dict[str, list[float]] = {m: [] for m in MODES}
    worst: dict[str, float] = {m: 0.0 for m in MODES}  # the largest drop of a body, rim or bottom IoU
    for entry in data["sets"].values():
        reference = entry["modes"]["network"]["table"]
        for mode in MODES:
            for category, parts in entry["modes"][mode]["table"].items():
                for part, row in parts.items():
                    if row["iou"] is None:
                        continue
                    if part == "handle":
                        handle[mode].append(row["iou"])
                    elif part in ("body", "rim", "bottom"):
                        worst[mode] = max(worst[mode], reference[category][part]["iou"] - row["iou"])
    means = {m: float(np.mean(v)) for m, v in handle.items()}
    allowed = [m for m in MODES if worst[m] <= TIE]
    winner = max(allowed, key=means.get) if allowed else "network"
    data["handle_mean_iou"], data["largest_other_part_drop"], data["decision"] = means, worst, winner
    return [
        "Mean handle IoU over the (set, category) pairs with a handle: "
        + ", ".join(f"{m} {v:.3f}" for m, v in means.items())
        + "; the largest drop of a body, rim or bottom IoU against `network`: "
        + ", ".join(f"{m} {v:.3f}" for m, v in worst.items())
        + f". Decision: `{winner}`."
    ]


if __name__ == "__main__":
    main()
