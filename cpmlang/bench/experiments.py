"""The benchmark's engine: scales, experiments, their cache keys, and the train and evaluate jobs.

An **experiment** is one method on one task under one split (``pour/category:mug/cpm``). It
has one training (shared with the methods that train as it: ``primitive:align`` uses ``cpm``'s)
and one evaluation per seed. Both are cached on disk under a key that hashes every input that
can change the outcome:

* training: the training method and its ``code_version``, the task, the split file's contents,
  a fingerprint of the data (the *contents* of the task's demonstration shards and of the
  examples files of the skill's relations, so rewriting an identical file does not count),
  the skill file's text, the model config, the training budget, the scale, and
  :data:`HARNESS_VERSION`;
* evaluation: the training key and the finished training's record (a model trained again is
  evaluated again), the evaluated method, the seed, cases, samples, sampler and steps, and
  :data:`EVALUATION_VERSION`.

A finished training is ``<cache>/models/<name>-<key>/done.json`` (written last, atomically); a
finished evaluation is ``<cache>/evaluations/<name>-seed<s>-<key>.json``. A cached one is never
recomputed, any changed input gives another key (the stale entry is simply not used), and a
killed run resumes at the entries that are missing (CPM also keeps the primitives it finished).

Protocol (paper, appendix "Evaluation Details"; docs/formats.md, Task scores): the test cases of a seed are
drawn from the split's held-out test demonstrations (so a solution exists) that have the
parts the skill requires, in an order fixed by the seed, task and split alone (the same cases
for every method; a single primitive skips the cases lacking its parts, as the paper did);
each method samples K poses per case, and every sample is simulated and scored.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
import traceback
from contextlib import closing
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from cpmlang.errors import CpmError, did_you_mean
from cpmlang.files import atomic_write_text, read_json_object

__all__ = ["EVALUATION_VERSION", "HARNESS_VERSION", "SCALES", "Cache", "Experiment", "Scale", "get_scale"]

HARNESS_VERSION = 1
EVALUATION_VERSION = 1


@dataclass(frozen=True)
class Scale:
    """How big one run of the tables is: data, models, training budget and protocol.

    Attributes:
        name: ``smoke``, ``cpu``, ``cpu-2x`` or ``paper``.
        model: the ModelConfig preset of every network.
        train_steps: optimiser steps per network (``None``: the config's own rule).
        train_time: wall-clock cap per network (``DD:HH:MM:SS``, or None).
        cases: test cases per seed, per task.
        samples: K, samples per case.
        seeds: evaluation seeds (each draws its own cases and samples).
        sampler, sampler_steps: the diffusion methods' sampler.
        categories: held-out function categories of tables 2-4, per task.
        generate: candidates per task to simulate into the cache when no ``--data`` is given
            (None: use the ``data`` folder).
        paper_data: the paper's dataset size in candidates per task (documentation).
        cost: what a full run costs, for the README.
    """

    name: str
    model: str
    train_steps: int | None
    train_time: str | None
    cases: dict[str, int]
    samples: int
    seeds: tuple[int, ...]
    sampler: str
    sampler_steps: int | None
    categories: dict[str, tuple[str, ...]]
    generate: dict[str, int] | None = None
    model_overrides: dict[str, Any] = field(default_factory=dict)
    cost: str = ""

    def config(self):
        """The ModelConfig every network of this scale uses."""
        from cpmlang.models.config import resolve_config

        return resolve_config(self.model, dict(self.model_overrides) or None)

    def with_changes(self, **changes: Any) -> Scale:
        return replace(self, **changes)


_PAPER_CATEGORIES = {"pour": ("bowl", "wine_glass", "mug", "pan"), "safe_place": ("fork", "pen", "scissors")}

# The one table of sizes. Costs are measured on this project's 2-core CPU machine (see the
# bench README section in the report); "model" = one network's training.
SCALES: dict[str, Scale] = {
    "smoke": Scale(
        name="smoke", model="tiny", train_steps=20, train_time=None,
        cases={"pour": 2, "safe_place": 4}, samples=2, seeds=(0,), sampler="ddim", sampler_steps=4,
        categories={"pour": ("mug",), "safe_place": ("fork",)},
        generate={"pour": 12, "safe_place": 18},
        cost="about 2 minutes on 2 loaded cores: ~30 s to simulate 30 candidates, 24 tiny trainings "
        "(~1 s each), 30 experiments x 2-4 cases x 2 samples (pour trials ~1 s each dominate)",
    ),
    "cpu": Scale(
        name="cpu", model="small", train_steps=500, train_time="00:00:02:30",
        cases={"pour": 6, "safe_place": 30}, samples=5, seeds=(0, 1, 2), sampler="ddim", sampler_steps=20,
        categories=_PAPER_CATEGORIES,
        cost="about 2.5 hours with `--workers 2` on this 2-core machine (measured in the committed run): 68 trainings "
        "at 500 steps per network, ~80 min in all (PC-DDPM 80-150 s, Transformer-BC 95-150 s, CPM's three primitives "
        "230-420 s; TAX-Pose, ~1.9 s per step, stops at the 2.5-minute cap after ~80 steps; replay 1 s), then "
        "89 experiments x 3 seeds x K = 5 in ~35 min: pour 6 cases (~1 s per simulated trial), safe_place 30 cases",
    ),
    "paper": Scale(
        name="paper", model="paper", train_steps=None, train_time=None,
        cases={"pour": 100, "safe_place": 100}, samples=5, seeds=(0, 1, 2), sampler="ddpm", sampler_steps=None,
        categories=_PAPER_CATEGORIES,
        cost="a GPU job, not run here: the paper's data (`cpmlang data generate --task pour --num 8000`, "
        "`--task safe_place --num 9000`), the `paper` config (PCT, 2000 epochs per network: ~5 samples/s "
        "on this CPU), the 200-step DDPM, 100 cases x 5 samples x 3 seeds (1500 trials per experiment)",
    ),
}


# The training-budget study of issue 7 (README, results/bench-cpu-2x): the `cpu` scale with twice
# the optimiser steps, run for CPM and the best baseline of each task only. The time cap is
# loose so that the step count, not the machine's load, sets the budget.
SCALES["cpu-2x"] = SCALES["cpu"].with_changes(
    name="cpu-2x", train_steps=1000, train_time="00:00:10:00",
    cost="the study's selection (`--only` in README): 15 trainings at 1000 steps, about 75 minutes with `--workers 2`",
)


def get_scale(name: str) -> Scale:
    if name not in SCALES:
        raise CpmError(f"unknown scale {name!r}; {did_you_mean(name, SCALES)}")
    return SCALES[name]


@dataclass(frozen=True, order=True)
class Experiment:
    """One method on one task under one split."""

    task: str
    split: str
    method: str

    @property
    def name(self) -> str:
        return f"{self.task}/{self.split}/{self.method}"

    @property
    def slug(self) -> str:
        """A file-name form of the name."""
        return self.name.replace("/", "__").replace(":", "-")

    @property
    def category(self) -> str | None:
        return self.split.split(":", 1)[1] if self.split.startswith("category:") else None

    @property
    def training_method(self) -> str:
        from cpmlang.baselines import method_class

        return method_class(self.method).trains_as or self.method

    @property
    def training(self) -> Experiment:
        """The experiment whose training this one uses (itself, or ``cpm``'s for a primitive)."""
        return Experiment(self.task, self.split, self.training_method)


# -- fingerprints ------------------------------------------------------------------------------------


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


@lru_cache(maxsize=4096)
def _content_digest(path: str, size: int, mtime_ns: int) -> str:
    """Hash of a file's content; of an ``.npz``, of its arrays (a rewrite with new zip
    timestamps but the same arrays keeps its digest)."""
    if not path.endswith(".npz"):
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    digest = hashlib.sha256()
    with np.load(path, allow_pickle=False) as archive:
        for key in sorted(archive.files):
            array = archive[key]
            digest.update(f"{key}:{array.dtype.str}:{array.shape}".encode())
            digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def file_digest(path: str | Path) -> str:
    """Content digest of a file, memoised per process by path, size and modification time."""
    stat = Path(path).stat()
    return _content_digest(str(Path(path).resolve()), stat.st_size, stat.st_mtime_ns)


def data_fingerprint(data_dir: str | Path, task: str) -> str:
    """Digest of what any method of ``task`` can train on: the task's shards and the examples
    files of its skill's relations."""
    from cpmlang.baselines.cpm import load_task_skill

    data_dir = Path(data_dir)
    files = sorted((data_dir / task).glob("shard-*.npz"))
    if not files:
        raise CpmError(f"{data_dir}: no demonstrations of {task!r}; run `cpmlang data generate --task {task} --out {data_dir}`")
    files += [data_dir / "examples" / f"{r}.npz" for r in load_task_skill(task).relations if (data_dir / "examples" / f"{r}.npz").exists()]
    return _sha("\n".join(f"{p.relative_to(data_dir)}:{file_digest(p)}" for p in files))


def split_digest(data_dir: str | Path, split: str) -> str | None:
    """Digest of a split file's contents, or None if the dataset has no such split."""
    from cpmlang.data.splits import split_file_name as split_name

    path = Path(data_dir) / "splits" / f"{split_name(split)}.json"
    return file_digest(path) if path.is_file() else None


def skill_digest(task: str) -> str:
    from cpmlang.paths import skills_dir

    return file_digest(skills_dir() / f"{task}.cpm")


def _key(inputs: dict) -> str:
    return _sha(json.dumps(inputs, sort_keys=True, default=str))[:16]


# -- the cache ---------------------------------------------------------------------------------------


class Cache:
    """Keys and paths of one scale's trained models and evaluations.

    Args:
        root: the cache folder (default ``runs/bench/<scale>``).
        scale: the scale.
        data_dir: the dataset folder.
    """

    def __init__(
        self, root: str | Path, scale: Scale, data_dir: str | Path, *, weights: dict[str, float] | None = None, part: str = "test"
    ) -> None:
        if part not in ("test", "val"):
            raise CpmError(f"evaluation part must be 'test' or 'val', got {part!r}")
        self.root = Path(root)
        self.scale = scale
        self.data_dir = Path(data_dir)
        self.config = scale.config()
        # Evaluation-only variants (the studies of cpmlang.bench.study): other composition
        # weights, or the split's validation demonstrations instead of its test ones.
        self.weights = dict(weights or {})
        self.part = part

    def training_inputs(self, experiment: Experiment) -> dict:
        from cpmlang.baselines import method_class

        training = experiment.training
        return {
            "harness": HARNESS_VERSION,
            "method": training.method,
            "code_version": method_class(training.method).code_version,
            "task": training.task,
            "split": training.split,
            "split_file": split_digest(self.data_dir, training.split),
            "data": data_fingerprint(self.data_dir, training.task),
            "skill": skill_digest(training.task),
            "config": self.config.to_dict(),
            "train_steps": self.scale.train_steps,
            "train_time": self.scale.train_time,
            "scale": self.scale.name,
        }

    def training_key(self, experiment: Experiment) -> str:
        return _key(self.training_inputs(experiment))

    def model_folder(self, experiment: Experiment) -> Path:
        training = experiment.training
        return self.root / "models" / f"{training.slug}-{self.training_key(experiment)}"

    def trained(self, experiment: Experiment) -> dict | None:
        """The finished training's record, or None."""
        path = self.model_folder(experiment) / "done.json"
        return _read_entry(path) if path.is_file() else None

    def evaluation_inputs(self, experiment: Experiment, seed: int) -> dict:
        s = self.scale
        record = self.trained(experiment)
        return {
            "evaluation": EVALUATION_VERSION,
            "training": self.training_key(experiment),
            # The finished training's record (its date): a model trained again is evaluated again.
            "model": _key(record) if record else None,
            "method": experiment.method,
            "seed": seed,
            "cases": s.cases[experiment.task],
            "samples": s.samples,
            "sampler": s.sampler,
            "sampler_steps": s.sampler_steps,
            # Only when set, so that the plain evaluations keep their keys.
            **({"weights": self.weights} if self.weights else {}),
            **({"part": self.part} if self.part != "test" else {}),
        }

    def evaluation_path(self, experiment: Experiment, seed: int) -> Path:
        key = _key(self.evaluation_inputs(experiment, seed))
        return self.root / "evaluations" / f"{experiment.slug}-seed{seed}-{key}.json"

    def evaluated(self, experiment: Experiment, seed: int) -> dict | None:
        path = self.evaluation_path(experiment, seed)
        return _read_entry(path) if path.is_file() else None

    # -- job descriptions (plain dicts: they cross process boundaries) --------------------------

    def train_spec(self, experiment: Experiment, threads: int = 1) -> dict:
        training = experiment.training
        return {
            "experiment": asdict(training), "data_dir": str(self.data_dir), "folder": str(self.model_folder(experiment)),
            "config": self.config.to_dict(), "max_steps": self.scale.train_steps, "max_time": self.scale.train_time,
            "inputs": self.training_inputs(experiment), "threads": threads,
        }

    def eval_spec(self, experiment: Experiment, seed: int, threads: int = 1) -> dict:
        s = self.scale
        return {
            "experiment": asdict(experiment), "data_dir": str(self.data_dir), "seed": seed,
            "artifacts": str(self.model_folder(experiment) / "artifacts"), "cases": s.cases[experiment.task],
            "samples": s.samples, "sampler": s.sampler, "sampler_steps": s.sampler_steps,
            "path": str(self.evaluation_path(experiment, seed)), "inputs": self.evaluation_inputs(experiment, seed), "threads": threads,
            "weights": self.weights, "part": self.part,
        }


def _read_entry(path: Path) -> dict:
    """A cache entry (``done.json`` or an evaluation); a corrupt one is a clear error naming it."""
    return read_json_object(path, advice="; a corrupt benchmark cache entry: delete it and rerun (it is computed again)")


# -- jobs (top-level functions so a process pool can run them) --------------------------------------


def _failure(error: BaseException) -> dict:
    message = error.render() if isinstance(error, CpmError) else f"{type(error).__name__}: {error}"
    return {"ok": False, "error": message, "traceback": None if isinstance(error, CpmError) else traceback.format_exc()}


def train_job(spec: dict) -> dict:
    """Train one experiment's method and write ``done.json``; returns the record (or a failure)."""
    import torch

    from cpmlang.baselines import build_method
    from cpmlang.models.config import ModelConfig

    torch.set_num_threads(spec["threads"])
    experiment = Experiment(**spec["experiment"])
    folder = Path(spec["folder"])
    start = time.perf_counter()
    try:
        method = build_method(experiment.method)
        artifacts = method.train(
            spec["data_dir"], experiment.split, experiment.task, ModelConfig.from_dict(spec["config"]), folder,
            max_steps=spec["max_steps"], max_time=spec["max_time"],
        )
    except Exception as error:  # noqa: BLE001 - one failed training must not stop the other experiments
        return {"experiment": experiment.name, **_failure(error)}
    info = json.loads((Path(artifacts) / "method.json").read_text())
    record = {
        "ok": True, "experiment": experiment.name, "inputs": spec["inputs"], "seconds": round(time.perf_counter() - start, 2),
        "training": info.get("training", {}), "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    atomic_write_text(folder / "done.json", json.dumps(record, indent=2) + "\n")
    return record


def _valid_poses(poses: np.ndarray, samples: int) -> bool:
    if poses.shape != (samples, 2, 4, 4) or not np.isfinite(poses).all():
        return False
    R = poses[..., :3, :3]
    orthonormal = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max() < 1e-4
    return bool(orthonormal and (np.linalg.det(R) > 0).all() and np.allclose(poses[..., 3, :], [0, 0, 0, 1]))


def draw_cases(test_demos: list, task: str, split: str, seed: int, count: int, usable) -> list:
    """The seed's test cases: the test demonstrations in an order fixed by (seed, task, split),
    keeping the first ``count`` for which ``usable(scene)`` holds. Returns (demo, scene) pairs."""
    order = np.random.default_rng([seed, int(_sha(f"{task}/{split}")[:8], 16)]).permutation(len(test_demos))
    chosen = []
    for index in order:
        scene = test_demos[index].to_scene()
        if usable(scene):
            chosen.append((test_demos[index], scene))
            if len(chosen) == count:
                break
    return chosen


def eval_job(spec: dict) -> dict:
    """Evaluate one experiment at one seed and write its JSON; returns it (or a failure)."""
    import torch

    from cpmlang.baselines import build_method
    from cpmlang.baselines.cpm import load_task_skill, skill_supported
    from cpmlang.baselines.data import split_demonstrations
    from cpmlang.sim import score_trajectories

    torch.set_num_threads(spec["threads"])
    experiment = Experiment(**spec["experiment"])
    task, samples, seed = experiment.task, spec["samples"], spec["seed"]
    start = time.perf_counter()
    try:
        method = build_method(experiment.method, sampler=spec["sampler"], sampler_steps=spec["sampler_steps"]).load(spec["artifacts"])
        if spec.get("weights"):
            method.reweight(spec["weights"])
        graph = load_task_skill(task)
        part = spec.get("part", "test")
        demonstrations = split_demonstrations(spec["data_dir"], task, experiment.split)[part]
        # Validation cases are drawn in their own order (so they never coincide with test ones).
        order_split = experiment.split if part == "test" else f"{experiment.split}/{part}"
        cases = draw_cases(demonstrations, task, order_split, seed, spec["cases"], lambda s: skill_supported(graph, s) and method.applicable(s))
        records = []
        for index, (demo, scene) in enumerate(cases):
            record = {"demo_id": demo.demo_id, "function_category": demo.function_category, "anchor_category": demo.anchor_category, "error": None}
            t0 = time.perf_counter()
            try:
                poses = np.asarray(method.sample(scene, samples, seed=seed * 100_003 + index), dtype=np.float64)
            except CpmError as error:  # e.g. a part the method needs is missing: every sample fails
                poses, record["error"] = None, error.render()
            t1 = time.perf_counter()
            if poses is not None and not _valid_poses(poses, samples):
                poses, record["error"] = None, "the method returned non-rigid or malformed poses"
            results = score_trajectories(scene, task, poses) if poses is not None else []
            record["scores"] = [float(r.score) for r in results] or [0.0] * samples
            record["successes"] = [bool(r.success) for r in results] or [False] * samples
            record["sample_seconds"] = round(t1 - t0, 4)
            record["score_seconds"] = round(time.perf_counter() - t1, 4)
            records.append(record)
    except Exception as error:  # noqa: BLE001
        return {"experiment": experiment.name, "seed": seed, **_failure(error)}
    scores = [s for r in records for s in r["scores"]]
    successes = [s for r in records for s in r["successes"]]
    result = {
        "ok": True, "experiment": experiment.name, "seed": seed, "inputs": spec["inputs"],
        "cases": len(records), "trials": len(scores),
        "score": float(np.mean(scores)) if scores else None,
        "success_rate": 100.0 * float(np.mean(successes)) if successes else None,
        "errors": sum(r["error"] is not None for r in records),
        "seconds": round(time.perf_counter() - start, 2),
        "sample_seconds_per_case": float(np.mean([r["sample_seconds"] for r in records])) if records else None,
        "score_seconds_per_trial": float(sum(r["score_seconds"] for r in records) / max(len(scores), 1)),
        "records": records,
    }
    atomic_write_text(spec["path"], json.dumps(result, indent=1) + "\n")
    return result


def _die_with_parent() -> None:
    """Worker initializer: on Linux, have the kernel kill the worker when its parent dies.

    A killed ``bench tables`` would otherwise leave its workers training on (Lightning installs
    a SIGTERM handler in them, and the pool's own cleanup never runs in a killed parent).
    """
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


def run_jobs(
    function, specs: list[dict], workers: int | None = 1, progress=None, *, backend: str = "local",
    ray_address: str | None = None, threads: int = 1,
) -> list[dict]:
    """Run jobs and return their results in the order they finish (see :mod:`cpmlang.parallel`).

    ``local``: in this process (``workers <= 1`` or a single job) or in a pool of fresh (spawned)
    processes that die with this one. ``ray``: as Ray tasks of ``threads`` CPUs each, ``workers``
    of them at once (None: as many as the cluster runs). ``progress(result)`` is called as each
    job finishes.
    """
    from cpmlang.parallel import make_executor

    if backend == "local" and len(specs) <= 1:
        workers = 1
    executor = make_executor(backend, workers, ray_address=ray_address, initializer=_die_with_parent, cpus_per_job=threads)
    results = []
    with closing(executor.map_unordered(function, specs)) as finished:
        for result in finished:
            results.append(result)
            if progress:
                progress(result)
    return results
