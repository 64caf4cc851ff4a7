"""The order the harness starts its trainings in: longest first, by the cache's own records."""

from __future__ import annotations

import json

from cpmlang.bench.cache import Cache
from cpmlang.bench.experiments import Experiment
from cpmlang.bench.scales import SCALES


def _record(root, slug: str, method: str, seconds: float, ok: bool = True) -> None:
    folder = root / "models" / f"{slug}-0123456789abcdef"
    folder.mkdir(parents=True)
    record = {"ok": ok, "experiment": slug, "inputs": {"method": method}, "seconds": seconds}
    (folder / "done.json").write_text(json.dumps(record))


def test_the_expected_time_of_a_training_is_the_median_of_its_methods_past_trainings(tmp_path):
    cache = Cache(tmp_path, SCALES["smoke"], tmp_path / "data")
    _record(tmp_path, "pour__category-mug__taxpose", "taxpose", 3300.0)
    _record(tmp_path, "pour__category-bowl__taxpose", "taxpose", 3800.0)
    _record(tmp_path, "pour__category-pan__taxpose", "taxpose", 5800.0)
    _record(tmp_path, "pour__category-wine_glass__taxpose", "taxpose", 1.0, ok=False)  # a failure says nothing
    _record(tmp_path, "safe_place__category-fork__taxpose", "taxpose", 10.0)  # another task
    _record(tmp_path, "pour__category-mug__cpm", "cpm", 1700.0)
    _record(tmp_path, "pour__category-mug__cpm+train1", "cpm", 1900.0)
    _record(tmp_path, "pour__category-mug__cpm_6d", "cpm_6d", 100.0)  # a name that starts alike

    assert cache.expected_training_seconds(Experiment("pour", "instance", "taxpose")) == 3800.0
    assert cache.expected_training_seconds(Experiment("pour", "instance", "cpm")) == 1800.0
    # A primitive trains as CPM, so it is expected to take CPM's time.
    assert cache.expected_training_seconds(Experiment("pour", "instance", "primitive:align")) == 1800.0
    assert cache.expected_training_seconds(Experiment("safe_place", "instance", "cpm")) is None
