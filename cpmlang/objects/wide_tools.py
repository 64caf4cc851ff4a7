"""Tools whose head is their wide end: spatula and ladle (issue 14; for the part segmenter only).

No task plays them (:func:`cpmlang.tasks.roles` gives none): they exist so the segmenter sees
more tools whose head is the wide end. Of the nine task tools only the fork and the spoon have
one; the pen, screwdriver, marker and knife put a narrow or thin head at the end opposite a
thick handle, and a segmenter trained with the fork (or spoon) held out learns "the wide end is
the body" (``results/segmenter-head-end.md``). ``cpmlang data clouds --function-categories
spatula ladle`` renders them into a segmenter cloud set of their own. Added to training they
helped the validation categories and hurt the test groups (an unseen pan taken for one of
them, ``results/segmenter-held-out-wide-tools.md``), so no shipped segmenter uses them.

Both are built like the tools of :mod:`cpmlang.objects.tools`: along x, head towards +x, a flat
handle rising to a head that lies on the table.
"""

from __future__ import annotations

import numpy as np

from cpmlang.objects.base import PartLabelledObject
from cpmlang.objects.generators import register
from cpmlang.objects.geometry import HEAD, smoothstep
from cpmlang.objects.tools import _rounded_ends, _stations, _tool, bowl_shell, flat_bar


def _handle(rng: np.random.Generator, x_end: float, rise: float, cz_end: float):
    """A flat handle from x = 0 to ``x_end``: widest at its back end, rising by ``rise`` there."""
    neck_w, end_w, thickness = rng.uniform(0.006, 0.012), rng.uniform(0.014, 0.028), rng.uniform(0.003, 0.007)
    xs = _stations(0, x_end, 0.005)
    u = xs / x_end
    width = end_w + (neck_w - end_w) * smoothstep(u ** rng.uniform(0.6, 1.5))
    width *= _rounded_ends(u, rng.uniform(0.04, 0.12), 0.0, 0.4)
    cz = cz_end + rise * (1 - smoothstep(u * 1.3))
    return flat_bar(xs, width / 2, thickness / 2, rng.uniform(2.5, 4.0), cz=cz, chunks=4)


@register("spatula")
def spatula(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A spatula (turner), 22-32 cm: a thin flat blade 5-9 cm wide on a rising handle."""
    length = rng.uniform(0.22, 0.32)
    head_len, head_w = rng.uniform(0.06, 0.10), rng.uniform(0.05, 0.09)
    thickness = rng.uniform(0.0012, 0.003)
    x0 = length - head_len
    xs = _stations(x0, length, 0.003)
    u = (xs - x0) / head_len
    # From the neck's width to the blade's over its first third, square or rounded at the front.
    width = 0.01 + (head_w - 0.01) * smoothstep(u / rng.uniform(0.2, 0.45))
    width *= _rounded_ends(u, 0.0, rng.uniform(0.05, 0.3), 0.5)
    head = flat_bar(xs, width / 2, thickness / 2, rng.uniform(3.0, 6.0), cz=thickness / 2, code=HEAD, chunks=3)
    handle = _handle(rng, x0 + 0.006, rng.uniform(0.01, 0.04), thickness / 2)
    return _tool("spatula", seed, [handle, head])


@register("ladle")
def ladle(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A ladle, 24-34 cm: a deep round bowl 6-10 cm across on a long handle rising from its rim."""
    length = rng.uniform(0.24, 0.34)
    bowl_d = rng.uniform(0.06, 0.10)
    depth, t = bowl_d * rng.uniform(0.3, 0.5), rng.uniform(0.0015, 0.0025)
    x0 = length - bowl_d
    xs = _stations(x0, length, 0.003)
    u = (xs - x0) / bowl_d
    width = np.maximum(bowl_d * np.sqrt(np.clip(np.sin(np.pi * u), 0, 1)), 0.002)
    bowl = bowl_shell(xs, width, depth * (width / bowl_d) ** 1.2, t, 12)
    handle = _handle(rng, x0 + 0.008, rng.uniform(0.03, 0.08), -0.002)
    return _tool("ladle", seed, [handle, bowl])
