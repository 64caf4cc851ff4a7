"""``cpmlang bench primitives``: each trained primitive sampled alone on held-out examples (novel
instances); its quality goes into its card and into ``results/primitives.md``."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

__all__ = ["run_primitives_benchmark"]


def run_primitives_benchmark(
    data_dir: str | Path = "data",
    names: list[str] | None = None,
    cases: int = 40,
    out_dir: str | Path | None = None,
    log: Callable[[str], None] | None = print,
    registry=None,
) -> dict[str, dict]:
    """Measure each primitive (default: every trained one of ``registry``, default the
    discovered one), write its card's quality and the report; ``log`` gets one line per
    primitive. Returns the qualities by name."""
    import numpy as np

    from cpmlang.bench.report import write_result
    from cpmlang.compose.pipeline import load_primitives
    from cpmlang.compose.quality import primitive_quality, write_quality_into_card
    from cpmlang.models.data import load_examples, load_split
    from cpmlang.registry import Registry

    registry = registry or Registry.discover()
    # Analytic relations count as ready but have no model to sample alone.
    names = names or [n for n in registry.names() if registry.get(n).is_trained and not registry.get(n).is_analytic]
    split = load_split(data_dir, "instance")
    test_ids = set(split.test)
    results = {}
    for name in names:
        primitive = load_primitives([name], registry)[name]
        examples = load_examples(data_dir, name)
        held_out = examples.subset(np.isin(examples.demo_ids, list(test_ids)))
        quality = primitive_quality(primitive, held_out, num_cases=cases)
        write_quality_into_card(registry.get(name).directory, quality)
        results[name] = quality
        if log:
            log(name + " " + json.dumps({k: v for k, v in quality.items() if isinstance(v, dict)}))
    lines = [
        "# Primitives sampled alone",
        "",
        "Median best-of-5 error against the demonstrated pose on held-out examples (novel instances), and the samples' spread.",
        "",
        "| primitive | start: best t (cm) | start: best R (deg) | end: best t (cm) | end: best R (deg) | end: spread t (cm) | end: spread R (deg) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, q in results.items():
        lines.append(
            f"| {name} | {q['best_translation_cm']['start']:.2f} | {q['best_rotation_deg']['start']:.1f} | "
            f"{q['best_translation_cm']['end']:.2f} | {q['best_rotation_deg']['end']:.1f} | "
            f"{q['spread_translation_cm']['end']:.2f} | {q['spread_rotation_deg']['end']:.1f} |"
        )
    write_result(
        "primitives", {"primitives": results}, "\n".join(lines), out_dir, command=f"cpmlang bench primitives --data {data_dir}"
    )
    return results
