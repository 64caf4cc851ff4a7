"""The registry of category generators and the public :func:`generate`."""

from __future__ import annotations

import zlib
from collections.abc import Callable

import numpy as np

from cpmlang.errors import CpmError, did_you_mean
from cpmlang.objects.base import PartLabelledObject
from cpmlang.objects.catalog import CATEGORIES

Generator = Callable[[np.random.Generator, int], PartLabelledObject]

GENERATORS: dict[str, Generator] = {}


def register(category: str) -> Callable[[Generator], Generator]:
    """Register ``fn(rng, seed) -> PartLabelledObject`` as the generator of a catalogue category."""
    if category not in CATEGORIES:
        raise ValueError(f"{category!r} is not in the catalogue (cpmlang.objects.catalog)")

    def wrap(fn: Generator) -> Generator:
        GENERATORS[category] = fn
        return fn

    return wrap


def check_registry() -> None:
    """Assert that every catalogue category has a generator (and nothing else has one)."""
    assert set(GENERATORS) == set(CATEGORIES), f"generators {sorted(GENERATORS)} do not match the catalogue {sorted(CATEGORIES)}"


def unknown_category(category: str) -> CpmError:
    """The error for a category name that is not in the catalogue, with a did-you-mean."""
    return CpmError(f"unknown object category {category!r}; {did_you_mean(category, CATEGORIES, count=3)}")


def generate(category: str, seed: int) -> PartLabelledObject:
    """Generate the instance ``seed`` of ``category`` in its canonical frame.

    Deterministic: the same (category, seed) always gives the same object, and different
    categories draw from independent streams.

    Raises:
        CpmError: ``category`` is not in the catalogue.
    """
    if category not in CATEGORIES:
        raise unknown_category(category)
    if category not in GENERATORS:  # imported straight from this module: the generator modules register on import
        from cpmlang.objects import load_generators

        load_generators()
    rng = np.random.default_rng([abs(int(seed)), int(seed) < 0, zlib.crc32(category.encode())])
    obj = GENERATORS[category](rng, int(seed))
    parts = CATEGORIES[category].parts
    assert tuple(obj.face_parts) == parts, f"{category}: parts {tuple(obj.face_parts)} != catalogue {parts}"
    empty = [name for name, mask in obj.face_parts.items() if not mask.any()]
    assert not empty, f"{category} seed {seed}: empty parts {empty}"
    return obj
