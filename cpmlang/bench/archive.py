"""A committed copy of the benchmark cache's results, so that a run can span sessions.

The cache (:mod:`cpmlang.bench.cache`, ``runs/bench/<scale>``) lives on one machine and holds
trained weights; a run of the ``cpu`` scale takes longer than one sitting. The archive
(``<report folder>/archive``, committed with the report) keeps what the report needs and is
small: each finished evaluation's JSON and each finished training's record (``done.json``), under
their cache names, so their keys still say what produced them. Weights are not archived.

At the start of a run :func:`restore_archive` copies every archived entry the cache lacks back
into it; the run then computes only what is missing, as a resumed run does. A restored training
has a record but no weights: if an evaluation that needs it is still missing (a new seed, a
method sharing it), the harness trains it again (:meth:`~cpmlang.bench.cache.Cache.has_weights`),
which gives a new record and so new keys to every evaluation of that training: nothing stale is
ever reused.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from cpmlang.bench.cache import Cache
from cpmlang.bench.experiments import Experiment

__all__ = ["archive_experiment", "archived_under_other_inputs", "restore_archive"]


def _copy(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    temporary = target.with_name(target.name + ".tmp")
    shutil.copyfile(source, temporary)
    temporary.replace(target)


def archive_experiment(cache: Cache, experiment: Experiment, seeds: tuple[int, ...], archive: Path) -> bool:
    """Copy one experiment's training record and evaluations into ``archive`` once every seed
    is evaluated; returns whether it was archived."""
    paths = [cache.evaluation_path(experiment, seed) for seed in seeds]
    record = cache.model_folder(experiment) / "done.json"
    if not record.is_file() or not all(p.is_file() for p in paths):
        return False
    for path in [record, *paths]:
        target = archive / path.relative_to(cache.root)
        if not target.is_file():
            _copy(path, target)
    return True


def restore_archive(cache: Cache, archive: Path) -> int:
    """Copy every archived entry the cache lacks into it; returns how many were restored."""
    if not archive.is_dir():
        return 0
    restored = 0
    for source in sorted(archive.rglob("*.json")):
        target = cache.root / source.relative_to(archive)
        if not target.is_file():
            _copy(source, target)
            restored += 1
    return restored


def archived_under_other_inputs(cache: Cache, experiments: list[Experiment], archive: Path) -> dict[str, list[str]]:
    """The selected trainings that the archive holds only under other keys, each with the
    inputs that differ (``data``, ``split_file``, ``config`` ...): results that cannot be
    reused, and why. A dataset rebuilt under other numerics (:mod:`cpmlang.numerics`) shows
    here as ``data`` and ``split_file``."""
    from cpmlang.bench.cache import _read_entry

    stale: dict[str, list[str]] = {}
    for experiment in {e.training for e in experiments}:
        current = cache.model_folder(experiment)
        if (archive / current.relative_to(cache.root) / "done.json").is_file():
            continue
        inputs = cache.training_inputs(experiment)
        for record in sorted((archive / "models").glob(f"{experiment.slug}-*/done.json")):
            archived = _read_entry(record).get("inputs", {})
            if archived.get("method") != experiment.method or archived.get("train_seed", 0) != experiment.train_seed:
                continue
            stale[experiment.name] = sorted(k for k in inputs.keys() | archived.keys() if inputs.get(k) != archived.get(k))
            break
    return dict(sorted(stale.items()))
