"""Part-labelled object clouds for training and measuring the part segmenter.

The segmenter needs many views of many instances of every category, not demonstrations: a cloud
costs one render (~0.1 s) where a pour demonstration costs a simulation (~2 s). So the
segmenter's data is its own dataset of rendered scenes, in the layout of the demonstrations::

    DIR/clouds/manifest.json      shard size and base seed (a rerun must match them)
    DIR/clouds/shard-00000.npz    scenes 0 .. shard_size-1: both objects' clouds

Scene i is fully determined by (base seed, i) (:func:`plan_view`): a task, a function and an
anchor category of that task, a scene seed, 1-3 cameras (partial views: one camera sees one
side), depth noise of 0-4 mm and 0-30% point dropout, the perturbations a real depth camera
adds. A killed run resumes: finished shards are skipped.

The scene seeds are drawn from a range the demonstrations never use (:data:`SEED_OFFSET`), so
the segmenter never sees the benchmark's test instances; :func:`instance_part` assigns each
object instance (category and generator seed) to train, val or test by the same hash as the
demonstration splits (:mod:`cpmlang.data.splits`), so "novel instances" means the same thing for
the segmenter as for the primitives.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cpmlang.data.shards import start_or_resume
from cpmlang.data.splits import instance_part
from cpmlang.errors import CpmError
from cpmlang.files import atomic_save_npz
from cpmlang.objects.catalog import PART_NAMES
from cpmlang.tasks import all_tasks

DEFAULT_SHARD_SIZE = 50
SEED_OFFSET = 10**9  # scene seeds of the cloud dataset: far from the demonstrations' (< 10^7)
CAMERAS = (1, 2, 3)
MAX_NOISE = 0.004  # m of depth noise (standard deviation), drawn per scene
MAX_DROPOUT = 0.3


@dataclass(frozen=True)
class ViewPlan:
    """What scene ``index`` of the cloud dataset renders."""

    index: int
    task: str
    function_category: str
    anchor_category: str
    scene_seed: int
    num_cameras: int
    noise: float
    dropout: float


def plan_view(index: int, base_seed: int = 0, function_categories: tuple[str, ...] = ()) -> ViewPlan:
    """The scene ``index`` of a cloud dataset with ``base_seed`` (deterministic).

    ``function_categories``, when given, replace the drawn task's F categories (the anchors
    stay the task's): a cloud set of categories no task plays, such as the wide-headed tools
    of :mod:`cpmlang.objects.wide_tools`.
    """
    rng = np.random.default_rng([base_seed, index, 7919])
    tasks = all_tasks()
    spec = tasks[int(rng.integers(len(tasks)))]
    task, functions, anchors = spec.name, spec.function_categories, spec.anchor_categories
    functions = tuple(function_categories) or functions
    noise = 0.0 if rng.random() < 0.3 else float(rng.uniform(0.0005, MAX_NOISE))
    return ViewPlan(
        index=index,
        task=task,
        function_category=functions[int(rng.integers(len(functions)))],
        anchor_category=anchors[int(rng.integers(len(anchors)))],
        scene_seed=SEED_OFFSET + base_seed * 10**6 + index,
        num_cameras=int(rng.choice(CAMERAS)),
        noise=noise,
        dropout=float(rng.uniform(0.0, MAX_DROPOUT)),
    )


@dataclass
class CloudSet:
    """Object clouds of a cloud dataset (or a part of it), concatenated with offsets.

    Attributes:
        points: (sum n_i, 3) float32 world-frame points.
        masks: (sum n_i, len(PART_NAMES)) bool part labels.
        offsets: (C + 1,) int64; cloud c is ``points[offsets[c]:offsets[c + 1]]``.
        categories, seeds, roles, parts: (C,) per cloud: category, generator seed,
            "function" or "anchor", and the instance's split part (:func:`instance_part`).
    """

    points: np.ndarray
    masks: np.ndarray
    offsets: np.ndarray
    categories: np.ndarray
    seeds: np.ndarray
    roles: np.ndarray
    parts: np.ndarray

    def __len__(self) -> int:
        return len(self.categories)

    def cloud(self, c: int) -> tuple[np.ndarray, np.ndarray]:
        """Points (n, 3) and masks (n, P) of cloud ``c``."""
        lo, hi = self.offsets[c], self.offsets[c + 1]
        return self.points[lo:hi], self.masks[lo:hi]

    @staticmethod
    def join(sets: list[CloudSet]) -> CloudSet:
        """The clouds of ``sets``, one after the other."""
        sizes = np.concatenate([np.diff(s.offsets) for s in sets])
        return CloudSet(
            points=np.concatenate([s.points for s in sets]),
            masks=np.concatenate([s.masks for s in sets]),
            offsets=np.concatenate([[0], np.cumsum(sizes)]),
            categories=np.concatenate([s.categories for s in sets]),
            seeds=np.concatenate([s.seeds for s in sets]),
            roles=np.concatenate([s.roles for s in sets]),
            parts=np.concatenate([s.parts for s in sets]),
        )

    def select(self, keep: np.ndarray) -> CloudSet:
        """The clouds where ``keep`` (C,) bool is true."""
        chosen = np.flatnonzero(keep)
        pieces = [self.cloud(c) for c in chosen]
        sizes = np.array([len(p) for p, _ in pieces], np.int64)
        return CloudSet(
            points=np.concatenate([p for p, _ in pieces]) if pieces else np.zeros((0, 3), np.float32),
            masks=np.concatenate([m for _, m in pieces]) if pieces else np.zeros((0, len(PART_NAMES)), bool),
            offsets=np.concatenate([[0], np.cumsum(sizes)]),
            categories=self.categories[chosen],
            seeds=self.seeds[chosen],
            roles=self.roles[chosen],
            parts=self.parts[chosen],
        )


def _full_masks(observation) -> np.ndarray:
    """An observation's masks in the fixed column order of PART_NAMES."""
    masks = np.zeros((len(observation.points), len(PART_NAMES)), bool)
    for j, name in enumerate(observation.part_names):
        masks[:, PART_NAMES.index(name)] = observation.part_masks[:, j]
    return masks


def render_shard(shard: int, shard_size: int, base_seed: int, out_dir: str, function_categories: tuple[str, ...] = ()) -> int:
    """Render one shard's scenes and write it; returns the shard number."""
    from cpmlang.sim import make_scene

    points, masks, sizes, categories, seeds, roles, parts, plans = [], [], [], [], [], [], [], []
    for index in range(shard * shard_size, (shard + 1) * shard_size):
        plan = plan_view(index, base_seed, function_categories)
        try:
            scene = make_scene(
                plan.function_category,
                plan.anchor_category,
                plan.scene_seed,
                num_cameras=plan.num_cameras,
                noise=plan.noise,
                dropout=plan.dropout,
            )
        except CpmError:  # a camera that saw nothing of one object: skip the scene
            continue
        for role in ("function", "anchor"):
            observation = scene.role(role)
            points.append(observation.points)
            masks.append(_full_masks(observation))
            sizes.append(len(observation.points))
            categories.append(observation.category)
            seeds.append(observation.seed)
            roles.append(role)
            parts.append(instance_part(observation.category, observation.seed))
            plans.append(index)
    atomic_save_npz(
        Path(out_dir) / f"shard-{shard:05d}.npz",
        points=np.concatenate(points).astype(np.float32),
        masks=np.concatenate(masks),
        sizes=np.array(sizes, np.int64),
        categories=np.array(categories),
        seeds=np.array(seeds, np.int64),
        roles=np.array(roles),
        parts=np.array(parts),
        scene_index=np.array(plans, np.int64),
    )
    return shard


def _render_shard_args(args):
    return render_shard(*args)


def generate_clouds(
    num: int,
    out_dir: str | Path,
    workers: int = 1,
    shard_size: int = DEFAULT_SHARD_SIZE,
    base_seed: int = 0,
    progress: bool = True,
    function_categories: tuple[str, ...] = (),
) -> dict:
    """Render (or resume) ``num`` scenes, rounded up to whole shards, into ``DIR/clouds``.

    ``function_categories``: F is drawn from these instead of the task's (:func:`plan_view`).
    """
    from tqdm import tqdm

    from cpmlang.objects.catalog import CATEGORIES
    from cpmlang.objects.generators import unknown_category

    if num < 1:
        raise CpmError(f"--num must be at least 1, got {num}")
    for category in function_categories:
        if category not in CATEGORIES:
            raise unknown_category(category)
    cloud_dir = Path(out_dir) / "clouds"
    cloud_dir.mkdir(parents=True, exist_ok=True)
    manifest = {"kind": "segmenter clouds", "shard_size": shard_size, "base_seed": base_seed, "format_version": 1}
    if function_categories:  # only then, so that the manifests of existing cloud sets still match
        manifest["function_categories"] = list(function_categories)
    start_or_resume(cloud_dir, manifest, "cloud dataset")
    num_shards = -(-num // shard_size)
    pending = [s for s in range(num_shards) if not (cloud_dir / f"shard-{s:05d}.npz").exists()]
    jobs = [(s, shard_size, base_seed, str(cloud_dir), tuple(function_categories)) for s in pending]
    bar = tqdm(total=len(pending) * shard_size, desc="segmenter scenes", unit="scene", disable=not progress, mininterval=5)
    if workers <= 1:
        results = map(_render_shard_args, jobs)
    else:
        pool = multiprocessing.get_context("fork").Pool(workers, maxtasksperchild=20)
        results = pool.imap_unordered(_render_shard_args, jobs)
    try:
        for _ in results:
            bar.update(shard_size)
    finally:
        bar.close()
        if workers > 1:
            pool.terminate()
    return {"shards": num_shards, "new_shards": len(pending), "scenes": num_shards * shard_size}


def load_clouds(data_dir: str | Path) -> CloudSet:
    """Every cloud of ``DIR/clouds`` (a :class:`CloudSet`), in shard order."""
    cloud_dir = Path(data_dir) / "clouds"
    paths = sorted(cloud_dir.glob("shard-*.npz"))
    if not paths:
        raise CpmError(f"{cloud_dir}: no segmenter clouds; render them with `cpmlang data clouds --out {data_dir}`")
    columns: dict[str, list] = {k: [] for k in ("points", "masks", "sizes", "categories", "seeds", "roles", "parts")}
    for path in paths:
        with np.load(path, allow_pickle=False) as shard:
            for key in columns:
                columns[key].append(shard[key])
    sizes = np.concatenate(columns["sizes"])
    return CloudSet(
        points=np.concatenate(columns["points"]),
        masks=np.concatenate(columns["masks"]),
        offsets=np.concatenate([[0], np.cumsum(sizes)]),
        categories=np.concatenate(columns["categories"]).astype(str),
        seeds=np.concatenate(columns["seeds"]),
        roles=np.concatenate(columns["roles"]).astype(str),
        parts=np.concatenate(columns["parts"]).astype(str),
    )
