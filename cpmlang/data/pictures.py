"""Pictures of training examples: the anchor part, and the function part at both key poses."""

from __future__ import annotations

import numpy as np


def draw_example(anchor_points: np.ndarray, function_points: np.ndarray, poses: np.ndarray, path: str, title: str = "") -> None:
    """Draw one example in the anchor part's frame: A's part grey, F's part at start and end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(6, 5))
    axes = figure.add_subplot(projection="3d")
    axes.scatter(*anchor_points.T, s=2, c="0.5", label="anchor part")
    for pose, colour, name in zip(poses, ("tab:blue", "tab:orange"), ("start", "end")):
        moved = function_points @ pose[:3, :3].T + pose[:3, 3]
        axes.scatter(*moved.T, s=2, c=colour, label=f"function part at {name}")
    everything = np.concatenate([anchor_points] + [function_points @ p[:3, :3].T + p[:3, 3] for p in poses])
    centre, radius = everything.mean(0), np.abs(everything - everything.mean(0)).max()
    for setter, c in zip((axes.set_xlim, axes.set_ylim, axes.set_zlim), centre):
        setter(c - radius, c + radius)
    axes.set_title(title)
    axes.legend(loc="upper left", fontsize=7)
    figure.savefig(path, dpi=110)
    plt.close(figure)
