"""``cpmlang run --explain``: each primitive's samples alone beside the composition (paper fig. 4)."""

from __future__ import annotations

import numpy as np

from cpmlang.compose.sampler import ComposedSampler
from cpmlang.models.sampling import DEFAULT_SAMPLER


def explain(terms, scene, path: str, num_samples: int = 5, seed: int = 0, sampler: str = DEFAULT_SAMPLER, steps: int | None = None) -> None:
    """Draw, per used constraint, samples of its primitive alone, and samples of the composition.

    Each panel shows A's points (grey), F's points at the end pose of every sample (one colour
    per sample) and, faint, at the start pose. The rank order is not applied here.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(f"{t.relation} alone", ComposedSampler([t])) for t in terms]
    panels.append(("composition", ComposedSampler(terms)))
    figure = plt.figure(figsize=(3.6 * len(panels), 3.8))
    anchor = scene.anchor.points
    function = scene.function.points
    cloud = [anchor]
    drawn = []
    for title, composed in panels:
        poses = composed.sample(num_samples, seed=seed, sampler=sampler, steps=steps).numpy()
        drawn.append((title, poses))
        cloud += [function @ p[1, :3, :3].T + p[1, :3, 3] for p in poses]
    everything = np.concatenate(cloud)
    centre = np.median(everything, axis=0)
    # Frame the bulk of the points; a stray sample should not shrink every panel.
    radius = float(np.clip(np.percentile(np.abs(everything - centre), 98), 0.08, 0.3))
    colours = plt.get_cmap("tab10")
    for index, (title, poses) in enumerate(drawn):
        axes = figure.add_subplot(1, len(panels), index + 1, projection="3d")
        axes.scatter(*anchor[::3].T, s=1, c="0.55")
        for k, pose in enumerate(poses):
            for key, alpha in ((0, 0.12), (1, 0.8)):
                moved = function[::3] @ pose[key, :3, :3].T + pose[key, :3, 3]
                axes.scatter(*moved.T, s=1, color=colours(k % 10), alpha=alpha)
        for setter, c in zip((axes.set_xlim, axes.set_ylim, axes.set_zlim), centre):
            setter(c - radius, c + radius)
        axes.set_title(title, fontsize=10)
        axes.set_axis_off()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
