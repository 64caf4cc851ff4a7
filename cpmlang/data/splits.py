"""Train / validation / test splits shared by every model and baseline (DESIGN section 6).

* ``instance``: novel instances of seen categories. Function-object *instances* (category and
  seed) go 80% to train+val and 20% to test, so no test object was seen in training; 10% of the
  train instances are held out as validation.
* ``category-<name>``: novel categories. Every demonstration whose function object is of
  category <name> is the test set; the rest is train (90%) and validation (10%) by instance.

Assignment is by a hash of the instance, so it does not depend on the order or number of
demonstrations and a dataset that grows keeps its old assignments.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from cpmlang.errors import CpmError

TEST_FRACTION = 0.2
VAL_FRACTION = 0.1


def _unit(key: str) -> float:
    return int(hashlib.sha256(key.encode()).hexdigest()[:12], 16) / 16**12


def split_name(spec: str) -> str:
    """File name stem of a split given on the command line (``instance`` or ``category:mug``)."""
    if spec == "instance":
        return "instance"
    if spec.startswith("category:") and len(spec) > len("category:"):
        return "category-" + spec.split(":", 1)[1]
    if spec.startswith("category-"):
        return spec
    raise CpmError(f"unknown split '{spec}': expected 'instance' or 'category:<function category>'")


def make_splits(demos) -> dict[str, dict]:
    """All splits of a list of demonstrations: {'instance': {...}, 'category-mug': {...}, ...}."""
    splits: dict[str, dict] = {}

    def assign(name, is_test):
        parts = {"name": name, "train": [], "val": [], "test": []}
        for demo in demos:
            instance = f"{demo.function_category}:{demo.function_seed}"
            if is_test(demo, instance):
                parts["test"].append(demo.demo_id)
            elif _unit("val:" + instance) < VAL_FRACTION:
                parts["val"].append(demo.demo_id)
            else:
                parts["train"].append(demo.demo_id)
        splits[name] = parts

    assign("instance", lambda demo, instance: _unit("test:" + instance) < TEST_FRACTION)
    for category in sorted({d.function_category for d in demos}):
        assign(f"category-{category}", lambda demo, instance, c=category: demo.function_category == c)
    return splits


def write_splits(demos, data_dir: str | Path) -> list[Path]:
    """Write every split as ``DIR/splits/<name>.json``; returns the paths."""
    out = Path(data_dir) / "splits"
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, split in make_splits(demos).items():
        path = out / f"{name}.json"
        temporary = path.with_suffix(".json.tmp")
        temporary.write_text(json.dumps(split, indent=1))
        temporary.replace(path)
        paths.append(path)
    return paths


def load_split(data_dir: str | Path, spec: str) -> dict:
    """Read a split file; ``spec`` as on the command line."""
    path = Path(data_dir) / "splits" / f"{split_name(spec)}.json"
    if not path.exists():
        raise CpmError(f"{path}: no such split; run `cpmlang data examples --data {data_dir}` to write the splits")
    return json.loads(path.read_text())
