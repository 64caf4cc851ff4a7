"""Train / validation / test splits shared by every model and baseline (docs/formats.md, Task scores).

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
from dataclasses import dataclass
from pathlib import Path

from cpmlang.errors import CpmError
from cpmlang.files import atomic_write_text

TEST_FRACTION = 0.2
VAL_FRACTION = 0.1


def _unit(key: str) -> float:
    return int(hashlib.sha256(key.encode()).hexdigest()[:12], 16) / 16**12


def instance_part(category: str, seed: int) -> str:
    """``"train"``, ``"val"`` or ``"test"``: where the instance split puts an object instance.

    Used for the demonstrations' function objects and for every object of the segmenter's
    clouds (:mod:`cpmlang.data.clouds`), so "novel instance" means one thing project-wide.
    """
    instance = f"{category}:{seed}"
    if _unit("test:" + instance) < TEST_FRACTION:
        return "test"
    return "val" if _unit("val:" + instance) < VAL_FRACTION else "train"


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
        atomic_write_text(path, json.dumps(split, indent=1))
        paths.append(path)
    return paths


@dataclass
class Split:
    """A demonstration split: the demo ids of each part (``val`` may be empty)."""

    name: str
    path: Path
    train: list[str]
    val: list[str]
    test: list[str]

    def __getitem__(self, part: str) -> list[str]:
        """``split["train"]``: the ids of one part, as in the JSON file."""
        return {"train": self.train, "val": self.val, "test": self.test}[part]


def split_file_name(split: str) -> str:
    """File stem of a split: ``instance`` -> ``instance``, ``category:mug`` -> ``category-mug``."""
    split = split.strip()
    if split.startswith("category:"):
        name = split.split(":", 1)[1]
        if not name:
            raise CpmError("split 'category:' needs a category name, e.g. category:mug")
        return f"category-{name}"
    return split


def load_split(data_dir: str | Path, split: str) -> Split:
    """Read ``<data_dir>/splits/<split>.json`` (``split`` in CLI or file form)."""
    stem = split_file_name(split)
    path = Path(data_dir) / "splits" / f"{stem}.json"
    if not path.is_file():
        known = sorted(p.stem for p in (Path(data_dir) / "splits").glob("*.json"))
        cli = [k.replace("category-", "category:", 1) for k in known]
        have = f"; available: {', '.join(cli)}" if cli else "; run `cpmlang data generate` first"
        raise CpmError(f"{path}: no split {split!r}{have}")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CpmError(f"{path}: cannot read the split file: {error}") from None
    if not isinstance(data, dict):
        raise CpmError(f"{path}: expected a JSON object with train, val and test lists")
    parts = {}
    for key in ("train", "val", "test"):
        value = data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise CpmError(f"{path}: {key!r} must be a list of demo id strings")
        parts[key] = value
    if not parts["train"]:
        raise CpmError(f"{path}: the split has no training demonstrations")
    return Split(name=str(data.get("name", stem)), path=path, **parts)
