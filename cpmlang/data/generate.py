"""Generating demonstration datasets: plan candidates, simulate, keep successes, shard to disk.

Layout of a dataset folder::

    DIR/<task>/manifest.json         shard size, base seed and key poses (a rerun must match them)
    DIR/<task>/shard-00000.npz       candidates 0 .. shard_size-1 (kept demos + attempts table)
    DIR/<task>/shard-00001.npz       ...

``--num`` counts *simulated candidates* (the paper's "number of simulations"), rounded up to
whole shards; the kept demonstrations are the successful ones. Candidate i is fully determined
by (task, base seed, i) (:func:`cpmlang.data.experts.plan_case`), so a run killed part-way and
resumed writes the same files as an uninterrupted run: finished shards are skipped and at most
the shard in progress is lost.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from cpmlang.data.experts import expert_poses, plan_case
from cpmlang.data.shards import Demonstration, read_attempts, read_manifest, read_shard, start_or_resume, write_shard
from cpmlang.errors import CpmError
from cpmlang.files import atomic_save_npz
from cpmlang.tasks import get_task

DEFAULT_SHARD_SIZE = 20


def shard_path(task_dir: Path, shard: int) -> Path:
    return task_dir / f"shard-{shard:05d}.npz"


def simulate_shard(
    task: str, shard: int, shard_size: int, base_seed: int, task_dir: str, keyposes: int = 2
) -> tuple[int, int, int]:
    """Simulate one shard's candidates (each with the expert's ``keyposes`` key poses) and write
    the shard; returns (shard, simulated, kept)."""
    import torch

    from cpmlang.sim import make_scene
    from cpmlang.tasks import score_trajectory

    torch.set_num_threads(1)
    start = time.perf_counter()
    kept, attempts = [], []
    for index in range(shard * shard_size, (shard + 1) * shard_size):
        case = plan_case(task, index, base_seed)
        scene = make_scene(case.function_category, case.anchor_category, case.scene_seed)
        poses = expert_poses(case, scene, keyposes)
        result = score_trajectory(scene, task, poses)
        attempts.append(
            {
                "index": index,
                "function_category": case.function_category,
                "anchor_category": case.anchor_category,
                "score": result.score,
                "success": result.success,
            }
        )
        if result.success:
            kept.append((f"{task}-{index:06d}", case, scene, poses, result.score))
    write_shard(shard_path(Path(task_dir), shard), kept, attempts, keyposes)
    # Wall time is kept beside the shard for the statistics (demonstrations per minute).
    atomic_save_npz(Path(task_dir) / f".time-{shard:05d}.npz", seconds=np.array(time.perf_counter() - start))
    return shard, len(attempts), len(kept)


def _simulate_shard_args(args):
    return simulate_shard(*args)


def generate_dataset(
    task: str,
    num: int,
    out_dir: str | Path,
    workers: int = 1,
    shard_size: int = DEFAULT_SHARD_SIZE,
    base_seed: int = 0,
    progress: bool = True,
    backend: str = "local",
    ray_address: str | None = None,
    keyposes: int = 2,
) -> dict:
    """Generate (or resume) the demonstrations of ``task``; returns a summary dict.

    ``keyposes`` 3 records the expert's middle waypoint as well (:mod:`cpmlang.sim.reference_poses`)
    and scores the path through it; the manifest records it, and a dataset holds one kind.

    ``backend`` runs the shards here (``local``: ``workers`` forked processes) or as Ray tasks
    (``ray``: ``workers`` caps the tasks in flight, None for no cap; ``ray_address`` as in
    :mod:`cpmlang.parallel`). Either writes the same shards.
    """
    from tqdm import tqdm

    from cpmlang.parallel import make_executor

    get_task(task)  # an unknown task's clear error before any work
    if keyposes not in (2, 3):
        raise CpmError(f"--keyposes: the experts demonstrate 2 or 3 key poses, not {keyposes}")
    executor = make_executor(backend, workers, ray_address=ray_address, start_method="fork", max_tasks_per_child=20)
    task_dir = Path(out_dir) / task
    task_dir.mkdir(parents=True, exist_ok=True)
    manifest = {"task": task, "shard_size": shard_size, "base_seed": base_seed, "format_version": 1}
    if keyposes != 2:  # absent means 2, so the manifests written before still match
        manifest["keyposes"] = keyposes
    start_or_resume(task_dir, manifest, "dataset")
    num_shards = -(-num // shard_size)
    pending = [s for s in range(num_shards) if not shard_path(task_dir, s).exists()]
    jobs = [(task, s, shard_size, base_seed, str(task_dir.resolve()), keyposes) for s in pending]
    start = time.perf_counter()
    bar = tqdm(total=len(pending) * shard_size, desc=f"{task} candidates", unit="sim", disable=not progress, mininterval=5)
    results = executor.map_unordered(_simulate_shard_args, jobs)
    kept_now = 0
    try:
        for _, simulated, kept in results:
            kept_now += kept
            bar.update(simulated)
            bar.set_postfix(kept=kept_now)
    finally:
        bar.close()
        results.close()  # ends the pool (or cancels the Ray tasks) at once, also on an error
    return {"task": task, "shards": num_shards, "new_shards": len(pending), "seconds": time.perf_counter() - start}


def task_dirs(data_dir: str | Path) -> list[Path]:
    """The demonstration folders of a dataset folder (``DIR/<task>`` with a task manifest; the
    segmenter's ``DIR/clouds`` and other folders are not demonstrations)."""
    data_dir = Path(data_dir)
    if not data_dir.exists():
        return []
    return sorted(
        p
        for p in data_dir.iterdir()
        if (p / "manifest.json").exists() and "task" in read_manifest(p / "manifest.json", required=())
    )


def load_demonstrations(data_dir: str | Path, task: str | None = None) -> list[Demonstration]:
    """All kept demonstrations of a dataset folder (one task or every task), in index order."""
    data_dir = Path(data_dir)
    tasks = [task] if task else [p.name for p in task_dirs(data_dir)]
    demos: list[Demonstration] = []
    for name in tasks:
        for path in sorted((data_dir / name).glob("shard-*.npz")):
            demos.extend(read_shard(path)[0])
    if not demos:
        raise CpmError(f"{data_dir}: no demonstrations found; run `cpmlang data generate --task pour --out {data_dir}` first")
    return demos


def dataset_statistics(data_dir: str | Path) -> dict:
    """Per task and function category: candidates simulated, demonstrations kept, success rate."""
    data_dir = Path(data_dir)
    if not data_dir.exists():
        raise CpmError(f"{data_dir}: no such dataset folder")
    stats: dict = {}
    for task_dir in task_dirs(data_dir):
        per_category: dict[str, dict] = {}
        attempts = task_attempts(data_dir, task_dir.name)
        for category, success in zip(attempts["function_category"], attempts["success"]):
            entry = per_category.setdefault(str(category), {"simulated": 0, "kept": 0})
            entry["simulated"] += 1
            entry["kept"] += int(success)
        seconds = 0.0
        for path in sorted(task_dir.glob("shard-*.npz")):
            timing = path.parent / f".time-{path.stem.split('-')[1]}.npz"
            if timing.exists():
                seconds += float(np.load(timing)["seconds"])
        for entry in per_category.values():
            entry["success_rate"] = entry["kept"] / max(entry["simulated"], 1)
        simulated = sum(e["simulated"] for e in per_category.values())
        kept = sum(e["kept"] for e in per_category.values())
        stats[task_dir.name] = {
            "categories": per_category,
            "simulated": simulated,
            "kept": kept,
            "worker_seconds": seconds,
            "kept_per_worker_minute": kept / (seconds / 60) if seconds else None,
        }
    if not stats:
        raise CpmError(f"{data_dir}: no dataset here (expected DIR/<task>/manifest.json)")
    return stats


def task_attempts(data_dir: str | Path, task: str) -> dict[str, np.ndarray] | None:
    """Every simulated candidate of ``task`` in the dataset, shard by shard: arrays ``index``,
    ``function_category``, ``anchor_category``, ``score``, ``success``; None without that task."""
    task_dir = Path(data_dir) / task
    if not task_dir.is_dir():
        return None
    keys = ("index", "function_category", "anchor_category", "score", "success")
    parts: dict[str, list] = {key: [] for key in keys}
    for path in sorted(task_dir.glob("shard-*.npz")):
        attempts = read_attempts(path)
        for key in keys:
            parts[key].append(np.asarray(attempts[key]))
    return {key: np.concatenate(values) if values else np.zeros(0) for key, values in parts.items()}


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))
