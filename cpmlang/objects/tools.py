"""Tool generators: knife, can_opener, scissors, screwdriver, fork, spoon, marker, pen, flashlight.

Tools are built along x with the head towards +x from lofts of cross-sections (flat rounded
rectangles, round or fluted sections, blade wedges, spoon-bowl crescents) and a few revolved
rings and discs; :func:`cpmlang.objects.assemble.tool` unites them and puts them in the
canonical frame (lying on z = 0, centred on x and y). Stations are a few millimetres apart near
the head so that the ``tip`` band (the last 1.5 cm) is resolved.

Length (~470 lines, over the project's ~300): one generator per tool category (nine), each a short
recipe of cross-sections; they share the loft helpers at the top.
"""

from __future__ import annotations

import numpy as np

from cpmlang.objects import assemble
from cpmlang.objects.base import PartLabelledObject
from cpmlang.objects.generators import register
from cpmlang.objects.geometry import (
    BODY,
    HEAD,
    Solid,
    chunk_hulls,
    loft,
    revolve,
    rotation_x,
    sector_hulls,
    smoothstep,
    superellipse,
    x_rings,
)

STEP = 0.003  # station spacing along x (m)


def _stations(x0: float, x1: float, step: float = STEP) -> np.ndarray:
    return np.linspace(x0, x1, max(3, int(np.ceil((x1 - x0) / step)) + 1))


def _rounded_ends(u: np.ndarray, back: float, front: float, floor: float = 0.15) -> np.ndarray:
    """Width factor rounding a loft's ends over the fractions ``back`` and ``front`` of it."""
    f = np.ones_like(u)
    if back > 0:
        t = np.clip(1 - u / back, 0, 1)
        f *= np.sqrt(np.clip(1 - t**2, 0, 1))
    if front > 0:
        t = np.clip((u - (1 - front)) / front, 0, 1)
        f *= np.sqrt(np.clip(1 - t**2, 0, 1))
    return np.maximum(f, floor)


def _lofted(rings: np.ndarray, codes, chunks: int) -> Solid:
    solid = loft(rings, codes)
    solid.pieces = chunk_hulls(rings, chunks)
    return solid


def flat_bar(xs, half_width, half_thickness, exponent, cy=0.0, cz=0.0, code=BODY, chunks=3, m=16) -> Solid:
    """A loft of superellipse sections along x: handles, arms, shanks, flat plates."""
    n = len(xs)
    half_width, half_thickness, exponent = (np.broadcast_to(a, (n,)) for a in (half_width, half_thickness, exponent))
    sections = superellipse(half_width, half_thickness, exponent, m)
    return _lofted(x_rings(xs, sections, cy, cz), code, chunks)


def radial_sections(radius, m: int = 24, sides: int = 0, lobes: int = 0, depth: float = 0.0) -> np.ndarray:
    """Round sections (n, m, 2) of radii ``radius`` (n,): circles, rounded polygons with ``sides``
    sides (a flat side down), or fluted with ``lobes`` bumps of relative ``depth``."""
    phi = 2 * np.pi * np.arange(m) / m
    shape = np.ones(m)
    if sides:
        sector = 2 * np.pi / sides
        local = (phi - np.pi / 2 - sector / 2) % sector - sector / 2  # flats at the top and bottom
        shape = 0.35 + 0.65 * np.cos(np.pi / sides) / np.cos(local)  # a polygon, corners rounded
        shape /= shape.max()
    if lobes:
        shape = shape * (1 - depth + depth * np.cos(lobes * phi))
    r = np.asarray(radius, float)[:, None] * shape
    return np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)


def blade(xs, spine, edge, thickness, cz=0.0, bevel=0.5, code=HEAD, chunks=4) -> Solid:
    """A flat blade lying in the x-y plane: sections wedge from the spine (full ``thickness``)
    past the bevel line to a thin edge. ``spine`` and ``edge`` are y per station."""
    spine, edge, t = (np.asarray(a, float) for a in (spine, edge, thickness))
    side = np.where(spine >= edge, 1.0, -1.0)
    gap = np.maximum(np.abs(spine - edge), 0.0006)
    edge = spine - side * gap
    mid = spine - side * gap * bevel
    te = np.minimum(0.0004, t)
    ys = np.stack([spine, mid, edge, edge, mid, spine], axis=1)
    zs = np.stack([t, t, te, -te, -t, -t], axis=1) / 2
    sections = np.stack([ys, zs], axis=-1)
    return _lofted(x_rings(xs, sections, 0.0, cz), code, chunks)


def bowl_shell(xs, width, depth, thickness: float, across: int) -> Solid:
    """A concave head (a spoon's or ladle's bowl) along x: at station i a parabola ``width[i]``
    wide and ``depth[i]`` deep under its rim at z = 0, ``thickness`` thick, ``across`` points
    across; its head faces."""
    y = np.linspace(-1, 1, across)
    upper = -np.asarray(depth)[:, None] * (1 - y**2)  # the inner (top) surface, rim at z = 0
    ys = np.concatenate([y, y[::-1]])[None] * (np.asarray(width)[:, None] / 2)
    zs = np.concatenate([upper, upper[:, ::-1] - thickness], axis=1)
    rings = x_rings(xs, np.stack([ys, zs], axis=-1))
    bowl = loft(rings, HEAD)
    # Collision: the curved shell cut across and along into small, nearly flat pieces, so the
    # hulls do not fill the bowl's hollow.
    top, bottom = rings[:, :across], rings[:, across:][:, ::-1]
    cuts = np.linspace(0, across - 1, 5).round().astype(int)
    for c0, c1 in zip(cuts[:-1], cuts[1:]):
        bowl.pieces += chunk_hulls(np.concatenate([top[:, c0 : c1 + 1], bottom[:, c0 : c1 + 1]], axis=1), 4)
    return bowl


def _tool(category: str, seed: int, solids: list[Solid]) -> PartLabelledObject:
    return assemble.tool(category, seed, solids)


def _profile(u, kind: str, k: float) -> np.ndarray:
    """Shape functions on u in [0, 1]: 0 at 0, 1 at 1 ("power" or "round")."""
    u = np.clip(u, 0, 1)
    return u**k if kind == "power" else 1 - np.sqrt(np.clip(1 - u**2, 0, 1))


@register("knife")
def knife(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A knife, 18-30 cm: chef, drop-point, sheepsfoot or round-tipped blade on a handle."""
    length = rng.uniform(0.18, 0.30)
    handle_len = length * rng.uniform(0.38, 0.5)
    hw, ht = rng.uniform(0.008, 0.013), rng.uniform(0.006, 0.01)
    xs = _stations(0, handle_len, 0.005)
    u = xs / handle_len
    width = hw * (1 + rng.uniform(-0.1, 0.15) * np.sin(np.pi * u) + rng.uniform(0, 0.25) * (1 - u) ** 8)
    width *= _rounded_ends(u, rng.uniform(0.03, 0.1), 0.0, 0.5)
    handle = flat_bar(xs, width, ht * np.sqrt(_rounded_ends(u, 0.08, 0.0, 0.5)), rng.uniform(2.5, 5.0))
    solids = [handle]
    if rng.random() < 0.4:  # a bolster where the blade leaves the handle
        xb = _stations(handle_len - 0.006, handle_len + rng.uniform(0.003, 0.008), 0.002)
        solids.append(flat_bar(xb, width[-1] * 1.08, ht * 1.05, 3.0))

    blade_len = length - handle_len
    height = rng.uniform(0.016, 0.05)
    drop = rng.uniform(0.0, 1.0) ** 1.5  # 0: chef (the edge rises to the spine), 1: sheepsfoot
    kinds = rng.choice(["power", "round"], 2)
    u_spine, u_edge = rng.uniform(0.3, 0.85, 2)
    k_spine, k_edge = rng.uniform(1.3, 3.0, 2)
    top = hw * rng.uniform(0.2, 0.9)
    tang = rng.uniform(0.015, 0.03)
    xs = np.concatenate([_stations(handle_len - tang, handle_len, 0.005)[:-1], _stations(handle_len, length)])
    ub = np.clip((xs - handle_len) / blade_len, 0, 1)
    spine = top - drop * height * _profile((ub - u_spine) / (1 - u_spine), kinds[0], k_spine)
    edge = top - height + (1 - drop) * height * _profile((ub - u_edge) / (1 - u_edge), kinds[1], k_edge)
    # Inside the handle the blade narrows to a tang; it widens to full height over the choil.
    choil = smoothstep((xs - handle_len) / rng.uniform(0.004, 0.012))
    spine = 0.6 * hw + (spine - 0.6 * hw) * choil
    edge = -0.6 * hw + (edge + 0.6 * hw) * choil
    thickness = rng.uniform(0.0015, 0.003) * (1 - 0.6 * ub**2)
    solids.append(blade(xs, spine, edge, thickness, bevel=rng.uniform(0.3, 0.7), chunks=5))
    return _tool("knife", seed, solids)


@register("fork")
def fork(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A fork, 15-22 cm, with 2 to 4 tines and a head bent up from the handle."""
    length = rng.uniform(0.15, 0.22)
    n_tines = int(rng.choice([2, 3, 4], p=[0.1, 0.3, 0.6]))
    head_len = rng.uniform(0.045, 0.07)
    tine_len = head_len * rng.uniform(0.5, 0.7)
    head_w = rng.uniform(0.012, 0.018) if n_tines == 2 else rng.uniform(0.018, 0.028)
    t = rng.uniform(0.0015, 0.0025)
    neck_w, end_w, t_handle = rng.uniform(0.004, 0.007), rng.uniform(0.012, 0.022), rng.uniform(0.0025, 0.005)
    bend, x_neck = rng.uniform(0.0, 0.012), length - head_len
    lift = lambda x: bend * smoothstep((x - x_neck + 0.03) / 0.035)  # noqa: E731 - the bent head

    xs = _stations(0, x_neck + 0.004, 0.005)
    u = xs / (x_neck + 0.004)
    w = end_w + (neck_w - end_w) * smoothstep(u ** rng.uniform(0.7, 1.5))
    w *= _rounded_ends(u, rng.uniform(0.04, 0.12), 0.0, 0.4)
    th = t_handle + (t - t_handle) * smoothstep((u - 0.6) / 0.4)
    solids = [flat_bar(xs, w / 2, th / 2, rng.uniform(2.5, 4.0), cz=lift(xs), chunks=4)]

    x_base = length - tine_len
    xs = _stations(x_neck - 0.004, x_base + 0.002)
    u = (xs - xs[0]) / (xs[-1] - xs[0])
    w = neck_w + (head_w - neck_w) * np.sqrt(smoothstep(u * rng.uniform(1.0, 1.4)))
    solids.append(flat_bar(xs, w / 2, t / 2, 4.0, cz=lift(xs), code=HEAD, chunks=2))

    pitch = head_w / n_tines
    tine_w = pitch - rng.uniform(0.0018, 0.0032)
    dip = rng.uniform(0.0, 0.004)
    taper = rng.uniform(0.3, 0.8)
    for i in range(n_tines):
        y = (i - (n_tines - 1) / 2) * pitch
        end = length - dip * (2 * abs(y) / head_w) ** 2
        xs = _stations(x_base - 0.002, end, 0.0025)
        u = (xs - xs[0]) / (end - xs[0])
        w = tine_w * (1 - (1 - 0.25) * smoothstep((u - (1 - taper)) / taper))
        w *= _rounded_ends(u, 0.0, 0.06, 0.3)
        solids.append(flat_bar(xs, w / 2, t / 2, 3.0, cy=y, cz=lift(xs), code=HEAD, chunks=1, m=12))
    return _tool("fork", seed, solids)


@register("spoon")
def spoon(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A spoon, 15-22 cm: an egg-shaped concave bowl on a flat, rising handle."""
    length = rng.uniform(0.15, 0.22)
    bowl_len, bowl_w = rng.uniform(0.045, 0.07), rng.uniform(0.028, 0.045)
    bowl_w = min(bowl_w, bowl_len / 1.2)
    depth, t = rng.uniform(0.005, 0.012), rng.uniform(0.0015, 0.0022)
    x0 = length - bowl_len
    xs = _stations(x0, length, 0.0025)
    u = (xs - x0) / bowl_len
    skew = 2.0 ** rng.uniform(-0.6, 0.6)  # the widest point nearer the tip or the handle
    w = np.maximum(bowl_w * np.clip(np.sin(np.pi * u**skew), 0, 1) ** rng.uniform(0.45, 0.8), 0.0015)
    bowl = bowl_shell(xs, w, depth * (w / bowl_w) ** 1.5, t, 10)

    neck_w, end_w, t_handle = rng.uniform(0.004, 0.008), rng.uniform(0.01, 0.025), rng.uniform(0.002, 0.0045)
    rise = rng.uniform(0.0, 0.015)
    xs = _stations(0, x0 + 0.006, 0.005)
    u = xs / xs[-1]
    w = end_w + (neck_w - end_w) * smoothstep(u ** rng.uniform(0.8, 2.0))
    w *= _rounded_ends(u, rng.uniform(0.04, 0.15), 0.0, 0.4)
    cz = -t_handle / 2 + rise * (1 - smoothstep(u * 1.5))  # top flush with the bowl's rim at the join
    handle = flat_bar(xs, w / 2, t_handle / 2, rng.uniform(2.5, 4.0), cz=cz, chunks=4)
    return _tool("spoon", seed, [handle, bowl])


def _radial_tool(xs, radius, head_from: float, chunks: int, **section) -> Solid:
    """A solid of revolution about x (round or faceted sections); faces past ``head_from`` are head."""
    codes = np.where(0.5 * (xs[:-1] + xs[1:]) >= head_from, HEAD, BODY)
    return _lofted(x_rings(xs, radial_sections(radius, **section)), codes, chunks)


def _clip(rng, x0: float, x1: float, barrel_r: float, code=BODY) -> Solid:
    """A pocket clip on top of a barrel from ``x0`` (its root) to ``x1``."""
    xs = _stations(x0, x1, 0.003)
    gap, th = 0.0008, rng.uniform(0.0008, 0.0015)
    root = xs - x0 < 0.006
    bottom = np.where(root, barrel_r - 0.001, barrel_r + gap)
    top = barrel_r + gap + th
    half_w = rng.uniform(0.0015, 0.0028) * _rounded_ends((xs - x0) / (x1 - x0), 0.0, 0.08, 0.5)
    return flat_bar(xs, half_w, (top - bottom) / 2, 3.0, cz=(top + bottom) / 2, code=code, chunks=2, m=12)


def _barrel_section(rng) -> dict:
    kind = rng.choice(["round", "hex", "tri"], p=[0.6, 0.3, 0.1])
    return {"round": {}, "hex": {"sides": 6}, "tri": {"sides": 3}}[kind]


@register("pen")
def pen(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A pen, 12-15 cm: round or faceted barrel, grip, conical nib, optional clip."""
    length, r = rng.uniform(0.12, 0.15), rng.uniform(0.0038, 0.006)
    cone_len = rng.uniform(0.012, 0.025)
    grip_len = rng.uniform(0.015, 0.035)
    x_cone = length - cone_len
    xs = np.unique(np.concatenate([_stations(0, x_cone, 0.004), _stations(x_cone, length, 0.0015)]))
    radius = np.full_like(xs, r)
    back = rng.uniform(0.001, 0.004)
    radius *= _rounded_ends(xs / back, 1.0, 0.0, 0.35) if rng.random() < 0.6 else 1 - 0.2 * (xs < 0.001)
    grip = (xs > x_cone - grip_len) & (xs < x_cone)
    radius[grip] *= rng.uniform(0.88, 1.05)
    c = np.clip((xs - x_cone) / cone_len, 0, 1)
    r_tip = rng.uniform(0.0006, 0.0012)
    radius = np.where(c > 0, radius[grip].mean() if grip.any() else r, radius)
    radius = radius + (r_tip - radius) * c ** rng.uniform(0.7, 1.4)
    radius[-1] = max(0.4 * r_tip, 0.0003)
    head_from = x_cone - rng.uniform(0.003, 0.012)
    solids = [_radial_tool(xs, radius, head_from, 4, **_barrel_section(rng))]
    if rng.random() < 0.6:
        x0 = rng.uniform(0.004, 0.012)
        solids.append(_clip(rng, x0, x0 + rng.uniform(0.03, 0.05), r))
    return _tool("pen", seed, solids)


@register("marker")
def marker(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A marker, 12-15 cm, thick barrel; capped (the cap is the head) or with its felt tip out."""
    length, r = rng.uniform(0.12, 0.15), rng.uniform(0.007, 0.011)
    section = {"sides": 6} if rng.random() < 0.15 else {}
    capped = rng.random() < 0.55
    solids = []
    if capped:
        cap_len, cap_r = rng.uniform(0.035, 0.055), r + rng.uniform(0.0006, 0.0015)
        x_cap = length - cap_len
        xs = np.unique(np.concatenate([_stations(0, length, 0.003), [x_cap - 1e-4]]))  # a sharp step at the cap
        radius = np.where(xs >= x_cap, cap_r, r)
        radius *= _rounded_ends(xs / length, 0.02, rng.uniform(0.02, 0.06), 0.5)
        solids.append(_radial_tool(xs, radius, x_cap - 5e-5, 4, **section))
        if rng.random() < 0.4:
            solids.append(_clip(rng, x_cap + 0.003, length - 0.006, cap_r, HEAD))
    else:
        collar, tip_len = rng.uniform(0.008, 0.015), rng.uniform(0.005, 0.01)
        tip_r = rng.uniform(0.0015, 0.003)
        x_collar = length - collar - tip_len
        xs = np.unique(np.concatenate([_stations(0, x_collar, 0.004), _stations(x_collar, length, 0.0015)]))
        c = smoothstep((xs - x_collar) / collar)
        radius = r + (tip_r * 1.3 - r) * c
        tip = xs > length - tip_len
        radius[tip] = tip_r * _rounded_ends((xs[tip] - (length - tip_len)) / tip_len, 0.0, 0.4, 0.3)
        radius *= _rounded_ends(xs / length, 0.02, 0.0, 0.5)
        solids.append(_radial_tool(xs, radius, x_collar, 4, **section))
    return _tool("marker", seed, solids)


@register("screwdriver")
def screwdriver(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A screwdriver, 15-25 cm: fluted, faceted or round handle; flat or cross-point bit."""
    length = rng.uniform(0.15, 0.25)
    handle_len = min(rng.uniform(0.08, 0.12), 0.55 * length)
    hr = rng.uniform(0.011, 0.018)
    xs = _stations(0, handle_len, 0.004)
    u = xs / handle_len
    ferrule = rng.uniform(0.35, 0.6)
    radius = hr * (1 + rng.uniform(-0.08, 0.1) * np.sin(np.pi * u))
    radius *= 1 - (1 - ferrule) * smoothstep((u - rng.uniform(0.7, 0.85)) / 0.15)
    radius *= _rounded_ends(u, rng.uniform(0.05, 0.12), 0.0, 0.5)
    style = rng.choice(["fluted", "hex", "round"], p=[0.5, 0.25, 0.25])
    fluted = {"lobes": int(rng.integers(4, 9)), "depth": rng.uniform(0.03, 0.08)}
    section = {"fluted": fluted, "hex": {"sides": 6}}
    handle = _lofted(x_rings(xs, radial_sections(radius, 32, **section.get(style, {}))), BODY, 4)

    sr = rng.uniform(0.002, 0.004)
    bit_len = rng.uniform(0.008, 0.015)
    x_bit = length - bit_len
    xs = np.concatenate([_stations(handle_len - 0.015, x_bit, 0.006)[:-1], _stations(x_bit, length, 0.0015)])
    b = np.clip((xs - (length - bit_len)) / bit_len, 0, 1)
    if rng.random() < 0.6:  # flat blade: widens a little and flattens to a thin edge
        a_y = sr * (1 + rng.uniform(0.0, 0.3) * b)
        a_z = sr + (rng.uniform(0.0003, 0.0006) - sr) * b**0.8
        sections = superellipse(a_y, a_z, np.full(len(xs), 2.0 + 2.0 * b), 16)
    else:  # cross point: a cone
        sections = radial_sections(sr + (0.0005 - sr) * b**0.9, 16)
    shaft = _lofted(x_rings(xs, sections), HEAD, 2)
    return _tool("screwdriver", seed, [handle, shaft])


@register("flashlight")
def flashlight(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A flashlight, 12-25 cm: a body tube, a wider lamp head (the head) and a tail cap."""
    length, r = rng.uniform(0.12, 0.25), rng.uniform(0.01, 0.018)
    head_r = min(r * rng.uniform(1.1, 1.8), 0.026)  # the head still fits a tool holder
    head_len, cone = rng.uniform(0.025, 0.055), rng.uniform(0.008, 0.03)
    x_head = length - head_len
    rings = rng.integers(0, 5)
    grip = [rng.uniform(0.02, x_head - 0.02) for _ in range(rings)]
    xs = np.unique(np.concatenate([_stations(0, length, 0.004), *[[g - 0.0015, g, g + 0.0015] for g in grip]]))
    radius = np.full_like(xs, r)
    for g in grip:  # raised grip rings
        radius[np.abs(xs - g) <= 0.0015] += rng.uniform(0.0005, 0.001)
    tail = rng.uniform(0.01, 0.025)
    radius[xs < tail] *= rng.uniform(1.0, 1.1)
    radius += (head_r - r) * smoothstep((xs - (x_head - cone)) / cone)
    radius *= _rounded_ends(xs / length, rng.uniform(0.01, 0.04), rng.uniform(0.005, 0.02), 0.6)
    sides = int(rng.choice([0, 0, 0, 6, 8]))
    solids = [_radial_tool(xs, radius, x_head - cone, 5, m=32, sides=sides)]
    if rng.random() < 0.4:  # a switch on top of the body
        xs_s = _stations(0, rng.uniform(0.006, 0.012), 0.002) + rng.uniform(0.3, 0.6) * x_head
        solids.append(flat_bar(xs_s, rng.uniform(0.003, 0.005), 0.0025, 3.0, cz=r, chunks=1, m=12))
    return _tool("flashlight", seed, solids)


def _ring(centre, radius, band, height, stretch, code=BODY) -> Solid:
    """A flat finger ring around z at ``centre``, elliptic by ``stretch`` (x, y) factors."""
    section = superellipse(band / 2, height / 2, 3.0, 12) + [radius - band / 2, 0.0]
    solid = revolve(section, 32, code)
    solid.pieces = sector_hulls(np.zeros((0, 2)), section, 12)
    return solid.moved(scale=(stretch[0], stretch[1], 1.0), offset=centre)


@register("scissors")
def scissors(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """Closed scissors, 15-22 cm: two stacked blades, shanks and two finger rings."""
    length = rng.uniform(0.15, 0.22)
    t = rng.uniform(0.0015, 0.0025)
    rings, ring_h = [], rng.uniform(0.004, 0.007)
    for side in (1, -1):
        radius = rng.uniform(0.011, 0.017) if side > 0 else rng.uniform(0.011, 0.022)
        rings.append((side, radius, rng.uniform(0.004, 0.007), (rng.uniform(1.0, 1.5), rng.uniform(0.8, 1.0))))
    back = max(2 * r * s[0] for _, r, _, s in rings)
    x_pivot = max(length * rng.uniform(0.38, 0.5), back + 0.012)
    width = rng.uniform(0.012, 0.02)
    blunt = rng.random() < 0.3
    drop, kind, k = rng.uniform(0.2, 0.8), rng.choice(["power", "round"]), rng.uniform(1.2, 2.5)
    xs = np.concatenate([_stations(x_pivot - 0.012, x_pivot, 0.004)[:-1], _stations(x_pivot, length, STEP)])
    u = np.clip((xs - x_pivot) / (length - x_pivot), 0, 1)
    taper = _profile(u, kind, k)
    spine = width / 2 - drop * (width - (0.005 if blunt else 0.0008)) * taper
    edge = -width / 2 + (1 - drop) * (width - (0.005 if blunt else 0.0008)) * taper
    rounding = _rounded_ends(u, 0.0, 0.04 if blunt else 0.0, 0.3)
    thick = t * (1 - 0.3 * u)
    solids = []
    for layer, (side, radius, band, stretch) in enumerate(rings):
        zc = t / 2 + layer * (t - 0.0002)  # the blades overlap a little so the union fuses them
        sp, ed = side * spine * rounding, side * edge * rounding
        solids.append(blade(xs, sp, ed, thick, cz=zc, bevel=rng.uniform(0.4, 0.8), chunks=4))
        cx, cy = radius * stretch[0], side * (radius * stretch[1] + rng.uniform(0.001, 0.004))
        ring_z = zc + rng.uniform(-0.3, 0.3) * ring_h * 0.5
        solids.append(_ring((cx, cy, ring_z), radius, band, ring_h, stretch))
        # The shank runs from the ring's front to the pivot, thinning to the blade's thickness.
        x0 = cx + radius * stretch[0] - band * stretch[0] / 2
        xs_s = _stations(x0, x_pivot + 0.004, 0.004)
        s = smoothstep((xs_s - x0) / (x_pivot - x0))
        solids.append(
            flat_bar(
                xs_s,
                rng.uniform(0.003, 0.0045) * (1 - 0.3 * s) + 0.003 * s,
                (ring_h + (t - ring_h) * s) / 2,
                2.5,
                cy=cy * (1 - s) + side * 0.002 * s,
                cz=ring_z + (zc - ring_z) * s,
                chunks=3,
                m=12,
            )
        )
    pr, pz = rng.uniform(0.0025, 0.004), 2 * t + 0.0006
    pivot = revolve(np.array([[0, -0.0006], [pr, -0.0006], [pr, pz], [0, pz]]), 16)
    pivot.pieces = [pivot.vertices.copy()]
    solids.append(pivot.moved(offset=(x_pivot, 0, 0)))
    return _tool("scissors", seed, solids)


@register("can_opener")
def can_opener(rng: np.random.Generator, seed: int) -> PartLabelledObject:
    """A can opener, 15-20 cm: a hand-crank opener (two arms, a gear housing with a cutting
    wheel and a turning key) or a lever opener (a flat bar with a hooked cutting point)."""
    length = rng.uniform(0.15, 0.20)
    if rng.random() < 0.6:
        head_len = rng.uniform(0.035, 0.05)
        wheel_r = rng.uniform(0.008, 0.013)
        x_head = length - head_len
        hw, ht = rng.uniform(0.015, 0.0225), rng.uniform(0.005, 0.008)
        front = length - wheel_r * rng.uniform(0.3, 0.6)  # the wheel sticks out in front
        xs = _stations(x_head, front, 0.003)
        rounded = _rounded_ends((xs - x_head) / (front - x_head), 0.1, 0.2, 0.6)
        housing = flat_bar(xs, hw * rounded, ht, rng.uniform(3.0, 6.0), code=HEAD, chunks=2)
        half = 0.00075
        wheel = revolve(np.array([[0, -half], [wheel_r, -half], [wheel_r, half], [0, half]]), 32, HEAD)
        wheel.pieces = [wheel.vertices.copy()]
        # Axis along y, the wheel's front at the tip and its bottom level with the housing's.
        wheel = wheel.moved(rotation_x(np.pi / 2), offset=(length - wheel_r, rng.uniform(-0.3, 0.3) * hw, wheel_r - ht))
        stem_r, stem_h = rng.uniform(0.004, 0.006), rng.uniform(0.006, 0.01)
        key = revolve(np.array([[0, 0], [stem_r, 0], [stem_r, ht + stem_h], [0, ht + stem_h]]), 20, HEAD)
        key.pieces = [key.vertices.copy()]
        xk = x_head + rng.uniform(0.4, 0.6) * (front - x_head)
        wing_h = rng.uniform(0.008, 0.014)
        wing = flat_bar(
            _stations(xk - 0.0025, xk + 0.0025, 0.001),
            rng.uniform(0.012, 0.02),
            wing_h / 2,
            4.0,
            cz=ht + stem_h + wing_h / 2 - 0.001,
            code=HEAD,
            chunks=1,
            m=12,
        )
        solids = [housing, wheel, key.moved(offset=(xk, 0, 0)), wing]
        aw, at, gap = rng.uniform(0.006, 0.009), rng.uniform(0.0035, 0.006), rng.uniform(0.001, 0.004)
        xs = _stations(0, x_head + 0.01, 0.005)
        u = xs / xs[-1]
        spread = rng.uniform(0.0, 0.008)
        for side in (1, -1):
            w = aw * (1 + rng.uniform(-0.1, 0.2) * np.sin(np.pi * u)) * _rounded_ends(u, 0.05, 0.0, 0.5)
            cy = side * (aw + gap / 2 + spread * (1 - u) ** 2)
            solids.append(flat_bar(xs, w, at, rng.uniform(2.5, 4.0), cy=cy, chunks=3))
        return _tool("can_opener", seed, solids)

    bw, bt = rng.uniform(0.006, 0.012), rng.uniform(0.001, 0.002)
    grip_len = length * rng.uniform(0.45, 0.65)
    xs = _stations(0, grip_len, 0.005)
    u = xs / grip_len
    gw = (bw + rng.uniform(0.002, 0.005)) * _rounded_ends(u, 0.06, 0.05, 0.5)
    grip = flat_bar(xs, gw, rng.uniform(0.004, 0.007) * _rounded_ends(u, 0.06, 0.1, 0.6), 3.0, chunks=3)
    hook = rng.uniform(0.006, 0.012)  # how far the cutting point bends sideways
    xs = _stations(grip_len - 0.01, length, STEP)
    u = (xs - xs[0]) / (length - xs[0])
    bend = smoothstep((u - 0.7) / 0.3)
    w = bw * (1 - 0.85 * bend) * (1 + rng.uniform(0, 0.4) * np.sin(np.pi * np.clip(u * 1.3, 0, 1)))
    bar = flat_bar(xs, w, bt / 2 * (1 - 0.4 * bend), 4.0, cy=-hook * bend**2, code=HEAD, chunks=4)
    return _tool("can_opener", seed, [grip, bar])
