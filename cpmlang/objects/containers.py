"""Container generators: mug, pan, bowl, wine_glass, cup (tool holder) and pot.

Each draws a cavity shape (:class:`~cpmlang.objects.vessel.Cavity`), a base and, for mugs and
pans, a handle, over realistic ranges (metres). The handles' ends are buried in the middle of
the wall, never reaching the cavity, so the union stays a clean solid and the cavity stays
free for the particles a poured container holds.

Length (~330 lines, over the project's ~300): one generator per container category (six), sharing
the vessel profile helpers.
"""

from __future__ import annotations

import numpy as np

from cpmlang.objects import assemble
from cpmlang.objects.base import PartLabelledObject
from cpmlang.objects.generators import register
from cpmlang.objects.geometry import (
    HANDLE,
    Solid,
    chunk_hulls,
    loft,
    resample,
    revolve,
    superellipse,
    sweep_rings,
)
from cpmlang.objects.vessel import Cavity, Vessel, build_vessel, ring_base, stem_base

# A container poured from holds ~60 spheres of 6 mm radius (about 54 ml of spheres, some 90 ml
# loosely packed); its cavity is kept well above that.
MIN_POUR_VOLUME = 1.6e-4


def cavity_volume(c: Cavity) -> float:
    """Volume (m^3) of the cavity from the floor to the inner top of the wall."""
    s = np.linspace(0.0, 1.0, 400)
    r = c.floor_radius + c.gain * (1 - (1 - s) ** c.p) ** (1 / c.q) + c.taper * s + c.bulge * np.sin(np.pi * s)
    return float(np.trapezoid(np.pi * r**2, c.floor_height + c.depth * s))


def _lip_allowance(lip: str, wall: float) -> float:
    return 0.5 * wall if lip == "round" else 0.0


def _anchored(ring: np.ndarray, vessel: Vessel) -> np.ndarray:
    """A ring moved radially onto the middle of the vessel's wall."""
    r = np.hypot(ring[:, 0], ring[:, 1])
    target = vessel.mid_radius(ring[:, 2])
    out = ring.copy()
    out[:, :2] *= (target / r)[:, None]
    return out


def _handle_solid(rings: np.ndarray, vessel: Vessel, both_ends: bool, chunks: int) -> Solid:
    parts = [_anchored(rings[0], vessel)[None], rings]
    if both_ends:
        parts.append(_anchored(rings[-1], vessel)[None])
    rings = np.concatenate(parts)
    solid = loft(rings, HANDLE)
    solid.pieces = chunk_hulls(rings, chunks)
    return solid


def loop_handle(vessel: Vessel, rng: np.random.Generator, z_top: float, z_bottom: float) -> Solid:
    """A mug's loop handle from ``z_top`` to ``z_bottom`` on the +x side, C- to D-shaped."""
    thickness, width = rng.uniform(0.006, 0.011), rng.uniform(0.010, 0.015)
    reach = rng.uniform(0.018, 0.032) + thickness / 2  # finger gap plus half the bar
    squareness = rng.uniform(2.0, 4.5)  # 2: an elliptic C, larger: a boxy D
    lean = rng.uniform(-0.3, 0.3)  # the outer bar sits higher (ear) or lower
    widen = rng.uniform(-0.25, 0.25)  # reach larger at the top or at the bottom
    theta = np.linspace(np.pi / 2, -np.pi / 2, 400)
    c, s = np.cos(theta), np.sin(theta)
    bar = np.abs(c) ** (2 / squareness)
    centre, half = (z_top + z_bottom) / 2, (z_top - z_bottom) / 2
    z = centre + half * np.sign(s) * np.abs(s) ** (2 / squareness) + lean * half * bar * 0.5
    x = vessel.outer_radius(z) + reach * (1 + widen * s) * bar
    path = resample(np.stack([x, np.zeros_like(x), z], axis=1), 0.004)
    n = len(path)
    flare = 1 + rng.uniform(0.0, 0.3) * np.abs(np.linspace(-1, 1, n)) ** 4  # thicker where it joins
    sections = superellipse(thickness / 2 * flare, width / 2 * flare, np.full(n, rng.uniform(2.0, 3.5)), 16)
    return _handle_solid(sweep_rings(path, sections), vessel, both_ends=True, chunks=6)


def long_handle(vessel: Vessel, rng: np.random.Generator, z_attach: float) -> tuple[Solid, list[Solid]]:
    """A pan's long handle along +x rising from the wall; optionally with a hanging hole.

    Returns the handle solid and the solids to cut from it.
    """
    length = rng.uniform(0.10, 0.25)
    a0 = np.radians(rng.uniform(0, 12))
    a1 = a0 + np.radians(rng.uniform(0, 15))
    u = np.linspace(0, 1, max(30, int(length / 0.005)))
    angle = a0 + (a1 - a0) * u
    step = np.diff(u, prepend=0.0) * length
    x0 = float(vessel.outer_radius(z_attach))
    x, z = x0 + np.cumsum(step * np.cos(angle)), z_attach + np.cumsum(step * np.sin(angle))
    path = np.stack([x, np.zeros_like(u), z], axis=1)
    w_neck, w_end = rng.uniform(0.012, 0.02), rng.uniform(0.022, 0.036)
    t_neck, t_end = rng.uniform(0.007, 0.011), rng.uniform(0.007, 0.014)
    grow = np.clip(u / rng.uniform(0.4, 0.8), 0, 1) ** 0.7
    end_r = 0.6 * w_end / length  # round the far end over about half its width
    round_end = np.sqrt(np.clip(1 - np.clip((u - (1 - end_r)) / end_r, 0, 1) ** 2, 0.04, 1))
    widths = (w_neck + (w_end - w_neck) * grow) * round_end
    thick = (t_neck + (t_end - t_neck) * grow) * np.sqrt(round_end)
    sections = superellipse(thick / 2, widths / 2, np.full(len(u), rng.uniform(2.5, 4.5)), 16)
    handle = _handle_solid(sweep_rings(path, sections), vessel, both_ends=False, chunks=5)
    cut = []
    hole_r = rng.uniform(0.004, 0.007)
    if rng.random() < 0.5 and w_end / 2 - hole_r > 0.005:
        i = np.searchsorted(u, 1 - end_r - (hole_r + 0.006) / length)
        hole = revolve(np.array([[0, -0.03], [hole_r, -0.03], [hole_r, 0.03], [0, 0.03]]), 24, HANDLE)
        cut.append(hole.moved(offset=path[i]))
    return handle, cut


def _container(category: str, seed: int, vessel: Vessel, extras=(), cut=()) -> PartLabelledObject:
    return assemble.container(category, seed, [vessel.solid, *extras], vessel.info, list(cut))


def _base(rng: np.random.Generator, floor_radius: float, p_ring: float):
    """A flat base (height 0) or a foot ring under the floor: (height, outline, pieces)."""
    if rng.random() >= p_ring:
        return 0.0, None, ()
    height = rng.uniform(0.002, 0.006)
    outer = min(floor_radius * rng.uniform(0.6, 0.95), floor_radius - 0.002)
    width = min(rng.uniform(0.003, 0.007), 0.5 * outer)
    return (height, *ring_base(floor_radius, outer, width, height))


def _straight_cavity(rng, r_top, r_bottom, fillet, depth, sharpness=(3.0, 10.0), **kw) -> Cavity:
    """A cylinder-like cavity: wall from r_bottom to r_top, rounded into a flat floor (the
    larger ``sharpness``, the lower the rounding reaches up the wall)."""
    return Cavity(
        floor_radius=r_bottom - fillet,
        depth=depth,
        gain=fillet,
        p=rng.uniform(*sharpness),
        q=rng.uniform(1.3, 2.5),
        taper=r_top - r_bottom,
        **kw,
    )


@register("mug")
def mug(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A mug: 6-11 cm across, 7-13 cm tall; straight, flared, narrowing or barrel-shaped."""
    height, r_max = rng.uniform(0.07, 0.13), rng.uniform(0.03, 0.055)
    wall, floor = rng.uniform(0.003, 0.006), rng.uniform(0.005, 0.011)
    # Per style, the ranges of (bottom radius / top radius) and of the mid-height bulge.
    styles = {
        "straight": ((0.96, 1.0), (0, 0.0015)),
        "flared": ((0.75, 0.92), (0, 0.0015)),
        "narrowing": ((1.04, 1.12), (0, 0.0015)),
        "barrel": ((0.95, 1.03), (0.003, 0.007)),
    }
    ratios, bulges = styles[rng.choice(list(styles), p=[0.35, 0.25, 0.15, 0.25])]
    ratio, bulge = rng.uniform(*ratios), rng.uniform(*bulges)
    r_top = (r_max - wall - bulge) / max(ratio, 1.0)
    r_bottom = r_top * ratio
    lip = "round" if rng.random() < 0.7 else "flat"
    fillet = rng.uniform(0.003, 0.011)
    ring_h, outline, pieces = _base(rng, r_bottom - fillet, p_ring=0.4)
    z_floor = ring_h + floor
    cav = _straight_cavity(
        rng,
        r_top,
        r_bottom,
        fillet=fillet,
        depth=height - z_floor - _lip_allowance(lip, wall),
        floor_height=z_floor,
        bulge=bulge,
        wall=wall,
        floor=floor,
        lip=lip,
        lip_thinning=rng.uniform(0, 0.3),
    )
    vessel = build_vessel(cav, 48, outline, pieces)
    half_bar = 0.006  # at least half the handle's thickness: its ends stay on the side wall
    z_top = height - rng.uniform(0.008, 0.02) - half_bar
    z_bottom = max(z_top - rng.uniform(0.45, 0.75) * height, z_floor + 0.005 + half_bar)
    return _container("mug", seed, vessel, [loop_handle(vessel, rng, z_top, z_bottom)])


@register("cup")
def cup(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A cup or tool holder: a tall narrow cylinder-like cup, 6-10 cm across, 9-15 cm tall."""
    height, r_max = rng.uniform(0.09, 0.15), rng.uniform(0.03, 0.05)
    wall, floor = rng.uniform(0.0025, 0.005), rng.uniform(0.005, 0.012)
    ratio = rng.uniform(0.82, 1.03)
    bulge = rng.uniform(0, 0.003) if rng.random() < 0.3 else 0.0
    r_top = (r_max - wall - bulge) / max(ratio, 1.0)
    r_bottom = r_top * ratio
    lip = "round" if rng.random() < 0.6 else "flat"
    fillet = rng.uniform(0.002, 0.007)
    ring_h, outline, pieces = _base(rng, r_bottom - fillet, p_ring=0.3)
    z_floor = ring_h + floor
    cav = _straight_cavity(
        rng,
        r_top,
        r_bottom,
        fillet=fillet,
        depth=height - z_floor - _lip_allowance(lip, wall),
        floor_height=z_floor,
        bulge=bulge,
        wall=wall,
        floor=floor,
        lip=lip,
    )
    return _container("cup", seed, build_vessel(cav, 48, outline, pieces))


@register("pot")
def pot(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A wide deep cooking pot, 16-28 cm across and 9-16 cm tall (a pouring target)."""
    height, r_max = rng.uniform(0.09, 0.16), rng.uniform(0.08, 0.14)
    wall, floor = rng.uniform(0.002, 0.004), rng.uniform(0.004, 0.008)
    bulge = rng.uniform(0.002, 0.008) if rng.random() < 0.4 else 0.0
    lip = "round" if rng.random() < 0.6 else "flat"
    r_top = r_max - wall - bulge
    fillet = rng.uniform(0.008, 0.022)
    r_bottom = r_top - height * np.tan(np.radians(rng.uniform(0, 6)))
    ring_h, outline, pieces = _base(rng, r_bottom - fillet, p_ring=0.3)
    z_floor = ring_h + floor
    cav = _straight_cavity(
        rng,
        r_top,
        r_bottom,
        fillet=fillet,
        depth=height - z_floor - _lip_allowance(lip, wall),
        sharpness=(6.0, 14.0),
        floor_height=z_floor,
        bulge=bulge,
        wall=wall,
        floor=floor,
        lip=lip,
        lip_thinning=rng.uniform(0, 0.3),
    )
    return _container("pot", seed, build_vessel(cav, 64, outline, pieces))


@register("pan")
def pan(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A frying/sauce pan, 16-30 cm across, 3-8 cm deep, with a long handle along +x."""
    height, r_max = rng.uniform(0.03, 0.08), rng.uniform(0.08, 0.15)
    wall, floor = rng.uniform(0.0025, 0.0045), rng.uniform(0.003, 0.006)
    lip = "round" if rng.random() < 0.6 else "flat"
    depth = height - floor - _lip_allowance(lip, wall)
    r_top = r_max - wall
    cav = _straight_cavity(
        rng,
        r_top,
        r_top - depth * np.tan(np.radians(rng.uniform(5, 35))),
        fillet=rng.uniform(0.008, 0.025),
        depth=depth,
        floor_height=floor,
        wall=wall,
        floor=floor,
        lip=lip,
    )
    vessel = build_vessel(cav, 64)
    handle, cut = long_handle(vessel, rng, floor + depth * rng.uniform(0.55, 0.8))
    return _container("pan", seed, vessel, [handle], cut)


@register("bowl")
def bowl(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A bowl, 11-22 cm across and 4-10 cm tall, rounded to conical, flat-based or on a foot."""
    height, r_max = rng.uniform(0.04, 0.10), rng.uniform(0.055, 0.11)
    wall, floor = rng.uniform(0.003, 0.006), rng.uniform(0.004, 0.008)
    lip = "round" if rng.random() < 0.7 else "flat"
    bulge = rng.uniform(0, 0.004)
    r_top = r_max - wall - bulge
    r_floor = r_top * rng.uniform(0.3, 0.55)
    ring_h, outline, pieces = _base(rng, r_floor, p_ring=0.65)
    straight = rng.uniform(0.5, 1.0)
    cav = Cavity(
        floor_radius=r_floor,
        floor_height=ring_h + floor,
        depth=height - ring_h - floor - _lip_allowance(lip, wall),
        gain=(r_top - r_floor) * straight,
        p=rng.uniform(1.2, 3.5),
        q=rng.uniform(1.2, 2.5),
        taper=(r_top - r_floor) * (1 - straight),
        bulge=bulge,
        wall=wall,
        floor=floor,
        lip=lip,
        lip_thinning=rng.uniform(0, 0.3),
    )
    return _container("bowl", seed, build_vessel(cav, 64, outline, pieces))


@register("wine_glass")
def wine_glass(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A wine glass: a round, tulip or conical bowl (5.6-10 cm across at the rim, 6-11 cm deep) on a
    3-12 cm stem and a foot."""
    r_floor, r_top = rng.uniform(0.012, 0.022), rng.uniform(0.028, 0.05)
    depth = rng.uniform(0.06, 0.11)
    wall, floor = rng.uniform(0.0015, 0.003), rng.uniform(0.004, 0.01)
    style = rng.choice(["round", "tulip", "cone"], p=[0.45, 0.35, 0.2])
    span = r_top - r_floor
    if style == "round":
        gain, bulge = span * rng.uniform(0.7, 1.0), rng.uniform(0, 0.004)
        p, q = rng.uniform(1.3, 2.5), rng.uniform(1.5, 2.5)
    elif style == "tulip":  # wider in the middle than at the rim
        r_top = min(r_top, rng.uniform(0.028, 0.038))
        span = r_top - r_floor
        gain, bulge = span * rng.uniform(1.0, 1.3), rng.uniform(0.006, 0.01)
        p, q = rng.uniform(1.5, 3.0), rng.uniform(1.5, 2.5)
    else:
        gain, p, q, bulge = span * rng.uniform(0.3, 0.6), rng.uniform(1.0, 1.3), rng.uniform(1.05, 1.3), 0.0
    stem_r = rng.uniform(0.003, 0.006)
    fillet = rng.uniform(0.003, min(0.007, r_floor - stem_r - 0.002))
    foot_t = rng.uniform(0.003, 0.006)
    stem_top = foot_t + rng.uniform(0.03, 0.12)
    knob = rng.uniform(0.002, 0.005) if rng.random() < 0.3 else 0.0
    outline, pieces = stem_base(rng.uniform(0.028, 0.045), foot_t, stem_r, stem_top, fillet, knob)
    cav = Cavity(
        floor_radius=r_floor,
        floor_height=stem_top + floor,
        depth=depth,
        gain=gain,
        p=p,
        q=q,
        taper=span - gain,
        bulge=bulge,
        wall=wall,
        floor=floor,
        lip=rng.choice(["round", "flat"]),
    )
    while cavity_volume(cav) < MIN_POUR_VOLUME:  # deepen small bowls until they hold the spheres
        cav = Cavity(**{**cav.__dict__, "depth": cav.depth * 1.08})
    return _container("wine_glass", seed, build_vessel(cav, 48, outline, pieces))
