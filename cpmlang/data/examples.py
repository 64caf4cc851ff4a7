"""Per-primitive training examples, driven by the skill files.

For every constraint ``<relation, part of F, part of A>`` of every skill that has
demonstrations (a demonstration's task is the name of the skill it demonstrates), each
demonstration in which both parts were observed gives one example of ``relation``: the two
part clouds, resampled to a fixed count and centred on their centroids (the part frames, paper
section 3.2 and its footnote), and the two key poses expressed between the part frames. So a
primitive trains on every demonstration of every skill that uses it, and a new skill's
demonstrations feed the primitives it names.

File format (``DIR/examples/<relation>.npz``), read by :mod:`cpmlang.models`:
``anchor_points`` float32 (M, P, 3), ``function_points`` float32 (M, P, 3), ``poses`` float64
(M, N, 4, 4) (N the demonstrations' key poses, 2 unless made with ``--keyposes``), ``demo_ids``, ``function_category``, ``anchor_category``, ``skill``,
``function_part``, ``anchor_part`` str (M,).
"""

from __future__ import annotations

import hashlib
from collections import defaultdict
from pathlib import Path

import numpy as np

from cpmlang.files import atomic_save_npz
from cpmlang.geometry.frames import frame_poses
from cpmlang.geometry.points import resample_centred

EXAMPLE_POINTS = 512


part_frame_poses = frame_poses  # key poses (N, 4, 4) between part frames from world-frame ones


def skill_graphs(skills_dir: str | Path) -> dict[str, object]:
    """Compiled composition graphs of every ``*.cpm`` file in a folder, by skill name."""
    from cpmlang.lang import load_skill

    graphs = {}
    for path in sorted(Path(skills_dir).glob("*.cpm")):
        graph = load_skill(path)
        graphs[graph.skill] = graph
    return graphs


def build_examples(demos, graphs: dict, out_dir: str | Path, points: int = EXAMPLE_POINTS) -> dict[str, int]:
    """Write ``out_dir/examples/<relation>.npz`` for every relation; returns counts per relation."""
    columns: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for demo in demos:
        graph = graphs.get(demo.task)
        if graph is None:
            continue
        function_parts, anchor_parts = set(demo.parts("F")), set(demo.parts("A"))
        for constraint in graph.constraints:
            if constraint.function_part not in function_parts or constraint.anchor_part not in anchor_parts:
                continue
            key = f"{demo.demo_id}:{constraint.relation}:{constraint.function_part}:{constraint.anchor_part}"
            rng = np.random.default_rng(int(hashlib.sha256(key.encode()).hexdigest()[:8], 16))
            anchor, anchor_centroid = resample_centred(demo.part_points("A", constraint.anchor_part), points, rng)
            function, function_centroid = resample_centred(demo.part_points("F", constraint.function_part), points, rng)
            column = columns[constraint.relation]
            column["anchor_points"].append(anchor)
            column["function_points"].append(function)
            column["poses"].append(part_frame_poses(demo.poses, anchor_centroid, function_centroid))
            column["demo_ids"].append(demo.demo_id)
            column["function_category"].append(demo.function_category)
            column["anchor_category"].append(demo.anchor_category)
            column["skill"].append(demo.task)
            column["function_part"].append(constraint.function_part)
            column["anchor_part"].append(constraint.anchor_part)
    counts = {}
    for relation, column in columns.items():
        arrays = {
            k: np.stack(v) if k in ("anchor_points", "function_points", "poses") else np.array(v, dtype=str)
            for k, v in column.items()
        }
        atomic_save_npz(Path(out_dir) / "examples" / f"{relation}.npz", **arrays)
        counts[relation] = len(column["demo_ids"])
    return counts
