"""Pictures of scenes and trajectories (matplotlib, Agg: no screen needed).

* :func:`draw_scene`: both point clouds coloured by part, with a legend, from two viewpoints.
* :func:`draw_trajectory`: A's points, and F's points at the start, at a few waypoints and at
  the end, coloured from light to dark along the motion.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpmlang.geometry.se3 import interpolate
from cpmlang.scene import Scene

__all__ = ["draw_scene", "draw_trajectory"]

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


def _finish(plt, figure, axes, clouds: list[np.ndarray], path) -> None:
    everything = np.concatenate(clouds)
    centre = 0.5 * (everything.min(0) + everything.max(0))
    half = 0.5 * (everything.max(0) - everything.min(0)).max() + 0.01
    for ax, (elevation, azimuth) in zip(axes, VIEWS):
        ax.view_init(elevation, azimuth)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(max(0.0, centre[2] - half), max(0.0, centre[2] - half) + 2 * half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout()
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
    plt, figure, axes = _figure(
        f"A: {scene.anchor.category or 'anchor'}   F: {scene.function.category or 'function'}"
    )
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
    figure.legend(handles, names, loc="lower center", ncol=min(6, len(names)), markerscale=4, fontsize=8)
    _finish(plt, figure, axes, clouds, path)


def draw_trajectory(scene: Scene, poses_or_waypoints, path: str | Path, num_shown: int = 5) -> None:
    """Save a PNG of A and of F moved along a trajectory.

    Args:
        poses_or_waypoints: key poses (2, 4, 4) (interpolated here about F's observed centroid)
            or waypoints (K, 4, 4), in the DESIGN section 1 convention.
        num_shown: how many poses of F to draw, start and end included.
    """
    poses = np.asarray(poses_or_waypoints, dtype=np.float64)
    if len(poses) == 2:
        poses = interpolate(poses[0], poses[1], np.linspace(0, 1, num_shown), center=scene.function.centroid)
    shown = poses[np.unique(np.linspace(0, len(poses) - 1, num_shown).round().astype(int))]
    plt, figure, axes = _figure(
        f"F ({scene.function.category or 'function'}) moving relative to A ({scene.anchor.category or 'anchor'})"
    )
    anchor = scene.anchor.points[_thin(scene.anchor.points)]
    function = scene.function.points[_thin(scene.function.points, MAX_DRAWN // 2)].astype(np.float64)
    clouds = [anchor]
    shades = plt.get_cmap("viridis")(np.linspace(0.15, 0.95, len(shown)))
    for ax in axes:
        ax.scatter(*anchor.T, s=2, c="tab:gray", label="A")
    for k, (pose, shade) in enumerate(zip(shown, shades)):
        moved = function @ pose[:3, :3].T + pose[:3, 3]
        clouds.append(moved)
        label = "F start" if k == 0 else "F end" if k == len(shown) - 1 else ("F waypoints" if k == 1 else None)
        for ax in axes:
            ax.scatter(*moved.T, s=2, color=shade, label=label)
    handles, names = axes[0].get_legend_handles_labels()
    figure.legend(handles, names, loc="lower center", ncol=len(names), markerscale=4, fontsize=8)
    _finish(plt, figure, axes, clouds, path)
