"""Training and measuring the part segmenter, with Lightning, on the rendered object clouds.

The data is the segmenter's own cloud dataset (``cpmlang data clouds``, :mod:`cpmlang.data.clouds`):
both objects of scenes of both tasks, rendered from 1-3 cameras with depth noise and dropout.
Which clouds train and which measure:

* **train**: clouds whose instance the instance split puts in ``train`` (and ``val``), of every
  category not in ``holdout``;
* **novel instances**: clouds of instances the split puts in ``test``, of the trained categories;
* **held-out categories**: every cloud of a ``holdout`` category; the segmenter never saw one.

So a novel-category number is free of leakage only when it comes from a segmenter that held
that category out; :data:`HOLDOUT_GROUPS` are the groups the benchmark trains for that
(``cpmlang bench segmenter``). The shipped segmenter holds out nothing and its card says so.

Length (~400 lines, over the project's ~300): one training recipe end to end (arrays, the
Lightning module and its augmentations, evaluation, the card); a change to the recipe touches
all of them, and the card must describe exactly what this file trained.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from cpmlang.geometry.points import centred, resample_covering
from cpmlang.models.encoders import neighbour_graph
from cpmlang.objects.catalog import CATEGORIES, PART_NAMES
from cpmlang.perception.segmenter import (
    PartSegmenter,
    SegmenterConfig,
    save_segmenter,
    segment_object,
)

SPLICED = "spliced"  # the category of spliced training tools (cpmlang.perception.splicing)
# One segmenter per group, each group holding out one tool of safe placing and one or two
# containers of pouring (the benchmark's novel function categories). Mug and pan are in different
# groups so every segmenter still sees a handle.
HOLDOUT_GROUPS: dict[str, tuple[str, ...]] = {
    "fork-mug": ("fork", "mug"),
    "pen-pan": ("pen", "pan"),
    "scissors-wine_glass-bowl": ("scissors", "wine_glass", "bowl"),
}


def holdout_group(category: str) -> str:
    """The name of the :data:`HOLDOUT_GROUPS` group that holds ``category`` out."""
    from cpmlang.errors import CpmError

    for name, categories in HOLDOUT_GROUPS.items():
        if category in categories:
            return name
    raise CpmError(f"no segmenter holds out '{category}'; held-out groups: {', '.join(HOLDOUT_GROUPS)}")


def training_arrays(clouds, num_points: int, neighbours: int, seed: int = 0):
    """Each cloud resampled to ``num_points`` in its object frame, with its neighbour graphs.

    Returns:
        points (C, N, 3) float32, masks (C, N, P) float32, near and wide neighbour indices
        (C, N, k) int64. The graphs are computed once: the training augmentations (yaw, uniform
        scale, millimetre jitter) leave nearest neighbours (almost) unchanged.
    """
    rng = np.random.default_rng(seed)
    points, masks = [], []
    for c in range(len(clouds)):
        cloud, mask = clouds.cloud(c)
        chosen = resample_covering(len(cloud), num_points, rng)
        subset = cloud[chosen]
        points.append(centred(subset, subset.mean(axis=0)))
        masks.append(mask[chosen])
    points = torch.from_numpy(np.stack(points))
    return (points, torch.from_numpy(np.stack(masks).astype(np.float32)), *neighbour_graphs(points, neighbours))


def neighbour_graphs(points: torch.Tensor, neighbours: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The near and dilated neighbour indices (C, N, k) of clouds (C, N, 3), 64 clouds at a time."""
    near, wide = [], []
    with torch.no_grad():
        for start in range(0, len(points), 64):
            block = points[start : start + 64]
            near.append(neighbour_graph(block, neighbours))
            wide.append(neighbour_graph(block, neighbours, dilation=2))
    return torch.cat(near), torch.cat(wide)


def evaluate_segmenter(model: PartSegmenter, clouds, categories: tuple[str, ...] | None = None, **rules) -> dict:
    """IoU, centroid error and misses per category and part, on full clouds, as ``run`` segments
    (``rules``: :func:`~cpmlang.perception.segmenter.segment_object`'s post-processing options).

    Returns:
        ``{category: {part: {"iou", "centroid_error_cm" (median over clouds), "missed" (clouds
        with the part whose prediction has no point of it), "clouds"}}}`` for the parts each
        category defines.
    """
    inter: dict = defaultdict(float)
    union: dict = defaultdict(float)
    errors: dict = defaultdict(list)
    missed: dict = defaultdict(int)
    counted: dict = defaultdict(int)
    for c in range(len(clouds)):
        category = str(clouds.categories[c])
        if categories is not None and category not in categories:
            continue
        points, truth = clouds.cloud(c)
        prediction = segment_object(model, points, **rules)
        for j, part in enumerate(PART_NAMES):
            if part not in CATEGORIES[category].parts or not truth[:, j].any():
                continue
            key = (category, part)
            counted[key] += 1
            predicted = (
                prediction.masks[:, prediction.part_names.index(part)]
                if part in prediction.part_names
                else np.zeros(len(points), bool)
            )
            inter[key] += np.logical_and(predicted, truth[:, j]).sum()
            union[key] += np.logical_or(predicted, truth[:, j]).sum()
            if predicted.any():
                errors[key].append(100 * np.linalg.norm(points[predicted].mean(0) - points[truth[:, j]].mean(0)))
            else:
                missed[key] += 1
    table: dict = defaultdict(dict)
    for (category, part), count in sorted(counted.items()):
        key = (category, part)
        table[category][part] = {
            "iou": float(inter[key] / union[key]) if union[key] else None,
            "centroid_error_cm": float(np.median(errors[key])) if errors[key] else None,
            "missed": int(missed[key]),
            "clouds": int(count),
        }
    return dict(table)


def mean_iou(table: dict) -> float | None:
    """Mean over categories and parts of an :func:`evaluate_segmenter` table."""
    values = [entry["iou"] for parts in table.values() for entry in parts.values() if entry["iou"] is not None]
    return float(np.mean(values)) if values else None


def segmentation_milliseconds(model: PartSegmenter, clouds, count: int = 20) -> float:
    """Median ms to segment one object (the full ``segment_object`` path) on one thread."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        times = []
        for c in range(min(count, len(clouds))):
            points, _ = clouds.cloud(c)
            start = time.perf_counter()
            segment_object(model, points)
            times.append(1000 * (time.perf_counter() - start))
    finally:
        torch.set_num_threads(threads)
    return float(np.median(times))


def train_segmenter(
    data_dir: str = "data",
    out_dir: str | Path | None = None,
    holdout: tuple[str, ...] = (),
    max_steps: int = 1500,
    max_time_minutes: float | None = 30.0,
    batch_size: int = 16,
    config: SegmenterConfig | None = None,
    seed: int = 0,
    progress: bool = True,
    evaluate: bool = True,
    balance: bool = True,
    anisotropic_scale: tuple[float, float] | None = None,
    splice: float = 0.0,
    extra_clouds: str | Path | None = None,
) -> dict:
    """Train, evaluate and export the segmenter; returns the card's numbers.

    Args:
        holdout: categories withheld from training entirely (their IoU is the card's
            "held-out categories" figure).
        max_steps: the budget, in optimiser steps; ``max_time_minutes`` is only a safety net
            (the card reports when it stopped the run).
        balance: draw every category equally often (chosen on validation clouds over uniform
            drawing, ``results/segmenter-val.md``).
        anisotropic_scale: ``(low, high)``: stretch each training cloud's x, y and z by factors
            drawn independently from [low, high] (after the random yaw), so training sees
            proportions no training category has; None (the default): the uniform scale only.
            Recorded in ``metrics.json`` and the card (it changes training, not the network).
        splice: the share, in [0, 1), of tool draws that are spliced tools, one tool's head on
            another category's body (:mod:`cpmlang.perception.splicing`; as many are made as
            there are training tool clouds); 0 (the default): none. Recorded like
            ``anisotropic_scale``.
        extra_clouds: a second cloud set (``DIR/clouds``) whose clouds of categories
            ``data_dir`` lacks join the training set, test and held-out rules alike: the
            segmenter-only tools of ``cpmlang data clouds --function-categories spatula ladle``.
    """
    import lightning as L

    from cpmlang.data.clouds import CloudSet, load_clouds
    from cpmlang.errors import CpmError
    from cpmlang.perception.segmenter import DEFAULT_DIRECTORY
    from cpmlang.training import build_trainer

    unknown = [c for c in holdout if c not in CATEGORIES]
    if unknown:
        raise CpmError(f"--holdout: unknown category '{unknown[0]}'; known: {', '.join(CATEGORIES)}")
    config = config or SegmenterConfig()
    if anisotropic_scale is not None:
        low, high = (float(v) for v in anisotropic_scale)
        if not 0.0 < low <= high:
            raise CpmError(f"anisotropic_scale must be (low, high) with 0 < low <= high, got {anisotropic_scale}")
        anisotropic_scale = (low, high)
    L.seed_everything(seed, verbose=False)
    clouds = load_clouds(data_dir)
    extra_categories: list[str] = []
    if extra_clouds:
        try:
            extra = load_clouds(extra_clouds)
        except CpmError:  # its message would give the command for the main set's clouds
            raise CpmError(
                f"{extra_clouds}/clouds: no extra clouds; render the wide-headed tools with `cpmlang data clouds --num 800 "
                f"--seed 21 --function-categories spatula ladle --out {extra_clouds}`"
            ) from None
        new = ~np.isin(extra.categories, clouds.categories) & ~np.isin(extra.categories, list(holdout))
        if not new.any():
            raise CpmError(f"{extra_clouds}/clouds: no cloud of a category that {data_dir}/clouds lacks (or not held out)")
        extra_categories = sorted(set(extra.categories[new].tolist()))
        clouds = CloudSet.join([clouds, extra.select(new)])
    held = np.isin(clouds.categories, list(holdout))
    train = clouds.select((clouds.parts != "test") & ~held)
    test_seen = clouds.select((clouds.parts == "test") & ~held)
    test_held = clouds.select(held)
    if not len(train):
        raise CpmError(f"{data_dir}/clouds: no training clouds left after holding out {', '.join(holdout)}")
    if not 0.0 <= splice < 1.0:
        raise CpmError(f"splice must be a share in [0, 1), got {splice}")
    arrays = training_arrays(train, config.num_points, config.neighbours, seed)
    categories = np.asarray(train.categories).astype(str)
    tools = [c for c in sorted(set(categories)) if CATEGORIES[c].kind == "tool"]
    if splice > 0:
        arrays, categories = _with_spliced_tools(arrays, categories, config.neighbours, seed)
    dataset = torch.utils.data.TensorDataset(*arrays)
    if balance:
        # Every category equally often: tools are a quarter of the clouds, nine categories of
        # them, and their head and tip are what the default sampling under-trains. Spliced
        # tools together are drawn `splice` of the tool draws.
        counts = {c: int((categories == c).sum()) for c in set(categories)}
        share = {c: 1.0 for c in counts}
        if splice > 0:
            share[SPLICED] = splice * len(tools) / (1.0 - splice)
        weights = torch.tensor([share[c] / counts[c] for c in categories], dtype=torch.float64)
        generator = torch.Generator().manual_seed(seed)
        sampler = torch.utils.data.WeightedRandomSampler(weights, num_samples=len(dataset), replacement=True, generator=generator)
        loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, sampler=sampler, drop_last=len(dataset) > batch_size)
    else:
        loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=True, drop_last=len(dataset) > batch_size)
    model = SegmenterModule(config, part_pos_weight(arrays[1].numpy()), anisotropic_scale)
    trainer = build_trainer(
        max_steps=max_steps,
        max_time={"minutes": max_time_minutes} if max_time_minutes else None,
        progress=progress,
        enable_checkpointing=False,
        gradient_clip_val=1.0,
    )
    start = time.perf_counter()
    trainer.fit(model, loader)
    seconds = time.perf_counter() - start
    network = model.network.cpu().eval()  # evaluated and exported on the CPU whatever it was trained on
    result = {
        "train_clouds": len(train),
        "steps": int(trainer.global_step),
        "max_steps": max_steps,
        "clock_cap_bound": int(trainer.global_step) < max_steps,
        "seconds": seconds,
        "holdout": list(holdout),
        "balance": balance,
        "anisotropic_scale": list(anisotropic_scale) if anisotropic_scale else None,
        "splice": splice,
        "spliced_clouds": int((categories == SPLICED).sum()),
        "extra_clouds": str(extra_clouds) if extra_clouds else None,
        "extra_categories": extra_categories,
        "loss_curve": model.loss_curve,
        "config": {k: list(v) if isinstance(v, tuple) else v for k, v in config.__dict__.items()},
    }
    if evaluate:
        seen = evaluate_segmenter(network, test_seen)
        held_table = evaluate_segmenter(network, test_held, tuple(holdout)) if len(test_held) else {}
        result.update(
            novel_instances=seen,
            held_out_categories=held_table,
            mean_iou_seen=mean_iou(seen),
            mean_iou_holdout=mean_iou(held_table),
            ms_per_object=segmentation_milliseconds(network, test_seen if len(test_seen) else train),
            test_clouds={"novel_instances": len(test_seen), "held_out_categories": len(test_held)},
        )
    out = Path(out_dir or DEFAULT_DIRECTORY)
    save_segmenter(network, out, _card(result, data_dir))
    from cpmlang.files import atomic_write_text

    atomic_write_text(out / "metrics.json", json.dumps(result, indent=1))
    return result


def _with_spliced_tools(arrays, categories: np.ndarray, neighbours: int, seed: int):
    """The training arrays and categories with as many spliced tools (category :data:`SPLICED`)
    as there are tool clouds among them."""
    from cpmlang.errors import CpmError
    from cpmlang.perception.splicing import splice_tools

    points, masks = arrays[0], arrays[1]
    count = sum(CATEGORIES[c].kind == "tool" for c in categories)
    spliced, spliced_masks = splice_tools(points.numpy(), masks.numpy(), categories, count, np.random.default_rng(seed + 1))
    if not len(spliced):
        raise CpmError("splice: the training clouds need tools of at least two categories")
    spliced = torch.from_numpy(spliced)
    near, wide = neighbour_graphs(spliced, neighbours)
    joined = (
        torch.cat([points, spliced]),
        torch.cat([masks, torch.from_numpy(spliced_masks)]),
        torch.cat([arrays[2], near]),
        torch.cat([arrays[3], wide]),
    )
    return joined, np.concatenate([categories, np.full(len(spliced), SPLICED)])


def _card(result: dict, data_dir: str) -> str:
    from cpmlang.provenance import provenance

    meta = provenance()
    held = ", ".join(result["holdout"]) or "none"
    cap = " (the clock cap stopped it)" if result["clock_cap_bound"] else ""
    lines = [
        "# Part segmenter (g_phi)",
        "",
        "EdgeConv per-point multi-label part segmentation over "
        f"{', '.join(PART_NAMES)} (`cpmlang/perception/segmenter.py`), trained on cpmlang's rendered partial "
        f"clouds ({result['train_clouds']} clouds of `{data_dir}/clouds`, instance split train and val; "
        f"categories held out: {held}; {'every category drawn equally often' if result.get('balance') else 'clouds drawn uniformly'}), "
        f"{result['steps']} of {result['max_steps']} steps in "
        f"{result['seconds'] / 60:.1f} min{cap}.",
        "",
    ]
    options = _recipe_options(result)
    if options:
        lines += ["Recipe options (issue 14): " + "; ".join(options) + ".", ""]
    if result.get("loss_curve"):
        shown = [(step, loss) for step, loss in result["loss_curve"] if step % 500 == 0 or step == result["loss_curve"][-1][0]]
        lines += ["Training loss (mean over 100 steps): " + ", ".join(f"{loss:.4f} at {step}" for step, loss in shown) + ".", ""]
    if "mean_iou_seen" in result:

        def fmt(value, pattern):
            return pattern.format(value) if value is not None else "n/a"

        lines += [
            f"Mean IoU on novel instances of the trained categories: {fmt(result['mean_iou_seen'], '{:.3f}')}"
            + (
                f"; on the held-out categories: {fmt(result['mean_iou_holdout'], '{:.3f}')}"
                if result["holdout"]
                else " (no category held out: numbers on categories it never saw come from the benchmark's held-out "
                "segmenters, `results/segmenter.md`)"
            )
            + f". Segmenting one object: {result['ms_per_object']:.0f} ms (median, one thread).",
            "",
            "| setting | category | part | IoU | centroid error (cm, median) | clouds | part not found |",
            "|---|---|---|---:|---:|---:|---:|",
        ]
        for setting, table in (
            ("novel instance", result["novel_instances"]),
            ("held-out category", result["held_out_categories"]),
        ):
            for category, parts in sorted(table.items()):
                for part, entry in parts.items():
                    lines.append(
                        f"| {setting} | {category} | {part} | {fmt(entry['iou'], '{:.3f}')} | "
                        f"{fmt(entry['centroid_error_cm'], '{:.2f}')} | {entry['clouds']} | {entry['missed']} |"
                    )
    lines += ["", f"Command: `{meta['command']}` at commit `{meta['commit']}`, {meta['date']}."]
    return "\n".join(lines) + "\n"


def _recipe_options(result: dict) -> list[str]:
    """The non-default recipe options of a training ``result``, in words (empty for the default)."""
    config, options = result.get("config", {}), []
    if config.get("frame", "centroid") != "centroid":
        options.append(f"input frame {config['frame']} (principal horizontal axis as x, random sign flips in training)")
    if config.get("point_features"):
        options.append("point features " + ", ".join(config["point_features"]))
    if config.get("global_dropout"):
        options.append(f"dropout {config['global_dropout']} on the global feature")
    if result.get("anisotropic_scale"):
        low, high = result["anisotropic_scale"]
        options.append(f"anisotropic scale {low}-{high} per axis")
    if result.get("splice"):
        options.append(
            f"spliced tools (one tool's head on another category's body) {result['splice']:.0%} of the tool draws "
            f"({result['spliced_clouds']} made)"
        )
    if result.get("extra_categories"):
        options.append(f"clouds of {', '.join(result['extra_categories'])} added from {result['extra_clouds']}")
    return options


def _lightning_module():
    import lightning as L

    class _SegmenterModule(L.LightningModule):
        """Binary cross-entropy per point and part, positives weighted per part; AdamW, cosine decay.

        * ``pos_weight``: a part's positive points weigh sqrt(negatives / positives) over the
          training masks (capped at 10), so a tip covering 3% of a tool's points is not learnt
          as "never";
        * augmentations on top of the rendered ones (partial views, depth noise, dropout): a
          random yaw about the vertical (objects stand or lie at any yaw; up stays up, as in the
          input frame), a uniform scale of 0.85-1.15 and 1 mm of jitter; with
          ``anisotropic_scale`` (low, high) also a stretch of x, y and z by independent factors
          in [low, high], after which the neighbour graphs are rebuilt (a stretch changes them).
        """

        def __init__(
            self,
            config: SegmenterConfig,
            pos_weight: torch.Tensor | None = None,
            anisotropic_scale: tuple[float, float] | None = None,
        ):
            super().__init__()
            self.network = PartSegmenter(config)
            self.anisotropic_scale = anisotropic_scale
            self.loss_curve: list[tuple[int, float]] = []  # (step, mean loss of the last 100 steps)
            self._recent: list[float] = []
            self.register_buffer("pos_weight", pos_weight if pos_weight is not None else torch.ones(len(config.part_names)))

        def training_step(self, batch, _):
            points, masks, near, wide = batch
            angle = torch.rand(points.shape[0], device=points.device) * (2 * np.pi)
            cos, sin = torch.cos(angle)[:, None], torch.sin(angle)[:, None]
            x, y = points[..., 0], points[..., 1]
            points = torch.stack([cos * x - sin * y, sin * x + cos * y, points[..., 2]], dim=-1)
            scale = 0.85 + 0.3 * torch.rand(points.shape[0], 1, 1, device=points.device)
            graphs = (near, wide)
            if self.anisotropic_scale is not None:
                low, high = self.anisotropic_scale
                points = points * (low + (high - low) * torch.rand(points.shape[0], 1, 3, device=points.device))
                graphs = None  # rebuilt on the stretched cloud
            points = points * scale + 0.001 * torch.randn_like(points)
            logits = self.network(points, graphs)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, masks, pos_weight=self.pos_weight)
            self.log("train_loss", loss, prog_bar=True)
            self._recent.append(float(loss.detach()))
            if len(self._recent) == 100:
                self.loss_curve.append((int(self.global_step) + 1, float(np.mean(self._recent))))
                self._recent = []
            return loss

        def configure_optimizers(self):
            optimizer = torch.optim.AdamW(self.parameters(), lr=2e-3, weight_decay=1e-4)
            total = max(1, self.trainer.max_steps if self.trainer.max_steps > 0 else 1000)
            schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=2e-3, total_steps=total, pct_start=0.05)
            return {"optimizer": optimizer, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}

    return _SegmenterModule


def SegmenterModule(  # noqa: N802 - a factory that reads like the class
    config: SegmenterConfig, pos_weight: torch.Tensor | None = None, anisotropic_scale: tuple[float, float] | None = None
):
    """The Lightning module (built lazily so importing this file does not import Lightning)."""
    return _lightning_module()(config, pos_weight, anisotropic_scale)


def part_pos_weight(masks: np.ndarray, cap: float = 10.0) -> torch.Tensor:
    """Per-part positive weight sqrt(negatives / positives) over masks (C, N, P), in [1, cap]."""
    positives = masks.reshape(-1, masks.shape[-1]).sum(axis=0).astype(np.float64)
    negatives = masks.shape[0] * masks.shape[1] - positives
    ratio = np.sqrt(negatives / np.maximum(positives, 1.0))
    return torch.from_numpy(np.clip(ratio, 1.0, cap).astype(np.float32))
