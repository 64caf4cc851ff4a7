"""Pictures of scenes and trajectories (matplotlib, Agg: no screen needed).

* :func:`draw_scene`: both point clouds coloured by part, with a legend, from two viewpoints.
* :func:`draw_trajectory`: A's points, F's points at the start (blue) and at the end (red) of a
  trajectory, a few faint waypoints between them and the path of F's centre, with a legend and a
  title naming the skill, the sample's rank and its score when given.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpmlang.geometry.se3 import interpolate
from cpmlang.scene import Scene

__all__ = ["draw_scene", "draw_trajectory", "trajectory_title"]

VIEWS = ((25, -60), (70, 30))  # (elevation, azimuth) of the two panels
PART_COLOURS = {
    "rim": "tab:red",
    "body": "tab:blue",
    "handle": "tab:green",
    "bottom": "tab:purple",
    "head": "tab:orange",
    "tip": "tab:red",
}
MAX_DRAWN = 1500  # points per cloud: enough to see shapes, few enough for a fast file


def _figure(title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(11, 5.2))
    axes = [figure.add_subplot(1, 2, k + 1, projection="3d") for k in range(2)]
    figure.suptitle(title)
    return plt, figure, axes


def _thin(points: np.ndarray, count: int = MAX_DRAWN) -> np.ndarray:
    if len(points) <= count:
        return np.arange(len(points))
    return np.linspace(0, len(points) - 1, count).astype(int)


def _finish(plt, figure, axes, clouds: list[np.ndarray], path, legend_rows: int = 1) -> None:
    from matplotlib.ticker import MaxNLocator

    everything = np.concatenate(clouds)
    centre = 0.5 * (everything.min(0) + everything.max(0))
    half = 0.5 * (everything.max(0) - everything.min(0)).max() + 0.01
    for ax, (elevation, azimuth) in zip(axes, VIEWS):
        ax.view_init(elevation, azimuth)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(max(0.0, centre[2] - half), max(0.0, centre[2] - half) + 2 * half)
        ax.set_box_aspect((1, 1, 1))
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_locator(MaxNLocator(5))  # a few round ticks, not a crowd of labels
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    # Keep the bottom free for the figure legend (tight_layout does not see figure legends).
    figure.tight_layout(rect=(0, 0.045 + 0.035 * legend_rows, 1, 1))
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _part_label(observation, index: int) -> str | None:
    """The most specific part of a point (a tip point is also a head point: show 'tip')."""
    names = [n for j, n in enumerate(observation.part_names) if observation.part_masks[index, j]]
    if not names:
        return None
    return min(names, key=lambda n: observation.part_masks[:, observation.part_names.index(n)].sum())


def draw_scene(scene: Scene, path: str | Path) -> None:
    """Save a PNG of both objects' points, coloured by part, from two viewpoints."""
    plt, figure, axes = _figure(f"A: {scene.anchor.category or 'anchor'}   F: {scene.function.category or 'function'}")
    clouds = []
    for role, marker in (("anchor", "o"), ("function", "^")):
        observation = scene.role(role)
        keep = _thin(observation.points)
        points = observation.points[keep]
        clouds.append(points)
        labels = np.array([_part_label(observation, i) or "unlabelled" for i in keep])
        for name in dict.fromkeys(labels):
            chosen = labels == name
            colour = PART_COLOURS.get(name, "tab:gray")
            for ax in axes:
                ax.scatter(*points[chosen].T, s=2, c=colour, marker=marker, label=f"{role[0].upper()}: {name}")
    handles, names = axes[0].get_legend_handles_labels()
    columns = min(6, len(names))
    figure.legend(handles, names, loc="lower center", ncol=columns, markerscale=4, fontsize=8)
    _finish(plt, figure, axes, clouds, path, legend_rows=-(-len(names) // columns))


START_COLOUR = "tab:blue"
END_COLOUR = "tab:red"
WAYPOINT_COLOUR = "tab:purple"


def trajectory_title(scene: Scene, skill: str | None = None, rank: int | None = None, score: float | None = None) -> str:
    """``pour, sample rank 0, score 97/100`` over ``F (mug) moving relative to A (bowl)``."""
    motion = f"F ({scene.function.category or 'function'}) moving relative to A ({scene.anchor.category or 'anchor'})"
    first = [str(skill)] if skill else []
    if rank is not None:
        first.append(f"sample rank {int(rank)}")
    if score is not None:
        first.append(f"score {float(score):.0f}/100")
    return ", ".join(first) + "\n" + motion if first else motion


def draw_trajectory(
    scene: Scene,
    poses_or_waypoints,
    path: str | Path,
    num_shown: int = 5,
    *,
    rank: int | None = None,
    score: float | None = None,
    skill: str | None = None,
) -> None:
    """Save a PNG of A and of F moved along a trajectory, with a legend.

    F is drawn solid at the start pose (blue) and at the end pose (red); ``num_shown - 2``
    waypoints between them are drawn faint and thinned, and a dashed line is the path of F's
    centre (the origin of its frame) through every waypoint.

    Args:
        poses_or_waypoints: key poses (2, 4, 4) (interpolated here about F's observed centroid)
            or waypoints (K, 4, 4), as in docs/formats.md, Conventions.
        num_shown: how many poses of F to draw, start and end included.
        rank: the sample's rank (0 is the best ranked), shown in the title when given.
        score: the sample's simulated score out of 100, shown in the title when given.
        skill: the skill's name, shown in the title when given.
    """
    poses = np.asarray(poses_or_waypoints, dtype=np.float64)
    centre = scene.function.centroid
    if len(poses) == 2:
        poses = interpolate(poses[0], poses[1], np.linspace(0, 1, max(num_shown, 2)), center=centre)
    shown = poses[np.unique(np.linspace(0, len(poses) - 1, max(num_shown, 2)).round().astype(int))]
    plt, figure, axes = _figure(trajectory_title(scene, skill, rank, score))
    anchor = scene.anchor.points[_thin(scene.anchor.points)]
    function = scene.function.points.astype(np.float64)
    solid = function[_thin(function, MAX_DRAWN // 2)]
    faint = function[_thin(function, MAX_DRAWN // 8)]
    centres = poses[:, :3, :3] @ centre + poses[:, :3, 3]
    clouds = [anchor, centres]
    for ax in axes:
        ax.scatter(*anchor.T, s=2, c="0.6", label="A (anchor) points")
    for k, pose in enumerate(shown[1:-1]):
        moved = faint @ pose[:3, :3].T + pose[:3, 3]
        clouds.append(moved)
        for ax in axes:
            ax.scatter(*moved.T, s=2, color=WAYPOINT_COLOUR, alpha=0.25, label="F at waypoints (faint)" if k == 0 else None)
    for ax in axes:
        ax.plot(*centres.T, "--", color="black", linewidth=1.2, label="path of F's centre")
    for pose, colour, label in ((shown[0], START_COLOUR, "F at start"), (shown[-1], END_COLOUR, "F at end")):
        moved = solid @ pose[:3, :3].T + pose[:3, 3]
        clouds.append(moved)
        for ax in axes:
            ax.scatter(*moved.T, s=2, color=colour, depthshade=False, label=label)
    handles, names = axes[0].get_legend_handles_labels()
    legend = figure.legend(handles, names, loc="lower center", ncol=len(names), markerscale=4, fontsize=8)
    for handle in legend.legend_handles:  # the faint waypoints stay legible in the legend
        handle.set_alpha(max(0.5, handle.get_alpha() or 1.0))
    _finish(plt, figure, axes, clouds, path)
