"""``cpmlang train primitive NAME``: train one primitive diffusion model and export it."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from cpmlang.cli.arguments import positive_int, seed_int


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``train`` (with its ``primitive`` subcommand)."""
    train = subparsers.add_parser("train", help="train models (primitive diffusion models)")
    train_sub = train.add_subparsers(dest="train_command", metavar="WHAT")
    train.set_defaults(func=lambda args: train.print_help() or 0)

    p = train_sub.add_parser(
        "primitive",
        help="train one primitive with Lightning and register it in your own primitives folder",
        description="Train the primitive diffusion model of one relation on "
        "DATA/examples/NAME.npz and export spec.yaml, model.safetensors, config.json and README.md "
        "where the registry finds it: by default $CPMLANG_HOME/primitives/NAME (~/.local/share/cpmlang/primitives/NAME), "
        "which the registry searches before the shipped primitives, so the new model is used from then on. "
        "The shipped primitives/NAME is never replaced without --force.",
    )
    p.add_argument("name", metavar="NAME", help="the primitive (relation), e.g. align")
    p.add_argument("--data", default="data", metavar="DIR", help="data directory (default: data)")
    p.add_argument(
        "--config",
        default=None,
        metavar="small|paper|tiny|FILE",
        help="model preset or YAML/JSON file (default: the primitive's spec.yaml, else small)",
    )
    p.add_argument(
        "--split",
        default="instance",
        metavar="instance|category:NAME",
        help="demonstration split (default: instance)",
    )
    stop = p.add_mutually_exclusive_group()
    stop.add_argument("--max-epochs", type=positive_int, default=None, metavar="N")
    stop.add_argument("--max-steps", type=positive_int, default=None, metavar="N")
    stop.add_argument("--max-time", default=None, metavar="T", help="DD:HH:MM:SS, or minutes (e.g. 10), or 90s/10m/2h")
    p.add_argument("--devices", type=positive_int, default=1, metavar="N", help="processes (CPU) or GPUs per node (default 1)")
    p.add_argument("--strategy", default="auto", help="Lightning strategy, e.g. ddp (default auto)")
    p.add_argument(
        "--accelerator",
        default=None,
        metavar="cpu|gpu|auto",
        help="Lightning accelerator (default: $CPMLANG_ACCELERATOR, else cpu)",
    )
    p.add_argument(
        "--num-nodes", type=positive_int, default=1, metavar="N", help="machines in a multi-node DDP run (default 1; see README)"
    )
    p.add_argument("--threads", type=positive_int, default=None, metavar="N", help="torch threads per process")
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoints/last.ckpt")
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="export folder, named NAME to be found by the registry (default: your own primitives folder, see above)",
    )
    p.add_argument("--force", action="store_true", help="allow replacing the shipped primitives/NAME")
    p.add_argument(
        "--keyposes",
        type=int,
        choices=[2],
        default=None,
        help="2: a two-pose model from the start and end of examples with more (default: the examples' own "
        "number; N-pose examples train the N-pose model, exported to the sub-folder keyposes-N)",
    )
    p.add_argument("--run-dir", default=None, metavar="DIR", help="logs and checkpoints (default: runs/NAME-SPLIT)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_train_primitive)

    seg = train_sub.add_parser(
        "segmenter",
        help="train the learned part segmenter g_phi on the rendered object clouds",
        description="Train the per-point part segmenter on DATA/clouds (render them first with `cpmlang data clouds`) "
        "and export weights/segmenter/ (model.safetensors, config.json, metrics.json and a model card with IoU and "
        "part-centroid errors on novel instances and on the held-out categories).",
    )
    seg.add_argument("--data", default="data", metavar="DIR")
    seg.add_argument("--holdout", default="", help="categories withheld from training, comma-separated (default: none)")
    seg.add_argument("--max-steps", type=positive_int, default=1500, help="optimiser steps (the budget; default 1500)")
    seg.add_argument("--max-time", type=float, default=30.0, help="minutes: a safety net, reported in the card when it binds")
    seg.add_argument("--seed", type=seed_int, default=0)
    seg.add_argument("--no-balance", action="store_true", help="draw clouds uniformly instead of every category equally often")
    seg.add_argument("--threads", type=positive_int, default=None)
    recipe = seg.add_argument_group("recipe options for unseen categories (results/segmenter-val-heldout.md; all off by default)")
    recipe.add_argument(
        "--frame",
        choices=("centroid", "pca"),
        default="centroid",
        help="input frame: world axes, or the principal horizontal axis as x",
    )
    recipe.add_argument(
        "--point-features", nargs="+", default=[], metavar="NAME", help="per-point inputs beside xyz: axial, height, shape"
    )
    recipe.add_argument(
        "--global-dropout", type=float, default=0.0, metavar="P", help="dropout on the global feature in training"
    )
    recipe.add_argument(
        "--anisotropic-scale",
        type=float,
        nargs=2,
        default=None,
        metavar=("LOW", "HIGH"),
        help="stretch x, y, z by factors in [LOW, HIGH]",
    )
    recipe.add_argument(
        "--splice",
        type=float,
        default=0.0,
        metavar="P",
        help="share of tool draws that are spliced tools, one tool's head on another category's body",
    )
    recipe.add_argument(
        "--extra-clouds",
        default=None,
        metavar="DIR",
        help="add DIR/clouds' clouds of categories DATA lacks (`cpmlang data clouds --function-categories spatula ladle`)",
    )
    seg.add_argument("--out", default=None, metavar="DIR", help="export directory (default weights/segmenter)")
    seg.add_argument("--force", action="store_true", help="allow replacing the shipped weights/segmenter")
    seg.add_argument("--no-progress", action="store_true")
    seg.set_defaults(func=run_train_segmenter)


def run_train_segmenter(args: argparse.Namespace) -> int:
    """``cpmlang train segmenter``."""
    import torch

    from cpmlang.errors import CpmError
    from cpmlang.perception.segmenter import DEFAULT_DIRECTORY, SegmenterConfig
    from cpmlang.perception.training import train_segmenter
    from cpmlang.training import quiet_lightning

    if args.max_steps < 1:
        raise CpmError(f"--max-steps must be at least 1, got {args.max_steps}")
    out = Path(args.out) if args.out else DEFAULT_DIRECTORY
    if out.resolve() == DEFAULT_DIRECTORY.resolve() and (out / "model.safetensors").exists() and not args.force:
        raise CpmError(f"{out}: would replace the shipped segmenter; pass --out DIR, or --force to retrain it")
    if args.threads:
        torch.set_num_threads(args.threads)
    quiet_lightning()
    holdout = tuple(c for c in args.holdout.split(",") if c)
    options = {"frame": args.frame, "point_features": list(args.point_features), "global_dropout": args.global_dropout}
    config = SegmenterConfig.from_dict(options, "the recipe options (--frame, --point-features, --global-dropout)")
    result = train_segmenter(
        args.data,
        out,
        holdout,
        args.max_steps,
        args.max_time,
        seed=args.seed,
        progress=not args.no_progress,
        balance=not args.no_balance,
        config=config,
        anisotropic_scale=args.anisotropic_scale,
        splice=args.splice,
        extra_clouds=args.extra_clouds,
    )

    def fmt(value):
        return f"{value:.3f}" if value is not None else "n/a"

    print(
        f"segmenter: {result['steps']} steps in {result['seconds'] / 60:.1f} min; mean IoU on novel instances "
        f"{fmt(result['mean_iou_seen'])}, on held-out categories ({', '.join(holdout) or 'none'}) {fmt(result['mean_iou_holdout'])}"
    )
    print(f"exported {out}")
    return 0


def run_train_primitive(args: argparse.Namespace) -> int:
    from cpmlang.models.train import parse_max_time, train_primitive

    max_time = parse_max_time(args.max_time)  # fail on a bad value before loading anything
    command = "cpmlang " + shlex.join(sys.argv[1:]) if sys.argv[1:] else None
    result = train_primitive(
        args.name,
        data_dir=args.data,
        config=args.config,
        split=args.split,
        max_epochs=args.max_epochs,
        max_steps=args.max_steps,
        max_time=max_time,
        devices=args.devices,
        strategy=args.strategy,
        accelerator=args.accelerator,
        num_nodes=args.num_nodes,
        resume=args.resume,
        out_dir=args.out,
        run_dir=args.run_dir,
        threads=args.threads,
        progress=not args.no_progress,
        command=command,
        force=args.force,
        keyposes=args.keyposes,
    )
    if result.is_global_zero:
        val = f"{result.best_val_loss:.4f}" if result.best_val_loss is not None else "n/a"
        print(
            f"trained {result.relation}: {result.steps} steps, {result.epochs} epochs in "
            f"{result.seconds:.0f} s ({result.samples_per_second:.0f} samples/s), best val_loss {val}"
        )
        print(f"exported {result.weights_path}")
        print(f"logs and checkpoints in {result.run_dir}")
        print(_where_the_registry_finds(result.out_dir, args.name))
    return 0


def _where_the_registry_finds(out: Path, name: str) -> str:
    """One line: whether `cpmlang run` now uses the new model, and how to use it if not."""
    from cpmlang.registry import Registry

    try:
        found = Registry.discover().get(name)
    except Exception:  # a broken registry elsewhere must not hide the export
        found = None
    if found is not None and found.directory.resolve() == Path(out).resolve():
        return (
            f"the registry now uses it for '{name}' ({found.origin}); `cpmlang primitives` lists where each primitive comes from"
        )
    if Path(out).name != name:
        return f"note: the registry finds a primitive only in a folder named after it ({name}/); rename {out} to use it"
    return f"to use it: CPMLANG_PRIMITIVES={Path(out).parent} cpmlang run ..."
