"""Per-primitive quality: sample one primitive alone on held-out examples (issue on primitives).

For each held-out example (its two part clouds, from demonstrations of novel instances) the
primitive draws K pose pairs with the composed sampler restricted to that one constraint. We
report, per key pose (start, end):

* ``best_translation_cm`` / ``best_rotation_deg``: the error of the sample nearest to the
  demonstrated pose (translation error, and the angle of ``R_sample^T R_demo``), median over
  examples — does the primitive put mass where the demonstration is?
* ``mean_translation_cm`` / ``mean_rotation_deg``: the same error averaged over all K samples;
* ``spread_translation_cm`` / ``spread_rotation_deg``: the mean pairwise distance between the K
  samples — a primitive should give diverse poses that satisfy its one constraint, not one pose.

A primitive constrains only what its relation says (``align`` does not fix the pouring side), so
its best-of-K error is the informative number; the mean error mixes in legitimate variety.
"""

from __future__ import annotations

import numpy as np
import torch

from cpmlang.compose.sampler import ComposedSampler, ConstraintTerm
from cpmlang.geometry.points import resample_indices
from cpmlang.geometry.poses import rotation_angle


def _rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle (degrees) of ``a^T b`` for rotations (*B, 3, 3)."""
    return np.degrees(rotation_angle(a, b))


def primitive_quality(primitive, examples, num_cases: int = 40, samples: int = 5, steps: int = 20, seed: int = 0) -> dict:
    """Quality figures of one loaded primitive on (up to ``num_cases``) held-out examples."""
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(examples), min(num_cases, len(examples)), replace=False)
    count = primitive.config.num_points
    rows = {key: [] for key in ("best_t", "best_r", "mean_t", "mean_r", "spread_t", "spread_r")}
    zero = torch.zeros(3, dtype=torch.float64)
    for index in chosen:
        pick = lambda cloud: torch.from_numpy(cloud[resample_indices(len(cloud), count, rng)])  # noqa: E731
        term = ConstraintTerm(
            primitive.relation,
            1.0,
            primitive,
            pick(examples.anchor_points[index]),
            pick(examples.function_points[index]),
            zero,
            zero,
        )
        with torch.no_grad():
            poses = ComposedSampler([term]).sample(samples, seed=int(index), sampler="ddim", steps=steps).numpy()
        truth = examples.poses[index]
        t_error = np.linalg.norm(poses[:, :, :3, 3] - truth[None, :, :3, 3], axis=-1) * 100  # (K, N) cm
        r_error = _rotation_angle_deg(poses[:, :, :3, :3], truth[None, :, :3, :3])  # (K, N) deg
        rows["best_t"].append(t_error.min(0))
        rows["best_r"].append(r_error.min(0))
        rows["mean_t"].append(t_error.mean(0))
        rows["mean_r"].append(r_error.mean(0))
        i, j = np.triu_indices(samples, 1)
        rows["spread_t"].append(np.linalg.norm(poses[i, :, :3, 3] - poses[j, :, :3, 3], axis=-1).mean(0) * 100)
        rows["spread_r"].append(_rotation_angle_deg(poses[i, :, :3, :3], poses[j, :, :3, :3]).mean(0))
    names = {
        "best_t": "best_translation_cm",
        "best_r": "best_rotation_deg",
        "mean_t": "mean_translation_cm",
        "mean_r": "mean_rotation_deg",
        "spread_t": "spread_translation_cm",
        "spread_r": "spread_rotation_deg",
    }
    from cpmlang.sim.trials import keypose_names

    result = {"cases": int(len(chosen)), "samples": samples, "sampler": f"ddim-{steps}"}
    for key, name in names.items():
        values = np.stack(rows[key])  # (cases, N)
        reduce = np.median if key.startswith("best") else np.mean
        result[name] = {pose: float(reduce(values[:, k])) for k, pose in enumerate(keypose_names(values.shape[1]))}
    return result


def quality_markdown(quality: dict) -> str:
    """The model card's quality section."""
    lines = [
        f"Sampled alone on {quality['cases']} held-out examples (novel instances), "
        f"{quality['samples']} samples each, {quality['sampler']}.",
        "",
        "| key pose | best-of-K translation (cm, median) | best-of-K rotation (deg, median) | mean translation (cm) | mean rotation (deg) | spread translation (cm) | spread rotation (deg) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for pose in quality["best_translation_cm"]:  # start, the middle ones, end
        lines.append(
            f"| {pose} | {quality['best_translation_cm'][pose]:.2f} | {quality['best_rotation_deg'][pose]:.1f} | "
            f"{quality['mean_translation_cm'][pose]:.2f} | {quality['mean_rotation_deg'][pose]:.1f} | "
            f"{quality['spread_translation_cm'][pose]:.2f} | {quality['spread_rotation_deg'][pose]:.1f} |"
        )
    return "\n".join(lines)


def write_quality_into_card(directory, quality: dict) -> None:
    """Replace the ``## Quality`` section of a primitive's model card with measured figures."""
    from pathlib import Path

    from cpmlang.files import atomic_write_text

    card_path = Path(directory) / "README.md"
    text = card_path.read_text()
    head, marker, rest = text.partition("\n## Quality\n")
    tail = rest[rest.find("\n## ") :] if "\n## " in rest else "\n"
    atomic_write_text(card_path, head + marker + "\n" + quality_markdown(quality) + "\n" + tail)
