"""``cpmlang bench robot``: how often the Panda can execute CPM's trajectories, and what it scores.

Protocol (fixed before the run):

* **cases**: for each task, ``cases`` fresh scenes of the current world (``make_scene``), the
  task's function categories taken in turn with its anchor categories in turn, scene seeds
  :data:`SEED_BASE` + i: novel instances of the training categories (no dataset draws these
  seeds; the shipped primitives' data were drawn by the data generator's own seeds). The arm's
  settings were chosen on other scenes (:data:`DEVELOPMENT_SEED_BASE` + i), never on these;
* **trajectories**: the shipped primitives composed as ``cpmlang run`` composes them (the
  task's skill, the default sampler), ``samples`` per case, seed = the case's index;
* **execution**: :func:`cpmlang.robot.execute_trajectory` on every sample (base chosen, seed
  0), the fingers holding F by friction; with ``--hold constraint`` (a second report,
  ``robot-constraint``) F welded to the hand once grasped, which separates what the grasp,
  kinematics and planning allow from what Bullet's friction holds;
* **measures**: the share of samples the arm executes, overall and of the sampler's rank 0,
  with 95% bootstrap intervals over cases (:mod:`cpmlang.bench.intervals`); each outcome's
  count; on the executed samples, the executed score against the teleported one (F moved
  alone, the score ``cpmlang eval`` gives) as a paired difference per case with its interval;
  the same for the rank 0 of ``cpmlang run --robot`` (the sampler's first executable sample:
  what a user of ``--robot`` is given), on which issue 17's targets are read; seconds per
  execution (median, wall clock) in one process, and the CPU seconds of an executed sample
  (median; planning, physics and scoring), the timing target's measure, which a loaded
  machine does not inflate;
* **videos**: per task, the first executed success and the first failure seen in physics (an
  executed sample that fails its task, or F slipping or dropped, or the arm hitting A while
  moving), in ``<out>/robot/``.

Per-case results are kept in ``cache`` (one JSON file per case), so a killed run resumes.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["run_robot_benchmark", "SEED_BASE"]

SEED_BASE = 700_000
# Scenes DEVELOPMENT_SEED_BASE + i are the development cases: the arm's settings (grip force,
# servo gains, the opening, F resting until grasped) were chosen looking at them, never at
# the test scenes above.
DEVELOPMENT_SEED_BASE = 900_000


def _case_scenes(task, count: int, seed_base: int = SEED_BASE):
    from cpmlang.sim import make_scene

    anchors = task.anchor_categories
    for index in range(count):
        function = task.function_categories[index % len(task.function_categories)]
        anchor = anchors[(index // len(task.function_categories)) % len(anchors)]
        yield index, function, anchor, make_scene(function, anchor, seed_base + index)


def _run_case(task, graph, primitives, index: int, scene, samples: int, hold: str) -> dict:
    from cpmlang.compose.pipeline import run_skill
    from cpmlang.robot import execute_trajectory

    poses = run_skill(graph, scene, samples, seed=index, primitives=primitives).poses
    executions = []
    for rank, sample in enumerate(poses):
        result = execute_trajectory(scene, sample, task, seed=0, hold=hold)
        executions.append({"rank": rank, **result.to_dict()})
    return {"index": index, "executions": executions, "poses": poses.tolist()}  # full precision: the videos re-execute them


DEFAULT_CACHE = "runs/robot"


def run_robot_benchmark(
    cases: dict[str, int],
    samples: int = 5,
    out_dir=None,
    cache: str | Path = DEFAULT_CACHE,
    log: Callable[[str], None] | None = None,
    hold: str = "friction",
) -> dict:
    """Run the protocol (module docstring); write ``<out>/robot.json`` and ``robot.md`` (with
    ``hold="constraint"``: ``robot-constraint``) and the videos in ``<out>/robot/``; return the
    data.

    Args:
        cases: test scenes per task, e.g. ``{"pour": 10, "safe_place": 10}``.
        samples: trajectories per case.
        out_dir: results folder (default ``results/``).
        cache: per-case results (a rerun resumes); ``<cache>-constraint`` for the other hold.
        hold: ``friction`` (``robot.md``) or ``constraint`` (``robot-constraint.md``).
    """
    from cpmlang.bench.report import write_result
    from cpmlang.compose.pipeline import load_primitives
    from cpmlang.files import atomic_write_text
    from cpmlang.paths import results_dir
    from cpmlang.tasks import get_task, load_task_skill

    command = _command(cases, samples, out_dir, cache, hold)
    out = Path(out_dir) if out_dir else results_dir()
    report = "robot" if hold == "friction" else f"robot-{hold}"
    cache = Path(cache) if hold == "friction" else Path(f"{cache}-{hold}")
    cache.mkdir(parents=True, exist_ok=True)
    per_task = {}
    for name, count in cases.items():
        task, graph = get_task(name), load_task_skill(name)
        primitives = load_primitives([c.relation for c in graph.constraints])
        rows = []
        for index, function, anchor, scene in _case_scenes(task, count):
            path = cache / f"{name}-{index:04d}.json"
            if path.exists():
                row = json.loads(path.read_text())
            else:
                row = {"function": function, "anchor": anchor, **_run_case(task, graph, primitives, index, scene, samples, hold)}
                atomic_write_text(path, json.dumps(row) + "\n")
            rows.append(row)
            if log:
                outcomes = ", ".join(e["outcome"] for e in row["executions"])
                log(f"{name} case {index} ({function} -> {anchor}): {outcomes}")
        per_task[name] = {"cases": rows, "summary": _summarise(rows)}
        per_task[name]["videos"] = _videos(task, rows, out / "robot", log, hold)
    data = {
        "samples": samples,
        "cases": cases,
        "seed_base": SEED_BASE,
        "tasks": {n: {"summary": t["summary"], "videos": t["videos"]} for n, t in per_task.items()},
    }
    data["per_case"] = {n: [_compact(row) for row in t["cases"]] for n, t in per_task.items()}
    data["hold"] = hold
    write_result(report, data, _markdown(data), out, command=command)
    return data


def _command(cases: dict[str, int], samples: int, out_dir, cache, hold: str) -> str:
    """The command line that reruns this benchmark, non-default folders included."""
    command = f"cpmlang bench robot --pour-cases {cases.get('pour', 0)} --safe-place-cases {cases.get('safe_place', 0)} --samples {samples}"
    if hold != "friction":
        command += f" --hold {hold}"
    if Path(cache) != Path(DEFAULT_CACHE):
        command += f" --cache {cache}"
    if out_dir is not None:
        command += f" --out {out_dir}"
    return command


def _compact(row: dict) -> dict:
    keys = ("rank", "outcome", "message", "waypoint", "score", "success", "teleported_score", "seconds", "cpu_seconds")
    return {
        "index": row["index"],
        "function": row["function"],
        "anchor": row["anchor"],
        "executions": [{k: e.get(k) for k in keys} for e in row["executions"]],
    }


def _cpu(summary: dict) -> str:
    value = summary.get("cpu_seconds_executed_median")
    return "n/a" if value is None else f"{value:.1f}"


def _summarise(rows: list[dict]) -> dict:
    from cpmlang.bench.intervals import bootstrap_interval, verdict
    from cpmlang.robot import OUTCOMES

    executable = np.array([np.mean([e["outcome"] == "executed" for e in row["executions"]]) for row in rows])
    rank0 = np.array([float(row["executions"][0]["outcome"] == "executed") for row in rows])
    executions = [e for row in rows for e in row["executions"]]
    outcomes = {name: sum(e["outcome"] == name for e in executions) for name in OUTCOMES}
    # Per case: the mean executed-minus-teleported score over its executed samples.
    differences = [
        np.mean([e["score"] - e["teleported_score"] for e in row["executions"] if e["outcome"] == "executed"])
        for row in rows
        if any(e["outcome"] == "executed" for e in row["executions"])
    ]
    executed = [e for e in executions if e["outcome"] == "executed"]
    seconds = [sum(e["seconds"].values()) for e in executions]
    # `cpmlang run --robot`'s rank 0: the sampler's first executable sample, when there is one.
    robot_rank0 = [next((e for e in row["executions"] if e["outcome"] == "executed"), None) for row in rows]
    robot_executable = np.array([e is not None for e in robot_rank0], float)
    robot_differences = np.array([e["score"] - e["teleported_score"] for e in robot_rank0 if e is not None])
    summary = {
        "cases": len(rows),
        "executions": len(executions),
        "executable": float(executable.mean()),
        "executable_interval": bootstrap_interval(executable),
        "rank0_executable": float(rank0.mean()),
        "rank0_executable_interval": bootstrap_interval(rank0),
        "robot_rank0_executable": float(robot_executable.mean()),
        "robot_rank0_executable_interval": bootstrap_interval(robot_executable),
        "outcomes": outcomes,
        "seconds_median": float(np.median(seconds)),
        "seconds_executed_median": float(np.median([sum(e["seconds"].values()) for e in executed])) if executed else None,
        # The target's measure (seconds of CPU): unlike the wall clock it does not grow with the load.
        "cpu_seconds_executed_median": (
            float(np.median([sum(e["cpu_seconds"].values()) for e in timed]))
            if (timed := [e for e in executed if e.get("cpu_seconds")])
            else None
        ),
    }
    if executed:
        summary |= {
            "executed_score": float(np.mean([e["score"] for e in executed])),
            "teleported_score": float(np.mean([e["teleported_score"] for e in executed])),
            "executed_success": float(np.mean([e["success"] for e in executed])),
            "difference": float(np.mean(differences)),
            "difference_interval": bootstrap_interval(np.array(differences)),
        }
        summary["difference_verdict"] = verdict(summary["difference_interval"])
        summary |= {
            "robot_rank0_executed_score": float(np.mean([e["score"] for e in robot_rank0 if e is not None])),
            "robot_rank0_teleported_score": float(np.mean([e["teleported_score"] for e in robot_rank0 if e is not None])),
            "robot_rank0_difference": float(robot_differences.mean()),
            "robot_rank0_difference_interval": bootstrap_interval(robot_differences),
        }
        summary["robot_rank0_difference_verdict"] = verdict(summary["robot_rank0_difference_interval"])
    return summary


def _videos(task, rows: list[dict], folder: Path, log, hold: str) -> dict:
    """Re-execute the first success and the first failure with a video (deterministic, so the
    same execution as measured)."""
    from cpmlang.robot import execute_trajectory
    from cpmlang.sim import make_scene

    # A failure worth watching happened in physics: an executed failure, a slip, a drop, a
    # collision seen in the run (a plan that never ran has nothing to show).
    wanted = {
        "success": lambda e: e["outcome"] == "executed" and e["success"],
        "failure": lambda e: (
            (e["outcome"] == "executed" and not e["success"])
            or (e["outcome"] in ("slipped", "dropped") or (e["outcome"] == "collision" and "physics" in e["seconds"]))
        ),
    }
    videos = {}
    for label, test in wanted.items():
        found = next(((row, e) for row in rows for e in row["executions"] if test(e)), None)
        if found is None:
            continue
        row, execution = found
        scene = make_scene(row["function"], row["anchor"], SEED_BASE + row["index"])
        suffix = "" if hold == "friction" else f"-{hold}"
        path = folder / f"{task.name}-{label}{suffix}.gif"
        again = execute_trajectory(scene, np.array(row["poses"][execution["rank"]]), task, seed=0, hold=hold, video=str(path))
        videos[label] = {
            "file": f"robot/{path.name}",
            "case": row["index"],
            "rank": execution["rank"],
            "outcome": again.outcome,
            "summary": again.summary(),
        }
        if log:
            log(f"{task.name} {label} video: {path} ({again.summary()})")
    return videos


def _interval(summary: dict, key: str, percent: bool = True) -> str:
    value, (low, high) = summary[key], summary[f"{key}_interval"]
    if percent:
        return f"{100 * value:.0f}% [{100 * low:.0f}, {100 * high:.0f}]"
    return f"{value:+.1f} [{low:+.1f}, {high:+.1f}]"


def _markdown(data: dict) -> str:
    from cpmlang.bench.report import protocol_header
    from cpmlang.robot import OUTCOMES

    lines = protocol_header("CPM's trajectories on a simulated Franka Panda", sys.modules[__name__], "Per-case results")
    lines += [
        "",
        "| task | cases | samples | executable | rank 0 executable | executed score | teleported score | executed - teleported "
        "| s per execution (median) | CPU s per executed sample (median) |",
        "|---|---:|---:|---|---|---:|---:|---|---:|---:|",
    ]
    for name, entry in data["tasks"].items():
        s = entry["summary"]
        executed = f"{s['executed_score']:.1f}" if "executed_score" in s else "n/a"
        teleported = f"{s['teleported_score']:.1f}" if "teleported_score" in s else "n/a"
        difference = f"{_interval(s, 'difference', percent=False)} ({s['difference_verdict']})" if "difference" in s else "n/a"
        lines.append(
            f"| {name} | {s['cases']} | {s['executions']} | {_interval(s, 'executable')} | {_interval(s, 'rank0_executable')} | "
            f"{executed} | {teleported} | {difference} | {s['seconds_median']:.1f} | {_cpu(s)} |"
        )
    lines += [
        "",
        "Rank 0 of `cpmlang run --robot` (the first executable sample of a case; the targets are read on it):",
        "",
        "| task | cases | executable | executed score | teleported score | executed - teleported |",
        "|---|---:|---|---:|---:|---|",
    ]
    for name, entry in data["tasks"].items():
        s = entry["summary"]
        if "robot_rank0_executable" not in s:
            continue
        if "robot_rank0_difference" in s:
            scores = f"{s['robot_rank0_executed_score']:.1f} | {s['robot_rank0_teleported_score']:.1f} | "
            scores += f"{_interval(s, 'robot_rank0_difference', percent=False)} ({s['robot_rank0_difference_verdict']})"
        else:
            scores = "n/a | n/a | n/a"
        lines.append(f"| {name} | {s['cases']} | {_interval(s, 'robot_rank0_executable')} | {scores} |")
    lines += ["", "Outcomes (every sample):", "", "| task | " + " | ".join(OUTCOMES) + " |", "|---|" + "---:|" * len(OUTCOMES)]
    for name, entry in data["tasks"].items():
        lines.append(f"| {name} | " + " | ".join(str(entry["summary"]["outcomes"][o]) for o in OUTCOMES) + " |")
    lines += ["", "Videos:", ""]
    for name, entry in data["tasks"].items():
        for label, video in entry["videos"].items():
            lines.append(
                f"- {name}, {label}: [{video['file']}]({video['file']}) (case {video['case']}, rank {video['rank']}: {video['summary']})"
            )
    return "\n".join(lines)
