"""``cpmlang run --explain``: each primitive's samples alone beside the composition (paper fig. 4)."""

from __future__ import annotations

import numpy as np

from cpmlang.compose.sampler import ComposedSampler
from cpmlang.models.sampling import DEFAULT_SAMPLER, get_sampler

__all__ = ["explain"]

ANCHOR_COLOUR = "0.6"
PART_COLOUR = "black"  # the two parts a panel's constraint names
START_ALPHA = 0.12
# tab10 without its grey (A's colour) and olive: one colour per sample.
SAMPLE_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:cyan")
FIGURE_HEIGHT = 4.6  # inches


def _caption(term, constraint) -> str:
    """``align(rim(F), rim(A))`` over ``weight 1, sampled alone``."""
    expression = constraint.expression() if constraint is not None else term.relation
    return f"{expression}\nweight {term.weight:g}, sampled alone"


def explain(
    terms,
    scene,
    path: str,
    num_samples: int = 5,
    seed: int = 0,
    sampler: str = DEFAULT_SAMPLER,
    steps: int | None = None,
    *,
    constraints=None,
    skill: str | None = None,
) -> None:
    """Draw, per used constraint, samples of its primitive alone, and samples of the composition.

    Each panel shows A's points (grey), F's points at the end pose of every sample (one colour
    per sample) and, faint, at the start pose; a legend says which is which. The rank order is
    not applied here.

    Args:
        terms: the used constraints' :class:`~cpmlang.compose.sampler.ConstraintTerm`.
        constraints: the matching :class:`~cpmlang.lang.graph.Constraint` objects (same order
            as ``terms``, e.g. ``RunResult.used``); when given, each panel's caption is the
            constraint as written (``align(rim(F), rim(A))``) and its two parts are drawn in
            black: A's part, and F's part at the end poses.
        skill: the skill's name, for the figure title and the composition panel's caption.

    Analytic constraints (``clear``, ...) have no panel, and the composition panel composes the
    learned primitives without their guidance.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    terms = list(terms)
    constraints = list(constraints) if constraints is not None else [None] * len(terms)
    if len(constraints) != len(terms):
        raise ValueError(f"explain: {len(constraints)} constraints for {len(terms)} terms")
    spec = get_sampler(sampler, steps)
    composition = ComposedSampler(terms)
    panels = [(_caption(t, c), ComposedSampler([t]), c) for t, c in zip(terms, constraints)]
    steps_used = spec.steps or composition.schedule.num_steps
    panels.append(
        (
            f"composition{': ' + skill if skill else ''} ({len(terms)} constraint{'s' if len(terms) != 1 else ''})\n"
            f"sampler {spec.name}, {steps_used} steps",
            composition,
            None,
        )
    )
    figure = plt.figure(figsize=(max(3.6 * len(panels), 8.0), FIGURE_HEIGHT))
    anchor = scene.anchor.points
    function = scene.function.points
    cloud = [anchor]
    drawn = []
    for caption, composed, constraint in panels:
        poses = composed.sample(num_samples, seed=seed, sampler=spec).numpy()
        drawn.append((caption, poses, constraint))
        cloud += [function @ p[1, :3, :3].T + p[1, :3, 3] for p in poses]
    everything = np.concatenate(cloud)
    centre = np.median(everything, axis=0)
    # Frame the bulk of the points; a stray sample should not shrink every panel.
    radius = float(np.clip(np.percentile(np.abs(everything - centre), 98), 0.08, 0.3))
    colours = lambda k: SAMPLE_COLOURS[k % len(SAMPLE_COLOURS)]  # noqa: E731
    highlighted = False
    for index, (caption, poses, constraint) in enumerate(drawn):
        axes = figure.add_subplot(1, len(panels), index + 1, projection="3d")
        axes.scatter(*anchor[::3].T, s=1, c=ANCHOR_COLOUR)
        function_part = None
        if constraint is not None:
            highlighted = True
            anchor_part = scene.anchor.points[scene.anchor.part_masks[:, scene.anchor.part_names.index(constraint.anchor_part)]]
            axes.scatter(*anchor_part[:: max(1, len(anchor_part) // 600)].T, s=2, c=PART_COLOUR, alpha=0.6)
            function_part = function[scene.function.part_masks[:, scene.function.part_names.index(constraint.function_part)]]
            function_part = function_part[:: max(1, len(function_part) // 300)]
        for k, pose in enumerate(poses):
            for key, alpha in ((0, START_ALPHA), (1, 0.8)):
                moved = function[::3] @ pose[key, :3, :3].T + pose[key, :3, 3]
                axes.scatter(*moved.T, s=1, color=colours(k), alpha=alpha)
            if function_part is not None:
                part = function_part @ pose[1, :3, :3].T + pose[1, :3, 3]
                axes.scatter(*part.T, s=2, color=PART_COLOUR, alpha=0.6)
        for setter, c in zip((axes.set_xlim, axes.set_ylim, axes.set_zlim), centre):
            setter(c - radius, c + radius)
        axes.set_title(caption, fontsize=9)
        axes.set_axis_off()

    def dot(colour, alpha=1.0):
        return Line2D([], [], linestyle="none", marker="o", markersize=5, color=colour, alpha=alpha)

    legend = [
        (dot(ANCHOR_COLOUR), f"A ({scene.anchor.category or 'anchor'}) points"),
        (dot(colours(0)), "F at the end pose, one colour per sample"),
        (dot(colours(0), 0.3), "F at the start pose (faint, same colour)"),
    ]
    if highlighted:
        legend.append((dot(PART_COLOUR), "the parts the panel's constraint names (A's; F's at the end pose)"))
    columns = 2 if len(panels) <= 2 else len(legend)
    rows = -(-len(legend) // columns)
    figure.legend(*zip(*legend), loc="lower center", ncol=columns, fontsize=8, frameon=False)
    figure.suptitle(
        f"{skill or 'skill'}: each constraint's primitive sampled alone, then all composed\n"
        f"F: {scene.function.category or 'function'}, A: {scene.anchor.category or 'anchor'}; "
        f"{num_samples} samples per panel (seed {seed}), not ranked",
        fontsize=10,
    )
    # tight_layout sees neither the figure legend nor, beside 3-D axes, the title: keep room.
    figure.tight_layout(rect=(0, (0.15 + 0.22 * rows) / FIGURE_HEIGHT, 1, 1 - 0.45 / FIGURE_HEIGHT))
    figure.savefig(path, dpi=110)
    plt.close(figure)
