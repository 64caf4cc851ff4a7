"""Training the part segmenter with Lightning on cpmlang's rendered partial clouds.

Every demonstration contributes two clouds (F and A) with their rendered part masks. The split
is the dataset's ``instance`` split (novel instances are the "seen categories" test), and
``holdout`` categories are withheld from training entirely: their IoU in the model card is the
segmenter's generalisation to categories it never saw.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from cpmlang.objects.catalog import CATEGORIES, PART_NAMES
from cpmlang.perception.segmenter import PartSegmenter, SegmenterConfig, object_frame, save_segmenter

DEFAULT_HOLDOUT = ("wine_glass", "pen")


def _clouds(demos, num_points: int, seed: int = 0):
    """Stack each demo's F and A clouds, resampled to ``num_points``: (points, masks, categories)."""
    rng = np.random.default_rng(seed)
    points, masks, categories = [], [], []
    for demo in demos:
        for cloud, mask, category in (
            (demo.function_points, demo.function_masks, demo.function_category),
            (demo.anchor_points, demo.anchor_masks, demo.anchor_category),
        ):
            chosen = rng.choice(len(cloud), num_points, replace=len(cloud) < num_points)
            points.append(object_frame(cloud[chosen]))
            masks.append(mask[chosen])
            categories.append(category)
    return np.stack(points), np.stack(masks).astype(np.float32), np.array(categories)


def intersection_over_union(model: PartSegmenter, points, masks, categories) -> dict[str, dict[str, float]]:
    """IoU per category and part (parts the category defines), over a set of clouds."""
    model.eval()
    with torch.no_grad():
        predicted = torch.sigmoid(model(torch.from_numpy(points))).numpy() > 0.5
    truth = masks > 0.5
    table: dict[str, dict[str, float]] = defaultdict(dict)
    for category in sorted(set(categories)):
        rows = categories == category
        for j, part in enumerate(PART_NAMES):
            if part not in CATEGORIES[category].parts:
                continue
            inter = np.logical_and(predicted[rows, :, j], truth[rows, :, j]).sum()
            union = np.logical_or(predicted[rows, :, j], truth[rows, :, j]).sum()
            if union:
                table[category][part] = float(inter / union)
    return dict(table)


def train_segmenter(
    data_dir: str = "data",
    out_dir: str | Path | None = None,
    holdout: tuple[str, ...] = DEFAULT_HOLDOUT,
    max_steps: int = 1500,
    max_time_minutes: float | None = 10.0,
    batch_size: int = 16,
    config: SegmenterConfig | None = None,
    seed: int = 0,
    progress: bool = True,
) -> dict:
    """Train, evaluate and export the segmenter; returns the card's numbers."""
    import lightning as L

    from cpmlang.data.generate import load_demonstrations
    from cpmlang.data.splits import load_split
    from cpmlang.models.train import trainer_accelerator
    from cpmlang.perception.segmenter import DEFAULT_DIRECTORY

    config = config or SegmenterConfig()
    L.seed_everything(seed, verbose=False)
    demos = load_demonstrations(data_dir)
    split = load_split(data_dir, "instance")
    test_ids = set(split["test"])

    def is_holdout(demo):
        return demo.function_category in holdout or demo.anchor_category in holdout

    train = [d for d in demos if d.demo_id not in test_ids and not is_holdout(d)]
    test_seen = [d for d in demos if d.demo_id in test_ids and not is_holdout(d)]
    test_holdout = [d for d in demos if is_holdout(d)]
    points, masks, _ = _clouds(train, config.num_points, seed)
    dataset = torch.utils.data.TensorDataset(torch.from_numpy(points), torch.from_numpy(masks))
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=True, drop_last=len(dataset) > batch_size)
    model = SegmenterModule(config, part_pos_weight(masks))
    trainer = L.Trainer(
        accelerator=trainer_accelerator(),
        max_steps=max_steps,
        max_time={"minutes": max_time_minutes} if max_time_minutes else None,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=progress,
        enable_model_summary=False,
        gradient_clip_val=1.0,
    )
    start = time.perf_counter()
    trainer.fit(model, loader)
    seconds = time.perf_counter() - start
    model.cpu()  # evaluated and exported on the CPU whatever it was trained on

    def mean_iou(table):
        values = [v for parts in table.values() for v in parts.values()]
        return float(np.mean(values)) if values else None

    # Held-out clouds of the held-out categories only (their partner object may be seen).
    seen_table = intersection_over_union(model.network, *_clouds(test_seen, config.num_points, seed + 1)) if test_seen else {}
    held_points, held_masks, held_categories = _clouds(test_holdout, config.num_points, seed + 2) if test_holdout else (None, None, None)
    holdout_table = {}
    if held_points is not None:
        rows = np.isin(held_categories, holdout)
        holdout_table = intersection_over_union(model.network, held_points[rows], held_masks[rows], held_categories[rows])
    result = {
        "train_clouds": len(dataset),
        "steps": int(trainer.global_step),
        "seconds": seconds,
        "holdout": list(holdout),
        "iou_seen": seen_table,
        "iou_holdout": holdout_table,
        "mean_iou_seen": mean_iou(seen_table),
        "mean_iou_holdout": mean_iou(holdout_table),
    }
    save_segmenter(model.network, out_dir or DEFAULT_DIRECTORY, _card(result, data_dir))
    return result


def _card(result: dict, data_dir: str) -> str:
    from cpmlang.bench.report import provenance

    meta = provenance()
    lines = [
        "# Part segmenter (g_phi)",
        "",
        "PointNet-style per-point multi-label part segmentation over "
        f"{', '.join(PART_NAMES)}, trained on cpmlang's rendered partial clouds "
        f"({result['train_clouds']} clouds from `{data_dir}`, instance split train, held-out categories "
        f"{', '.join(result['holdout']) or 'none'} withheld), {result['steps']} steps in {result['seconds'] / 60:.1f} min.",
        "",
        f"Mean IoU, novel instances of seen categories: {result['mean_iou_seen'] or float('nan'):.3f}; "
        f"categories never seen in training: {result['mean_iou_holdout'] or float('nan'):.3f}.",
        "",
        "| setting | category | part | IoU |",
        "|---|---|---|---:|",
    ]
    for setting, table in (("seen", result["iou_seen"]), ("held out", result["iou_holdout"])):
        for category, parts in sorted(table.items()):
            for part, value in parts.items():
                lines.append(f"| {setting} | {category} | {part} | {value:.3f} |")
    lines += ["", f"Command: `{meta['command']}` at commit `{meta['commit']}`, {meta['date']}."]
    return "\n".join(lines) + "\n"


def _lightning_module():
    import lightning as L

    class _SegmenterModule(L.LightningModule):
        """Binary cross-entropy per point and part, positives weighted per part; Adam.

        Two things the first shipped segmenter lacked (it found most tools' tips on no point at
        all, and a required ``touch(tip(F), ...)`` then cannot run):

        * ``pos_weight``: a part's positive points weigh sqrt(negatives / positives) over the
          training masks (capped at 10), so a tip covering 3% of a tool's points is not learnt
          as "never";
        * yaw augmentation: every training cloud is turned about the vertical by a random
          angle (objects lie on the table at any yaw; up stays up, as in the input frame).
        """

        def __init__(self, config: SegmenterConfig, pos_weight: torch.Tensor | None = None):
            super().__init__()
            self.network = PartSegmenter(config)
            self.register_buffer("pos_weight", pos_weight if pos_weight is not None else torch.ones(len(config.part_names)))

        def training_step(self, batch, _):
            points, masks = batch
            angle = torch.rand(points.shape[0], device=points.device) * (2 * np.pi)
            cos, sin = torch.cos(angle)[:, None], torch.sin(angle)[:, None]
            x, y = points[..., 0], points[..., 1]
            points = torch.stack([cos * x - sin * y, sin * x + cos * y, points[..., 2]], dim=-1)
            loss = torch.nn.functional.binary_cross_entropy_with_logits(self.network(points), masks, pos_weight=self.pos_weight)
            self.log("train_loss", loss, prog_bar=True)
            return loss

        def configure_optimizers(self):
            return torch.optim.Adam(self.parameters(), lr=1e-3)

    return _SegmenterModule


def SegmenterModule(config: SegmenterConfig, pos_weight: torch.Tensor | None = None):  # noqa: N802 - a factory that reads like the class
    """The Lightning module (built lazily so importing this file does not import Lightning)."""
    return _lightning_module()(config, pos_weight)


def part_pos_weight(masks: np.ndarray, cap: float = 10.0) -> torch.Tensor:
    """Per-part positive weight sqrt(negatives / positives) over masks (C, N, P), in [1, cap]."""
    positives = masks.reshape(-1, masks.shape[-1]).sum(axis=0).astype(np.float64)
    negatives = masks.shape[0] * masks.shape[1] - positives
    ratio = np.sqrt(negatives / np.maximum(positives, 1.0))
    return torch.from_numpy(np.clip(ratio, 1.0, cap).astype(np.float32))
