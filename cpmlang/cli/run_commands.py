"""``cpmlang run`` (sample a skill's trajectories) and ``cpmlang demo`` (the fresh-install demo)."""

from __future__ import annotations

import math
import sys

from cpmlang.cli.arguments import MAX_SAMPLES, positive_int, samples_int, seed_int
from cpmlang.models.sampling import DEFAULT_SAMPLER, SAMPLERS
from cpmlang.robot import ROBOTS


def register(subparsers) -> None:
    run = subparsers.add_parser("run", help="sample trajectories of a skill by composing its primitives")
    run.add_argument("skill", help="a .cpm skill file")
    source = run.add_mutually_exclusive_group(required=True)
    source.add_argument("--scene", help="scene.npz (docs/formats.md, Scene file); without part keys it is segmented first")
    source.add_argument("--cloud", help="one point cloud of a whole table scene (.npz key 'points', or .ply)")
    run.add_argument("--function-near", default=None, help="with --cloud: x,y,z near the function object")
    run.add_argument("--anchor-near", default=None, help="with --cloud: x,y,z near the anchor object")
    run.add_argument(
        "--near",
        action="append",
        default=[],
        metavar="ROLE=X,Y,Z",
        help="with --cloud: a point near the object of one of the skill's further roles (B=0.1,0,0.05); repeatable",
    )
    run.add_argument(
        "--samples", type=samples_int, default=5, metavar="K", help=f"the number of trajectories, 1 to {MAX_SAMPLES} (default 5)"
    )
    run.add_argument("--seed", type=seed_int, default=0)
    run.add_argument(
        "--sampler",
        default=DEFAULT_SAMPLER,
        metavar="NAME",
        help="; ".join(f"{name}: {spec.description}" for name, spec in SAMPLERS.items()),
    )
    run.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        metavar="N",
        help="denoising steps, replacing the sampler's own (1 to the primitives' training steps, 200)",
    )
    run.add_argument(
        "--guidance-scale",
        type=float,
        default=None,
        metavar="S",
        help="scale of the analytic constraints' guidance during sampling (clear, above, upright, level), >= 0; "
        "0 turns it off (default: cpmlang.compose.analytic.GUIDANCE_SCALE)",
    )
    run.add_argument(
        "--projection-steps",
        type=int,
        default=None,
        metavar="N",
        help="at most N steps that move a sample still breaking an analytic constraint out of it after sampling, "
        ">= 0; 0 turns the projection off (default: cpmlang.compose.analytic.PROJECTION_STEPS)",
    )
    run.add_argument("--out", default=None, help="trajectory file (default: <skill>-traj.json)")
    run.add_argument(
        "--save-scene",
        default=None,
        metavar="OUT.npz",
        help="write the scene the skill ran on (with the segmenter's part masks when it segmented) to inspect, show or score",
    )
    run.add_argument("--segmenter", default=None, metavar="DIR", help="segmenter weights folder (default weights/segmenter)")
    run.add_argument("--render", default=None, help="picture of the rank-0 trajectory (PNG)")
    run.add_argument(
        "--export",
        default=None,
        metavar="OUT.glb",
        help="3-D scene of A and every sample's trajectory (.glb or .gltf) to look at in any glTF viewer",
    )
    run.add_argument("--explain", default=None, help="picture of each primitive's samples beside the composition (PNG)")
    run.add_argument(
        "--threads", type=positive_int, default=1, help="torch threads (default 1: measured fastest for the sampling loop)"
    )
    run.add_argument(
        "--robot",
        choices=ROBOTS,
        default=None,
        help="execute every sample on a simulated arm (cpmlang execute) and rank the executable ones first; "
        "the file records each sample's outcome",
    )
    run.set_defaults(func=_run)

    demo = subparsers.add_parser("demo", help="make a scene, pour from a mug into a bowl, simulate and score it")
    demo.add_argument("--out-dir", default="demo", help="where the scene, trajectory and picture go (default demo/)")
    demo.add_argument("--seed", type=seed_int, default=0)
    demo.add_argument(
        "--robot",
        choices=ROBOTS,
        default=None,
        help="also execute the rank-0 pour on a simulated arm and write a video (robot.gif)",
    )
    demo.set_defaults(func=_demo)


def refuse_overwriting_inputs(option: str, output: str | None, inputs: list[str]) -> None:
    """A usage error if the output file ``output`` of ``option`` is one of the command's inputs."""
    from pathlib import Path

    from cpmlang.errors import CpmError

    if output is None:
        return
    for source in inputs:
        if Path(output).resolve() == Path(source).resolve():
            raise CpmError(f"{option} {output}: that is an input of this command; it would be overwritten. Choose another path")


def _report_dropped(result) -> None:
    for constraint, reason in result.dropped:
        print(
            f"dropped optional constraint {constraint.relation}({constraint.function_part}(F), {constraint.anchor_part}(A)): {reason}",
            file=sys.stderr,
        )


def _role_hints(values: list[str]) -> dict:
    """``--near ROLE=X,Y,Z`` options as role -> point (a clear error for a malformed one)."""
    from cpmlang.cli.perception_commands import parse_point
    from cpmlang.errors import CpmError

    hints = {}
    for value in values:
        role, sep, point = value.partition("=")
        if not sep or not role.strip():
            raise CpmError(f"--near {value}: expected ROLE=X,Y,Z, e.g. B=0.1,0,0.05")
        hints[role.strip()] = parse_point(point, f"--near {role.strip()}")
    return hints


def _run(args) -> int:
    # Every input is checked before torch and the models load, so a bad one fails at once.
    from cpmlang.cli.perception_commands import describe_parts, parse_point, scene_from_input
    from cpmlang.errors import CpmError
    from cpmlang.lang import load_skill
    from cpmlang.lang.errors import MissingPartError, SkillErrors
    from cpmlang.models.sampling import get_sampler

    get_sampler(args.sampler, args.steps)  # an unknown name fails here, before any loading
    inputs = [p for p in (args.skill, args.scene, args.cloud) if p]
    for option, output in (
        ("--out", args.out),
        ("--save-scene", args.save_scene),
        ("--render", args.render),
        ("--explain", args.explain),
        ("--export", args.export),
    ):
        refuse_overwriting_inputs(option, output, inputs)
    if args.export:
        from cpmlang.sim.export import check_export_path

        check_export_path(args.export)  # a bad suffix fails before sampling
    graph = load_skill(args.skill)
    scene, predictions = scene_from_input(
        args.scene,
        args.cloud,
        parse_point(args.function_near, "--function-near"),
        parse_point(args.anchor_near, "--anchor-near"),
        args.segmenter,
        extra_roles=graph.extra_roles if args.cloud else (),
        extra_near=_role_hints(args.near),
    )
    scene_file = args.scene or args.cloud
    segmented = predictions is not None
    if segmented:
        print(f"segmented {scene_file}:\n" + describe_parts(scene, predictions))
    if args.save_scene:
        from cpmlang.scene import save_scene

        save_scene(scene, args.save_scene)
        print(f"wrote {args.save_scene}")
    import torch

    from cpmlang.compose.pipeline import default_output, run_skill, trajectory_document
    from cpmlang.trajectory import save_trajectory_document

    torch.set_num_threads(args.threads)
    try:
        if args.guidance_scale is not None and not (math.isfinite(args.guidance_scale) and args.guidance_scale >= 0):
            raise CpmError(f"--guidance-scale: expected a finite number >= 0, got {args.guidance_scale:g}")
        if args.projection_steps is not None and args.projection_steps < 0:
            raise CpmError(f"--projection-steps: expected a whole number >= 0, got {args.projection_steps}")
        result = run_skill(
            graph, scene, num_samples=args.samples, seed=args.seed, sampler=args.sampler, steps=args.steps,
            guidance_scale=args.guidance_scale, projection_steps=args.projection_steps,
        )  # fmt: skip
    except (MissingPartError, SkillErrors) as error:
        if not segmented:
            raise
        raise CpmError(
            f"{error}\n(the part masks are the segmenter's: it found no points of that part on that object; "
            "see the parts listed above, or give the scene its part keys)"
        ) from None
    _report_dropped(result)
    records = _rank_on_robot(result, scene, args.seed) if args.robot else None
    out = args.out or str(default_output(args.skill))
    document = trajectory_document(result, scene, args.skill, scene_file)
    for sample, record in zip(document["samples"], records or []):
        sample["execution"] = record
    save_trajectory_document(document, out)
    print(
        f"{graph.skill}: {len(result.poses)} samples in {result.seconds:.2f} s ({result.settings['name']}, {result.settings['steps']} steps); wrote {out}"
    )
    _report_analytic(result)
    if args.render:
        from cpmlang.sim.pictures import draw_trajectory

        draw_trajectory(scene, result.waypoints(0, scene), args.render, rank=0, skill=graph.skill)
        print(f"wrote {args.render}")
    if args.export:
        from cpmlang.sim.export import export_trajectories

        export_trajectories(scene, [result.waypoints(k, scene) for k in range(len(result.poses))], args.export)
        print(f"wrote {args.export}")
    if args.explain:
        from cpmlang.compose.explain import explain
        from cpmlang.compose.pipeline import build_terms

        explain(
            build_terms(result.used, scene, {t.relation: t.primitive for t in result.sampler.terms}, args.seed),
            scene,
            args.explain,
            num_samples=args.samples,
            seed=args.seed,
            sampler=args.sampler,
            steps=args.steps,
            constraints=[c for c in result.used if not c.is_analytic],  # a panel per learned primitive
            skill=graph.skill,
        )
        print(f"wrote {args.explain}")
    return 0


def _report_analytic(result) -> None:
    """One line per analytic constraint: how many samples keep it (those that break it are
    ranked after those that keep them all)."""
    guidance = result.sampler.guidance
    if guidance is None or not guidance.enabled:
        return
    import torch

    poses = torch.from_numpy(result.poses)
    with torch.no_grad():
        for term in guidance.terms:
            kept = int((term(poses, guidance.centre) <= 0).sum())
            note = "" if kept == len(poses) else " (the others are ranked last)"
            print(f"{term.relation}: {kept} of {len(poses)} samples keep it{note}")


def _rank_on_robot(result, scene, seed: int) -> list[dict]:
    """Execute every sample on the arm, put the executable ones first (in place), say how each
    went; the execution records in the new order."""
    from cpmlang.robot.execution import execution_record, rank_by_execution

    order, executions = rank_by_execution(scene, result.poses, seed=seed)
    result.poses, result.rank_scores = result.poses[order], result.rank_scores[order]
    for new, old in enumerate(order):
        print(f"rank {new} (sampled rank {old}) on the panda: {executions[old].summary()}")
    return [execution_record(executions[old]) for old in order]


def _demo(args) -> int:
    import time
    from pathlib import Path

    import torch

    from cpmlang.compose.pipeline import run_skill, trajectory_document
    from cpmlang.errors import CpmError
    from cpmlang.lang import load_skill
    from cpmlang.paths import skills_dir
    from cpmlang.scene import save_scene
    from cpmlang.sim import make_scene
    from cpmlang.sim.pictures import draw_trajectory
    from cpmlang.tasks import score_trajectory
    from cpmlang.trajectory import save_trajectory_document

    torch.set_num_threads(1)
    start = time.perf_counter()
    out = Path(args.out_dir)
    if out.exists() and not out.is_dir():
        raise CpmError(
            f"{out}: exists and is not a folder; the demo writes its scene, trajectory and picture "
            "into a folder: remove the file or pass --out-dir DIR"
        )
    out.mkdir(parents=True, exist_ok=True)
    scene = make_scene("mug", "bowl", args.seed)
    save_scene(scene, out / "scene.npz")
    print(f"1. scene: a mug (F) and a bowl (A), seed {args.seed} -> {out / 'scene.npz'}")
    skill = skills_dir() / "pour.cpm"
    graph = load_skill(skill)
    result = run_skill(graph, scene, num_samples=5, seed=args.seed)
    _report_dropped(result)
    save_trajectory_document(trajectory_document(result, scene, str(skill), str(out / "scene.npz")), out / "traj.json")
    print(f"2. ran {skill.name}: 5 samples in {result.seconds:.1f} s -> {out / 'traj.json'}")
    trial = score_trajectory(scene, "pour", result.poses[0])
    draw_trajectory(scene, result.waypoints(0, scene), out / "pour.png", rank=0, score=trial.score, skill=graph.skill)
    print(f"3. simulated the rank-0 pour in PyBullet: score {trial.score:.0f}/100, {'success' if trial.success else 'failure'}")
    print(f"4. picture -> {out / 'pour.png'}   (total {time.perf_counter() - start:.0f} s)")
    if args.robot:
        from cpmlang.robot import execute_trajectory

        execution = execute_trajectory(scene, result.poses[0], "pour", seed=args.seed, video=str(out / "robot.gif"))
        print(f"5. the rank-0 pour on a simulated Franka Panda: {execution.summary()} -> {out / 'robot.gif'}")
    return 0
