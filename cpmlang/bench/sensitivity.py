"""``cpmlang bench world --sensitivity``: how much a task's score forgives a wrong pose.

A world that scores a pose 2 cm or 20 degrees off as well as the expert's cannot tell a method
that finds the pose from one that predicts an average one. This measures it: the expert's
trajectory of each case, then the same trajectory with its end key pose moved or turned, each
simulated and scored by the task's own scorer.

Protocol (fixed before the run):

* **cases**: for each task, every (function, anchor) pair of ``GROUPS`` and scene seeds
  ``0 .. seeds-1``; the expert's poses for the case: ``Task.expert_poses`` with
  ``Task.draw_params`` of ``default_rng([seed, attempt])`` for attempts 0 to 4, the first that
  succeeds (as the data generator keeps successes only; a case with none is left out and
  counted). Pour runs on *wide* anchors (bowl and pot)
  and on *narrow* ones (mug and cup, whose opening is about F's own or smaller);
* **perturbations** of the end key pose only (the start pose and the interpolation rule stay):
  a horizontal shift of 1, 2 and 4 cm in a direction drawn per case, and a turn of 10, 20 and
  40 degrees about a horizontal axis through F's centroid at the end pose, also drawn per case;
  every magnitude of a case uses the same direction and axis, so the magnitudes are paired;
* **measures**: mean task score and success rate per (group, perturbation) with a 95% bootstrap
  interval over cases, and the paired drop from the unperturbed score.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpmlang.bench.report import protocol_bullets

SHIFTS_CM = (1.0, 2.0, 4.0)
EXPERT_ATTEMPTS = 5  # expert draws per case until one succeeds
TILTS_DEG = (10.0, 20.0, 40.0)
# (task, group) -> (function, anchor) pairs.
GROUPS: dict[tuple[str, str], list[tuple[str, str]]] = {
    ("pour", "wide"): [(f, a) for f in ("mug", "pan", "bowl", "wine_glass") for a in ("bowl", "pot")],
    ("pour", "narrow"): [(f, a) for f in ("mug", "bowl", "wine_glass") for a in ("mug", "cup")],
    ("safe_place", "holders"): [(f, a) for f in ("knife", "fork", "scissors", "pen") for a in ("mug", "cup")],
}


def perturbations() -> list[tuple[str, float]]:
    """(kind, magnitude) of every trial of a case, the expert's own first: ("none", 0)."""
    return [("none", 0.0), *(("shift_cm", s) for s in SHIFTS_CM), *(("tilt_deg", t) for t in TILTS_DEG)]


def perturb_end(poses: np.ndarray, centre: np.ndarray, kind: str, magnitude: float, direction: float, axis: float) -> np.ndarray:
    """Key poses (2, 4, 4) with the end pose moved ``magnitude`` cm along the horizontal
    ``direction`` (radians from x), or turned ``magnitude`` degrees about the horizontal axis at
    angle ``axis`` through F's centroid there (``centre``: F's observed centroid, world frame)."""
    from scipy.spatial.transform import Rotation

    from cpmlang.geometry.poses import pose_from, transform_points

    out = np.array(poses, dtype=np.float64)
    if kind == "shift_cm":
        out[1][:3, 3] += magnitude / 100.0 * np.array([np.cos(direction), np.sin(direction), 0.0])
    elif kind == "tilt_deg":
        pivot = transform_points(out[1], centre[None])[0]
        turn = Rotation.from_rotvec(np.radians(magnitude) * np.array([np.cos(axis), np.sin(axis), 0.0])).as_matrix()
        out[1] = pose_from(turn, pivot - turn @ pivot) @ out[1]
    elif kind != "none":
        raise ValueError(f"unknown perturbation {kind!r}")
    return out


def run_case(task_name: str, function: str, anchor: str, seed: int) -> dict:
    """Every perturbation of one case, simulated and scored: {"scores": [...], "successes": [...]}."""
    from cpmlang.sim import TaskSimulator, make_scene
    from cpmlang.tasks import get_task

    task = get_task(task_name)
    scene = make_scene(function, anchor, seed)
    simulator = TaskSimulator(scene)
    case = {"function": function, "anchor": anchor, "seed": seed, "scores": None, "successes": None}
    for attempt in range(EXPERT_ATTEMPTS):  # as the data generator does: keep an expert draw that succeeds
        poses = task.expert_poses(scene, **task.draw_params(np.random.default_rng([seed, attempt])))
        expert = task.score(simulator, poses)
        if expert.success:
            break
    case["expert_attempts"] = attempt + 1
    if not expert.success:
        return case  # no successful expert draw: the case is left out of the means (and counted)
    draw = np.random.default_rng([seed, 15])
    direction, axis = float(draw.uniform(0, 2 * np.pi)), float(draw.uniform(0, 2 * np.pi))
    scores, successes = [float(expert.score)], [True]
    for kind, magnitude in perturbations()[1:]:
        result = task.score(simulator, perturb_end(poses, simulator.centre, kind, magnitude, direction, axis))
        scores.append(float(result.score))
        successes.append(bool(result.success))
    case.update(scores=scores, successes=successes)
    return case


def run_sensitivity(out_dir: str | Path | None = None, seeds: int = 2, cache: str | Path | None = None, log=print) -> dict:
    """Run :data:`GROUPS` x ``seeds`` cases; write ``<out_dir>/world-sensitivity.{json,md}``.

    ``cache``: a folder of per-case JSON files, so a killed run resumes where it stopped.
    """
    import json

    from cpmlang.bench.intervals import bootstrap_interval
    from cpmlang.bench.report import write_result
    from cpmlang.files import atomic_write_text

    cache_dir = Path(cache) if cache else None
    if cache_dir:
        cache_dir.mkdir(parents=True, exist_ok=True)
    groups: dict[str, dict] = {}
    for (task, group), pairs in GROUPS.items():
        cases = []
        for function, anchor in pairs:
            for seed in range(seeds):
                path = cache_dir / f"{task}-{function}-{anchor}-{seed}.json" if cache_dir else None
                if path and path.exists():
                    cases.append(json.loads(path.read_text()))
                    continue
                case = run_case(task, function, anchor, seed)
                if path:
                    atomic_write_text(path, json.dumps(case))
                cases.append(case)
            log(f"{task} {group}: {function} into {anchor} done")
        kept = [c for c in cases if c["scores"] is not None]
        scores = np.array([c["scores"] for c in kept])  # (cases, perturbations)
        wins = np.array([c["successes"] for c in kept], dtype=float)
        rows = []
        for j, (kind, magnitude) in enumerate(perturbations() if kept else []):
            drop = scores[:, 0] - scores[:, j]
            rows.append(
                {
                    "kind": kind,
                    "magnitude": magnitude,
                    "score": float(scores[:, j].mean()),
                    "score_ci": bootstrap_interval(scores[:, j]),
                    "success": float(wins[:, j].mean()),
                    "drop": float(drop.mean()),
                    "drop_ci": bootstrap_interval(drop),
                }
            )
        groups[f"{task}/{group}"] = {
            "task": task,
            "group": group,
            "pairs": pairs,
            "cases": cases,
            "kept": len(kept),
            "no_expert_success": len(cases) - len(kept),
            "rows": rows,
        }
    data = {
        "protocol": {"seeds": seeds, "shifts_cm": list(SHIFTS_CM), "tilts_deg": list(TILTS_DEG)},
        "groups": groups,
    }
    write_result(
        "world-sensitivity", data, _markdown(data), out_dir, command=f"cpmlang bench world --sensitivity --seeds {seeds}"
    )
    return data


def _markdown(data: dict) -> str:
    lines = [
        "# World sensitivity: the score of the expert's trajectory with its end pose off",
        "",
        "Protocol (fixed before the run):",
        "",
        *protocol_bullets(__doc__, "Protocol (fixed before the run):"),
        "",
        "| task / anchors | cases | end pose | mean score [95% CI] | success | drop from the expert's [95% CI] |",
        "|---|---:|---|---|---:|---|",
    ]
    for name, group in data["groups"].items():
        for row in group["rows"]:
            what = {
                "none": "expert's",
                "shift_cm": f"moved {row['magnitude']:g} cm",
                "tilt_deg": f"turned {row['magnitude']:g} deg",
            }
            low, high = row["score_ci"]
            dlow, dhigh = row["drop_ci"]
            drop = "-" if row["kind"] == "none" else f"{row['drop']:.1f} [{dlow:.1f}, {dhigh:.1f}]"
            lines.append(
                f"| {name} | {group['kept']} | {what[row['kind']]} | {row['score']:.1f} [{low:.1f}, {high:.1f}] | "
                f"{100 * row['success']:.0f}% | {drop} |"
            )
    left_out = [f"{name}: {g['no_expert_success']}" for name, g in data["groups"].items() if g["no_expert_success"]]
    if left_out:
        lines += ["", "Cases without a successful expert draw (left out): " + ", ".join(left_out) + "."]
    return "\n".join(lines)
