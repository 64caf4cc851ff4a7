"""How long object generation takes, per category (wired into ``cpmlang bench world``)."""

from __future__ import annotations

import time

from cpmlang.objects.catalog import CATEGORIES
from cpmlang.objects.generators import generate


def benchmark_generation(seeds: int = 20, categories: list[str] | None = None) -> dict[str, float]:
    """Mean wall-clock milliseconds to generate one object, per category, over seeds 0..seeds-1.

    One untimed warm-up object per category keeps import and first-call costs out.
    """
    result = {}
    for category in categories or list(CATEGORIES):
        generate(category, seeds)  # warm-up, a seed outside the timed ones
        start = time.perf_counter()
        for seed in range(seeds):
            generate(category, seed)
        result[category] = 1000.0 * (time.perf_counter() - start) / max(seeds, 1)
    return result
