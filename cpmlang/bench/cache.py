"""The benchmark's cache: the keys of trainings and evaluations, and where they are kept.

An experiment (:class:`~cpmlang.bench.experiments.Experiment`) has one training (shared with
the methods that train as it: ``primitive:align`` uses ``cpm``'s) and one evaluation per seed. Both are cached on disk under a key that hashes every input that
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
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cpmlang.errors import CpmError
from cpmlang.files import read_json_object

if TYPE_CHECKING:
    from cpmlang.bench.experiments import Experiment
    from cpmlang.bench.scales import Scale

__all__ = [
    "EVALUATION_VERSION",
    "HARNESS_VERSION",
    "Cache",
    "code_commit",
    "commit_cached",
    "data_fingerprint",
    "file_digest",
    "skill_digest",
    "split_digest",
]

HARNESS_VERSION = 1
EVALUATION_VERSION = 1


# -- fingerprints ------------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def code_commit() -> str:
    """The code's commit (``-dirty`` marked), read once per process: the tag of a per-case row
    of the smaller benchmarks (:func:`commit_cached`)."""
    from cpmlang.paths import REPO_ROOT
    from cpmlang.provenance import git_commit

    return git_commit(REPO_ROOT, mark_dirty=True) or "unknown"


def commit_cached(path: Path, compute) -> dict:
    """The JSON row at ``path`` if this commit wrote it, else ``compute()`` written there with
    the commit (a row of other code is never reused: its samples would differ); a killed run
    resumes at the rows it lacks."""
    from cpmlang.files import atomic_write_text

    commit = code_commit()
    if path.exists():
        row = json.loads(path.read_text())
        if row.get("commit") == commit:
            return row
    row = compute() | {"commit": commit}
    atomic_write_text(path, json.dumps(row) + "\n")
    return row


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
    from cpmlang.tasks import load_task_skill

    data_dir = Path(data_dir)
    files = sorted((data_dir / task).glob("shard-*.npz"))
    if not files:
        raise CpmError(f"{data_dir}: no demonstrations of {task!r}; run `cpmlang data generate --task {task} --out {data_dir}`")
    files += [
        data_dir / "examples" / f"{r}.npz"
        for r in load_task_skill(task).relations
        if (data_dir / "examples" / f"{r}.npz").exists()
    ]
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

    def __init__(self, root: str | Path, scale: Scale, data_dir: str | Path) -> None:
        self.root = Path(root)
        self.scale = scale
        self.data_dir = Path(data_dir)
        self.config = scale.config()
        self._training_seconds: dict[tuple, list[float]] | None = None  # expected_training_seconds' records

    def training_config(self, experiment: Experiment) -> dict:
        """The model config of an experiment's training: the scale's, its seed moved by the
        experiment's training seed."""
        config = self.config.to_dict()
        if experiment.train_seed:
            config["seed"] = config["seed"] + experiment.train_seed
        return config

    def training_inputs(self, experiment: Experiment) -> dict:
        from cpmlang.baselines import method_class

        training = experiment.training
        # A second training seed is an input; the first is left out so that existing keys hold.
        seed = {"train_seed": training.train_seed} if training.train_seed else {}
        return {
            **seed,
            "harness": HARNESS_VERSION,
            "method": training.method,
            "code_version": method_class(training.method).code_version,
            "task": training.task,
            "split": training.split,
            "split_file": split_digest(self.data_dir, training.split),
            "data": data_fingerprint(self.data_dir, training.task),
            "skill": skill_digest(training.task),
            "config": self.training_config(experiment),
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

    def expected_training_seconds(self, experiment: Experiment) -> float | None:
        """The median wall-clock seconds of this cache's finished trainings of the same method
        on the same task (any split, seed or key; restored archive records count), or None
        where there is none: what the scheduler orders the trainings by."""
        if self._training_seconds is None:  # every record read once, however many trainings are ordered
            self._training_seconds = {}
            for record in (self.root / "models").glob("*/done.json"):
                entry = _read_entry(record)
                task = record.parent.name.split("__", 1)[0]  # a model folder is <task>__<split>__<method>-<key>
                if entry.get("ok"):
                    key = (task, entry.get("inputs", {}).get("method"))
                    self._training_seconds.setdefault(key, []).append(float(entry["seconds"]))
        seconds = self._training_seconds.get((experiment.training.task, experiment.training.method))
        return float(np.median(seconds)) if seconds else None

    def has_weights(self, experiment: Experiment) -> bool:
        """Whether the finished training's artifacts are here (a training restored from the
        archive, :mod:`cpmlang.bench.archive`, has its record only)."""
        return (self.model_folder(experiment) / "artifacts").is_dir()

    def evaluation_inputs(self, experiment: Experiment, seed: int) -> dict:
        s = self.scale
        record = self.trained(experiment)
        inputs = {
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
        }
        if s.balance:  # only when set, so the keys of runs drawn without it still hold
            inputs["balance"] = s.balance
        return inputs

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
            "experiment": asdict(training),
            "data_dir": str(self.data_dir),
            "folder": str(self.model_folder(experiment)),
            "config": self.training_config(experiment),
            "max_steps": self.scale.train_steps,
            "max_time": self.scale.train_time,
            "inputs": self.training_inputs(experiment),
            "threads": threads,
        }

    def eval_spec(self, experiment: Experiment, seed: int, threads: int = 1) -> dict:
        s = self.scale
        return {
            "experiment": asdict(experiment),
            "data_dir": str(self.data_dir),
            "seed": seed,
            "artifacts": str(self.model_folder(experiment) / "artifacts"),
            "cases": s.cases[experiment.task],
            "samples": s.samples,
            "sampler": s.sampler,
            "sampler_steps": s.sampler_steps,
            "balance": s.balance,
            "path": str(self.evaluation_path(experiment, seed)),
            "inputs": self.evaluation_inputs(experiment, seed),
            "threads": threads,
        }


def _read_entry(path: Path) -> dict:
    """A cache entry (``done.json`` or an evaluation); a corrupt one is a clear error naming it."""
    return read_json_object(path, advice="; a corrupt benchmark cache entry: delete it and rerun (it is computed again)")
