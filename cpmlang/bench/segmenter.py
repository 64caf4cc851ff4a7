"""``cpmlang bench segmenter``: the part segmenter on novel instances and on categories it never saw.

Protocol (fixed before the run):

* **data**: the segmenter clouds of ``DIR/clouds`` (``cpmlang data clouds --num 6000``, both
  tasks, 1-3 cameras, 0-4 mm depth noise, 0-30% dropout); their scene seeds never occur in the
  demonstrations, so no benchmark test instance is a training instance;
* **novel instances**: the shipped segmenter (``weights/segmenter``, trained on every category)
  on the clouds whose instance the instance split puts in ``test``;
* **held-out categories**: for each group of :data:`HOLDOUT_GROUPS`, a segmenter trained with
  that group's categories withheld (shipped in ``weights/segmenter-held-out/<group>``, trained on demand
  with the same budget, in optimiser steps, as the shipped one), measured on every cloud of the
  group's categories;
* **metrics**: point IoU per category and part (intersections and unions summed over clouds),
  the median distance between a part's predicted and true centroid, the clouds on which a part
  present in the truth got no predicted point, and ms per object on one thread;
* **rules**: as ``run`` segments (``segment_object``'s defaults); the held-out containers are
  also measured with the network's own handle (``handle_rule=None``), so the report shows what
  the handle rule (``results/segmenter-handle-rule-round2.md``, chosen on validation clouds)
  changes.

Length (~360 lines, over the project's ~300): the benchmark's training of the held-out
segmenters, its measures and its report, and the validation comparison of trained segmenters
(``--compare``), which shares the measures.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cpmlang.bench.report import protocol_bullets
from cpmlang.paths import shipped_weights_dir
from cpmlang.perception.training import HOLDOUT_GROUPS

DEFAULT_CACHE = shipped_weights_dir() / "segmenter-held-out"
TOOL_PARTS = ("head", "tip")


def group_segmenter_folder(group: str, cache: str | Path = DEFAULT_CACHE) -> Path:
    return Path(cache) / group


CLOCK_CAP_MINUTES = 120.0  # a held-out segmenter's safety net (the budget is its steps; reported when it binds)


def ensure_group_segmenter(
    group: str,
    data_dir: str,
    cache: str | Path = DEFAULT_CACHE,
    max_steps: int = 2000,
    log=None,
    config=None,
    extra_clouds: str | None = None,
    force: bool = False,
) -> dict:
    """The metrics of the segmenter that held ``group`` out, training it first if it is not
    cached with this budget and these extra clouds (``train_segmenter``'s ``extra_clouds``), or
    if its cached training stopped on the clock cap before the budget.

    Raises:
        CpmError: the cache is the shipped one, its segmenter was trained otherwise or short of
            the budget, and ``force`` is false (the shipped weights are never replaced by accident).
    """
    from cpmlang.errors import CpmError
    from cpmlang.perception.training import train_segmenter

    folder = group_segmenter_folder(group, cache)
    metrics = folder / "metrics.json"
    extra = str(extra_clouds) if extra_clouds else None
    if metrics.exists():
        result = json.loads(metrics.read_text())
        same = result.get("max_steps") == max_steps and result.get("extra_clouds") == extra
        # A training the clock cap stopped short of its budget is not this budget's segmenter.
        if same and result.get("steps", max_steps) >= max_steps:
            return result
        if Path(cache).resolve() == DEFAULT_CACHE.resolve() and not force:
            trained = (
                f"stopped by the clock cap at {result.get('steps')} of its {max_steps} steps"
                if same
                else f"was trained with {result.get('max_steps')} steps and extra clouds {result.get('extra_clouds')}, "
                f"this run asks for {max_steps} and {extra}"
            )
            raise CpmError(
                f"{folder}: the shipped held-out segmenter {trained}; pass --force to retrain "
                "the shipped weights, or --cache DIR to train elsewhere"
            )
    if log:
        log(f"training the segmenter that holds out {', '.join(HOLDOUT_GROUPS[group])} ({max_steps} steps) -> {folder}")
    return train_segmenter(
        data_dir,
        folder,
        HOLDOUT_GROUPS[group],
        max_steps=max_steps,
        max_time_minutes=CLOCK_CAP_MINUTES,
        config=config,
        progress=False,
        extra_clouds=extra_clouds,
    )


def load_group_segmenter(category: str, cache: str | Path = DEFAULT_CACHE):
    """The cached segmenter that never saw ``category`` (a clear error when it is not trained)."""
    from cpmlang.errors import CpmError
    from cpmlang.perception.segmenter import load_segmenter
    from cpmlang.perception.training import holdout_group

    folder = group_segmenter_folder(holdout_group(category), cache)
    if not (folder / "model.safetensors").exists():
        raise CpmError(f"{folder}: no trained part segmenter that held out '{category}'; run `cpmlang bench segmenter` first")
    return load_segmenter(folder)


def _median_centroid_error(table: dict, parts=TOOL_PARTS) -> float | None:
    values = [
        entry["centroid_error_cm"]
        for by_part in table.values()
        for part, entry in by_part.items()
        if part in parts and entry["centroid_error_cm"] is not None
    ]
    return float(np.median(values)) if values else None


def part_iou(table: dict) -> dict[str, float]:
    """Mean IoU of each part over the categories of an evaluation table that define it."""
    values: dict[str, list[float]] = {}
    for by_part in table.values():
        for part, entry in by_part.items():
            if entry["iou"] is not None:
                values.setdefault(part, []).append(entry["iou"])
    return {part: float(np.mean(v)) for part, v in sorted(values.items())}


def held_out_summary(model, clouds, categories: tuple[str, ...], **rules) -> dict:
    """A segmenter on the clouds of ``categories`` (which it must never have seen): the
    :func:`~cpmlang.perception.training.evaluate_segmenter` table and its summary as the
    benchmark reports it (mean IoU, mean IoU per part, tools' head and tip centroid error)."""
    from cpmlang.objects.catalog import CATEGORIES
    from cpmlang.perception.training import evaluate_segmenter, mean_iou

    chosen = clouds.select(np.isin(clouds.categories, list(categories)))
    table = evaluate_segmenter(model, chosen, tuple(categories), **rules)
    tools = {c: t for c, t in table.items() if CATEGORIES[c].kind == "tool"}
    return {
        "clouds": len(chosen),
        "mean_iou": mean_iou(table),
        "mean_iou_tools": mean_iou(tools),
        "part_iou": part_iou(table),
        "tool_part_iou": part_iou(tools),
        "tool_head_tip_centroid_error_cm": _median_centroid_error(tools),
        "table": table,
    }


def run_segmenter_benchmark(
    data_dir: str = "data",
    cache: str | Path = DEFAULT_CACHE,
    max_steps: int = 2000,
    shipped: str | Path | None = None,
    out_dir=None,
    log=None,
    config=None,
    extra_clouds: str | None = None,
    force: bool = False,
) -> dict:
    """Train (or reuse) the held-out-group segmenters and write ``results/segmenter.{json,md}``
    (``force``: :func:`ensure_group_segmenter`'s)."""
    from cpmlang.bench.report import write_result
    from cpmlang.data.clouds import load_clouds
    from cpmlang.errors import CpmError
    from cpmlang.objects.catalog import CATEGORIES
    from cpmlang.perception.segmenter import DEFAULT_DIRECTORY, load_segmenter
    from cpmlang.perception.training import evaluate_segmenter, mean_iou, segmentation_milliseconds

    shipped_folder = Path(shipped or DEFAULT_DIRECTORY)
    if not (shipped_folder / "metrics.json").exists():
        raise CpmError(f"{shipped_folder}/metrics.json: no measured segmenter; train it with `cpmlang train segmenter`")
    shipped_result = json.loads((shipped_folder / "metrics.json").read_text())
    groups = {
        group: ensure_group_segmenter(group, data_dir, cache, max_steps, log, config, extra_clouds, force)
        for group in HOLDOUT_GROUPS
    }
    # Measured here, not read from the training runs' metrics, so the report follows the
    # inference code of this commit.
    clouds = load_clouds(data_dir)
    shipped_model = load_segmenter(shipped_folder)
    test_clouds = clouds.select(clouds.parts == "test")
    novel = evaluate_segmenter(shipped_model, test_clouds)
    held_tables: dict = {}
    network_handle: dict = {}  # the held-out containers with the network's own handle
    group_of: dict = {}
    for group, categories in HOLDOUT_GROUPS.items():
        model = load_segmenter(group_segmenter_folder(group, cache))
        table = evaluate_segmenter(model, clouds.select(np.isin(clouds.categories, list(categories))), tuple(categories))
        containers = tuple(c for c in categories if CATEGORIES[c].kind == "container")
        if containers:
            chosen = clouds.select(np.isin(clouds.categories, list(containers)))
            network_handle.update(evaluate_segmenter(model, chosen, containers, handle_rule=None))
        held_tables.update(table)
        group_of.update({category: group for category in table})
        groups[group]["mean_iou_holdout"] = mean_iou(table)
    tools = {c: t for c, t in held_tables.items() if CATEGORIES[c].kind == "tool"}
    ms = segmentation_milliseconds(shipped_model, test_clouds)
    data = {
        "protocol": {
            "data": f"{data_dir}/clouds",
            "max_steps": max_steps,
            "groups": {g: list(c) for g, c in HOLDOUT_GROUPS.items()},
            "extra_clouds": extra_clouds,
        },
        "shipped": {
            k: shipped_result.get(k)
            for k in ("steps", "max_steps", "seconds", "train_clouds", "holdout", "ms_per_object", "mean_iou_seen")
        },
        "novel_instances": novel,
        "held_out_categories": held_tables,
        "held_out_containers_network_handle": network_handle,
        "group_of": group_of,
        "groups": {
            g: {
                k: r.get(k)
                for k in (
                    "steps",
                    "seconds",
                    "clock_cap_bound",
                    "train_clouds",
                    "mean_iou_seen",
                    "mean_iou_holdout",
                    "ms_per_object",
                )
            }
            for g, r in groups.items()
        },
        "summary": {
            "mean_iou_novel_instances": mean_iou(novel),
            "mean_iou_held_out_categories": mean_iou(held_tables),
            "mean_iou_held_out_categories_network_handle": mean_iou({**held_tables, **network_handle}),
            "tool_head_tip_centroid_error_cm_held_out": _median_centroid_error(tools),
            "ms_per_object": ms,
        },
    }
    write_result(
        "segmenter",
        data,
        _markdown(data),
        out_dir,
        command=f"cpmlang bench segmenter --data {data_dir} --max-steps {max_steps}"
        + (f" --cache {cache}" if Path(cache) != Path(DEFAULT_CACHE) else "")
        + (f" --extra-clouds {extra_clouds}" if extra_clouds else ""),
    )
    return data


def _markdown(data: dict) -> str:
    def fmt(value, pattern="{:.3f}"):
        return pattern.format(value) if value is not None else "n/a"

    s = data["summary"]
    lines = [
        "# Part segmenter: novel instances and held-out categories",
        "",
        "Protocol (fixed before the run):",
        "",
        *protocol_bullets(__doc__, "Protocol (fixed before the run):"),
        *(
            [
                f"- **extra clouds**: the held-out segmenters also trained on the clouds of `{extra}` whose categories `DIR/clouds` lacks"
            ]
            if (extra := data["protocol"].get("extra_clouds"))
            else []
        ),
        "",
        "| measure | value | target |",
        "|---|---:|---:|",
        f"| mean IoU, novel instances (shipped segmenter) | {fmt(s['mean_iou_novel_instances'])} | >= 0.85 |",
        f"| mean IoU, held-out categories (each by a segmenter that never saw it) | {fmt(s['mean_iou_held_out_categories'])} | >= 0.75 |",
        f"| mean IoU, held-out categories, with the network's own handle (no handle rule) | "
        f"{fmt(s.get('mean_iou_held_out_categories_network_handle'))} | |",
        f"| head and tip centroid error, held-out tool categories (median, cm) | {fmt(s['tool_head_tip_centroid_error_cm_held_out'], '{:.2f}')} | <= 1.5 |",
        f"| segmentation, ms per object (one thread, median) | {fmt(s['ms_per_object'], '{:.0f}')} | <= 100 |",
        "",
        "Training runs (budget in optimiser steps; the clock cap is a safety net):",
        "",
        "| segmenter | held out | steps | minutes | clock cap bound | mean IoU novel instances | mean IoU held out |",
        "|---|---|---:|---:|---|---:|---:|",
    ]
    shipped = data["shipped"]
    lines.append(
        f"| shipped (weights/segmenter) | none | {shipped['steps']} | {shipped['seconds'] / 60:.1f} | "
        f"{'yes' if shipped['steps'] < shipped['max_steps'] else 'no'} | {fmt(s['mean_iou_novel_instances'])} | n/a |"
    )
    for group, r in data["groups"].items():
        lines.append(
            f"| {group} | {', '.join(data['protocol']['groups'][group])} | {r['steps']} | {r['seconds'] / 60:.1f} | "
            f"{'yes' if r['clock_cap_bound'] else 'no'} | {fmt(r['mean_iou_seen'])} | {fmt(r['mean_iou_holdout'])} |"
        )
    lines += [
        "",
        "| setting | category | part | IoU | centroid error (cm, median) | clouds | part not found |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for setting, table in (("novel instance", data["novel_instances"]), ("held-out category", data["held_out_categories"])):
        for category, parts in sorted(table.items()):
            for part, e in parts.items():
                lines.append(
                    f"| {setting} | {category} | {part} | {fmt(e['iou'])} | {fmt(e['centroid_error_cm'], '{:.2f}')} | {e['clouds']} | {e['missed']} |"
                )
    return "\n".join(lines)


# The post-processing rules compared on validation (segment_object's options).
POST_PROCESSING = {
    "": {"nested": False, "single_region": ()},
    " (nested parts)": {"nested": True, "single_region": ()},
    " (nested parts, one tip region)": {"nested": True, "single_region": ("tip",)},
    " (nested parts, one tip and one head region)": {"nested": True, "single_region": ("tip", "head")},
}


def compare_on_validation(folders: list[str | Path], val_dir: str, out_dir=None) -> dict:
    """Score trained segmenters on a validation render (``cpmlang data clouds --seed 1 --out DIR``)
    and write ``results/segmenter-val.{json,md}``: how a training recipe is chosen, never on
    the test clouds."""
    from cpmlang.bench.report import write_result
    from cpmlang.data.clouds import load_clouds
    from cpmlang.objects.catalog import CATEGORIES
    from cpmlang.perception.segmenter import load_segmenter
    from cpmlang.perception.training import evaluate_segmenter, mean_iou

    clouds = load_clouds(val_dir)
    rows = {}
    for folder in folders:
        folder = Path(folder)
        model = load_segmenter(folder)
        recipe = json.loads((folder / "metrics.json").read_text()) if (folder / "metrics.json").exists() else {}
        for label, rules in POST_PROCESSING.items():
            table = evaluate_segmenter(model, clouds, **rules)
            tools = {c: t for c, t in table.items() if CATEGORIES[c].kind == "tool"}
            rows[f"{folder}{label}"] = {
                "mean_iou": mean_iou(table),
                "mean_iou_tools": mean_iou(tools),
                "tool_head_tip_centroid_error_cm": _median_centroid_error(tools),
                "recipe": {k: recipe.get(k) for k in ("train_clouds", "steps", "balance")},
                "rules": rules,
                "table": table,
            }
    lines = [
        "# Part segmenter: choosing the training recipe on validation clouds",
        "",
        f"Validation clouds: `{val_dir}/clouds` ({len(clouds)} clouds of fresh instances, a render with its own base "
        "seed; no test cloud is used for the choice).",
        "",
        "| segmenter | training clouds | steps | categories balanced | mean IoU | mean IoU, tools | tool head/tip centroid error (cm, median) |",
        "|---|---:|---:|---|---:|---:|---:|",
    ]
    for name, row in rows.items():
        r = row["recipe"]
        err = row["tool_head_tip_centroid_error_cm"]
        lines.append(
            f"| `{name}` | {r['train_clouds']} | {r['steps']} | {'yes' if r['balance'] else 'no'} | {row['mean_iou']:.3f} | "
            f"{row['mean_iou_tools']:.3f} | {'n/a' if err is None else f'{err:.2f}'} |"
        )
    data = {"validation": f"{val_dir}/clouds", "clouds": len(clouds), "segmenters": rows}
    write_result(
        "segmenter-val",
        data,
        "\n".join(lines),
        out_dir,
        command=f"cpmlang bench segmenter --compare {' '.join(map(str, folders))} --val {val_dir}",
    )
    return data
