"""Issue 14: a tool's tip derived from the predicted head (``segment_object(tip_band=...)``)
against the network's own tip, chosen on validation clouds only.

Protocol (fixed before the run):

* **rule**: the tip is the predicted head's points within ``TIP_BAND`` (1.5 cm, the objects'
  own definition of a tip) of its far end along the cloud's principal axis
  (:func:`cpmlang.perception.segmenter.tip_of_head`); no parameter is tuned;
* **validation sets**: (a) the held-out validation group of ``studies/segmenter_heldout_val.py``
  (knife, spoon, marker, cup; segmenter ``runs/segval/baseline``, which never saw them) on the
  validation render ``data/val/clouds``; (b) that segmenter on the validation render's clouds of
  trained non-test tools (can_opener, flashlight, screwdriver); (c) the shipped segmenter on the
  validation render's novel tool instances (the instance split's ``test`` instances; these are
  validation clouds, not benchmark test cases);
* **measures**: mean IoU over (category, part), tip IoU and tip centroid error (cm, median over
  clouds) per category, with and without the rule;
* **decision**: the rule becomes ``segment_object``'s default if it raises tip IoU on every
  validation set and lowers no head or body number (it does not touch them).

Usage (after ``python studies/segmenter_heldout_val.py`` has trained ``runs/segval/baseline``)::

    python studies/segmenter_tip_rule.py        # results/segmenter-tip-rule.{json,md}
"""

from __future__ import annotations

import sys

import numpy as np

SETS = {
    "held-out validation group (runs/segval/baseline)": ("runs/segval/baseline", ("knife", "spoon", "marker", "cup"), False),
    "trained non-test tools (runs/segval/baseline)": ("runs/segval/baseline", ("can_opener", "flashlight", "screwdriver"), False),
    "novel tool instances (weights/segmenter)": (
        "weights/segmenter",
        ("knife", "spoon", "marker", "screwdriver", "can_opener", "flashlight", "fork", "pen", "scissors"),
        True,
    ),
}
RULES = {"network tip": {"tip_band": None}, "tip from head": {}}


def main() -> None:
    from cpmlang.bench.report import protocol_bullets, write_result
    from cpmlang.data.clouds import load_clouds
    from cpmlang.perception.segmenter import load_segmenter
    from cpmlang.perception.training import evaluate_segmenter, mean_iou

    val = load_clouds("data/val")
    data: dict = {"sets": {}}
    lines = [
        "# Part segmenter: a tool's tip derived from its predicted head (issue 14, validation only)",
        "",
        "Protocol (fixed before the run):",
        "",
        *protocol_bullets(__doc__, "Protocol (fixed before the run):", "Usage"),
        "",
        "| validation set | clouds | rule | mean IoU | tip IoU per category (centroid error, cm) |",
        "|---|---:|---|---:|---|",
    ]
    for name, (folder, categories, test_instances_only) in SETS.items():
        model = load_segmenter(folder)
        keep = np.isin(val.categories, list(categories)) & ((val.parts == "test") if test_instances_only else True)
        chosen = val.select(keep)
        data["sets"][name] = {"segmenter": folder, "categories": list(categories), "clouds": len(chosen), "rules": {}}
        for rule, options in RULES.items():
            table = evaluate_segmenter(model, chosen, categories, **options)
            data["sets"][name]["rules"][rule] = {"mean_iou": mean_iou(table), "table": table}
            tips = ", ".join(
                f"{c} {e['tip']['iou']:.2f} ({e['tip']['centroid_error_cm']:.2f})"
                for c, e in sorted(table.items())
                if "tip" in e and e["tip"]["iou"] is not None and e["tip"]["centroid_error_cm"] is not None
            )
            lines.append(f"| {name} | {len(chosen)} | {rule} | {mean_iou(table):.3f} | {tips} |")
    write_result(
        "segmenter-tip-rule", data, "\n".join(lines), command="python studies/segmenter_tip_rule.py " + " ".join(sys.argv[1:])
    )


if __name__ == "__main__":
    main()
