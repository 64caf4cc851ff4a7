"""Keeping F level over the first half of a pour, with two key poses and with three.

Protocol (fixed before the run):

* scenes: 20 pour scenes of fresh seeds :data:`SEED_BASE` + i (no dataset or benchmark draws
  them), F and A as the robot benchmark draws them (the task's function categories in turn
  with its anchor categories in turn);
* skills: ``studies/skills/pour_level.cpm`` (``pour`` and ``level(F) until 0.5``: two key
  poses, the shipped primitives) and ``studies/skills/pour_carry_level.cpm`` (``pour_carry``
  and the same constraint: three key poses, the shipped three-pose ``tilt``); 5 samples a scene,
  seed = the scene's index, the default sampler;
* runs: each skill without the projection (``projection_steps=0``: what the learned
  primitives propose) and with the default projection, which moves a sample that breaks
  ``level`` until it keeps it or its steps are done;
* measures: the share of samples that keep ``level`` (its energy 0), and the pour's score
  (``cpmlang eval``'s) of the projected samples, with 95% bootstrap intervals over scenes and
  three - two key poses paired per scene.

Usage: ``python studies/keyposes_level.py``; writes ``results/keyposes-level.{json,md}``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from cpmlang.bench.intervals import bootstrap_interval, verdict
from cpmlang.bench.report import protocol_bullets, write_result
from cpmlang.compose.pipeline import run_skill
from cpmlang.lang import load_skill
from cpmlang.sim import make_scene
from cpmlang.tasks import get_task, score_trajectories

SEED_BASE = 860_000
SCENES = 20
SKILLS = ("pour_level", "pour_carry_level")
HERE = Path(__file__).resolve().parent


def _run(graph, scene, index: int, steps: int | None) -> dict:
    result = run_skill(graph, scene, 5, seed=index, projection_steps=steps)
    energy = result.sampler.guidance.energy(torch.from_numpy(result.poses))
    row = {"keep": [bool(e <= 0) for e in energy]}
    if steps is None:
        row["scores"] = [t.score for t in score_trajectories(scene, "pour", result.poses)]
    return row


def main() -> None:
    task = get_task("pour")
    graphs = {name: load_skill(str(HERE / "skills" / f"{name}.cpm")) for name in SKILLS}
    rows = []
    for index in range(SCENES):
        function = task.function_categories[index % len(task.function_categories)]
        anchor = task.anchor_categories[(index // len(task.function_categories)) % len(task.anchor_categories)]
        scene = make_scene(function, anchor, SEED_BASE + index)
        row = {"index": index, "function": function, "anchor": anchor}
        for name, graph in graphs.items():
            row[name] = {"proposed": _run(graph, scene, index, 0), "projected": _run(graph, scene, index, None)}
        rows.append(row)
        print(
            index,
            function,
            anchor,
            {n: (sum(row[n]["proposed"]["keep"]), np.mean(row[n]["projected"]["scores"])) for n in SKILLS},
        )

    def per_scene(name: str, run: str, key: str) -> np.ndarray:
        return np.array([np.mean(row[name][run][key]) for row in rows], float)

    summary = {}
    for label, run, key in (
        ("keep_proposed", "proposed", "keep"),
        ("keep_projected", "projected", "keep"),
        ("score", "projected", "scores"),
    ):
        for name in SKILLS:
            values = per_scene(name, run, key)
            summary[f"{name}_{label}"] = float(values.mean())
            summary[f"{name}_{label}_interval"] = bootstrap_interval(values)
        difference = per_scene(SKILLS[1], run, key) - per_scene(SKILLS[0], run, key)
        summary[f"{label}_difference"] = float(difference.mean())
        summary[f"{label}_difference_interval"] = bootstrap_interval(difference)
        summary[f"{label}_difference_verdict"] = verdict(summary[f"{label}_difference_interval"])

    title = "Keeping F level over the first half of a pour: two key poses and three"
    lines = [f"# {title}", "", "Protocol (fixed before the run; `studies/keyposes_level.py`):", ""]
    lines += protocol_bullets(__doc__, "Protocol (fixed before the run):", "Usage")
    lines += ["", "| measure | two key poses | three | three - two, paired per scene |", "|---|---|---|---|"]
    for label, text, scale in (
        ("keep_proposed", "samples that keep `level`, as proposed", 100),
        ("keep_projected", "samples that keep `level`, projected", 100),
        ("score", "pour score, projected", 1),
    ):
        cells = []
        for name in SKILLS:
            low, high = summary[f"{name}_{label}_interval"]
            cells.append(f"{scale * summary[f'{name}_{label}']:.1f} [{scale * low:.1f}, {scale * high:.1f}]")
        low, high = summary[f"{label}_difference_interval"]
        paired = f"{scale * summary[f'{label}_difference']:+.1f} [{scale * low:+.1f}, {scale * high:+.1f}] ({summary[f'{label}_difference_verdict']})"
        lines.append(f"| {text} | {cells[0]} | {cells[1]} | {paired} |")
    data = {"scenes": SCENES, "seed_base": SEED_BASE, "summary": summary, "per_scene": rows}
    write_result("keyposes-level", data, "\n".join(lines), command="python studies/keyposes_level.py")


if __name__ == "__main__":
    main()
