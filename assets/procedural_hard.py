"""Samplers for shapes that are hard to grasp: flat things, tools, fragile-but-heavy produce.

Real household objects that are hard for a parallel-jaw lift, with the true mass: knives,
scissors and cutting boards lying flat (1-3 cm tall), hammers and wrenches whose mass sits in a
head at one end of a long handle, and pans. Fruit and eggs are light-to-medium and fragile, so
no single grip force is safe for them and for a full bottle. Dimensions are from real objects (each
sampler's docstring); every part is an exact convex box or revolved 32-gon, lying on z = 0.
Crush forces of produce are measured values (see ``_EGG`` and ``_FRUIT``), not the material model.
"""

from __future__ import annotations

import numpy as np

from masslift.assets.materials import crush_force_n, get_material
from masslift.assets.procedural_design import (
    Design,
    box,
    part,
    pick,
    revolved,
    uniform,
)
from masslift.assets.procedural_shapes import N_SEGMENTS, PHASE_RAD, ring_scale

# Half-height of a lying n-gon cylinder of unit radius (its flat faces lie on the table).
_FLAT = ring_scale(2 * np.pi / N_SEGMENTS) * float(np.cos(PHASE_RAD))


def _design(category, material, parts, params, crush=None) -> Design:
    return Design(
        category=category,
        material=material,
        parts=tuple(parts),
        collision="parts",
        friction=get_material(material).friction,
        crush_force_n=crush
        if crush is not None
        else crush_force_n(material, category, hollow=False),
        wall_thickness_m=None,
        fill_fraction=0.0,
        params=params,
    )


_KNIFE_HANDLE = {"wood_oak": (0.4,), "plastic_abs": (0.6,)}


def knife(rng: np.random.Generator) -> Design:
    """Kitchen knife lying on its side: a handle and a thin steel blade along +x.

    Paring to chef's knives: blade 8-20 cm long, 1.5-4.5 cm wide, 1.5-2.5 mm thick; handle
    9-13 cm long, 1.8-2.6 cm wide, 1.4-2.3 cm tall; 40-250 g.
    """
    handle_mat, _ = pick(rng, _KNIFE_HANDLE)
    lh, wh, hh = uniform(rng, 0.09, 0.13), uniform(rng, 0.018, 0.026), uniform(rng, 0.014, 0.023)
    lb, wb, tb = uniform(rng, 0.08, 0.20), uniform(rng, 0.015, 0.045), uniform(rng, 0.0015, 0.0025)
    parts = [
        part(rng, "handle", handle_mat, "box", box((0, -wh / 2, 0), (lh, wh / 2, hh))),
        part(rng, "blade", "steel", "box", box((lh, -wb / 2, 0), (lh + lb, wb / 2, tb))),
    ]
    params = {"handle_m": (lh, wh, hh), "blade_m": (lb, wb, tb), "grasp": "handle",
              "grasp_width_m": wh}  # fmt: skip
    return _design("knife", handle_mat, parts, params)


def scissors(rng: np.random.Generator) -> Design:
    """Scissors lying flat: a plastic grip block (the two finger loops) and closed steel blades.

    Office and kitchen scissors: 15-25 cm long, 6-9 cm across the loops, 1.0-1.6 cm thick at
    the loops and 3-5 mm at the blades; 50-150 g.
    """
    lg, wg, hg = uniform(rng, 0.06, 0.09), uniform(rng, 0.06, 0.09), uniform(rng, 0.010, 0.016)
    lb, wb, tb = uniform(rng, 0.08, 0.15), uniform(rng, 0.012, 0.02), uniform(rng, 0.003, 0.005)
    # The loops are rings, not slabs: the grip block holds 40-60 % plastic by volume.
    fill = uniform(rng, 0.4, 0.6)
    parts = [
        part(rng, "grip", "plastic_abs", "box", box((0, -wg / 2, 0), (lg, wg / 2, hg * fill))),
        part(rng, "pivot", "plastic_abs", "box",
             box((0, -wb / 2, hg * fill), (lg, wb / 2, hg))),
        part(rng, "blades", "steel", "box", box((lg, -wb / 2, 0), (lg + lb, wb / 2, tb))),
    ]  # fmt: skip
    params = {"grip_m": (lg, wg, hg), "blades_m": (lb, wb, tb), "grasp": "grip",
              "grasp_width_m": wg}  # fmt: skip
    return _design("scissors", "plastic_abs", parts, params)


_BOARD = {"wood_pine": (0.3,), "wood_oak": (0.4,), "plastic_pp": (0.3,)}


def cutting_board(rng: np.random.Generator) -> Design:
    """Cutting board lying flat, grasped across its width: 20-38 x 12-22 x 1-2.5 cm, 0.2-2 kg."""
    material, _ = pick(rng, _BOARD)
    x, y, z = uniform(rng, 0.20, 0.38), uniform(rng, 0.12, 0.22), uniform(rng, 0.01, 0.025)
    parts = [part(rng, "board", material, "box", box((0, 0, 0), (x, y, z)))]
    params = {"size_m": (x, y, z), "grasp": "side", "grasp_width_m": y}
    return _design("cutting_board", material, parts, params)


def wrench(rng: np.random.Generator) -> Design:
    """Open-end wrench lying flat: a steel bar with a wider head at one end.

    Combination wrenches 8-19 mm: 12-25 cm long, shank 1.2-2 cm wide and 4-7 mm thick, head
    2.5-4.5 cm across and 6-10 mm thick; 30-250 g.
    """
    L, ws, ts = uniform(rng, 0.12, 0.25), uniform(rng, 0.012, 0.02), uniform(rng, 0.004, 0.007)
    lh, wh, th = uniform(rng, 0.02, 0.035), uniform(rng, 0.025, 0.045), uniform(rng, 0.006, 0.01)
    parts = [
        part(rng, "shank", "steel", "box", box((0, -ws / 2, 0), (L, ws / 2, ts))),
        part(rng, "head", "steel", "box", box((L, -wh / 2, 0), (L + lh, wh / 2, th))),
    ]
    params = {"shank_m": (L, ws, ts), "head_m": (lh, wh, th), "grasp": "shank",
              "grasp_width_m": ws}  # fmt: skip
    return _design("wrench", "steel", parts, params)


# Material: (weight, wall range m, handle material).
_PAN = {
    "steel": (0.35, (0.0015, 0.003), "plastic_abs"),
    "aluminium": (0.35, (0.002, 0.004), "plastic_abs"),
    "cast_iron": (0.30, (0.004, 0.0055), "cast_iron"),
}


def pan(rng: np.random.Generator) -> Design:
    """Frying or sauce pan: a shallow round body and a long handle along +x.

    Pans 14-24 cm across (what the 26 cm stroke spans), 4-7 cm deep, handles 15-22 cm long.
    Steel and aluminium pans (walls 1.5-4 mm, plastic handles) weigh 0.4-1.6 kg; cast-iron
    skillets (walls 4-5.5 mm, cast handle) 1-3 kg, like 6-9 inch skillets. The mass sits in the
    body, away from the handle.
    """
    material, (_, wall, handle_mat) = pick(rng, _PAN)
    t, R, H = uniform(rng, *wall), uniform(rng, 0.07, 0.12), uniform(rng, 0.04, 0.07)
    levels = [(0.0, 0.0, R), (t, 0.0, R), (t, R - t, R), (H, R - t, R)]
    lh, rh = uniform(rng, 0.15, 0.22), uniform(rng, 0.009, 0.013)
    handle = revolved([(R - t, 0.0, rh), (R + lh, 0.0, rh)], axis="x",
                      origin=(0.0, 0.0, H - _FLAT * rh))  # fmt: skip
    parts = [
        part(rng, "body", material, "revolved", revolved(levels)),
        part(rng, "handle", handle_mat, "revolved", handle),
    ]
    params = {"radius_m": R, "depth_m": H, "wall_m": t, "handle_m": (lh, rh), "grasp": "body",
              "grasp_width_m": 2 * R}  # fmt: skip
    return _design("pan", material, parts, params, crush=crush_force_n(material, "pan", t))


# Hen's eggs: 50-70 g, 4.2-4.8 cm wide, 5.3-6.2 cm long; shells break under a quasi-static
# squeeze of 30-45 N (breaking-strength reviews of eggshell quality, e.g. Ketta & Tumova 2016,
# Czech J. Anim. Sci. 61: 299-309).
_EGG = {"radius_m": (0.021, 0.024), "length_ratio": (1.25, 1.32), "crush_n": (30.0, 45.0)}
# Fruit: (weight, radius range m, density kg/m^3 range, crush force N range). Squeezes that
# bruise or split them between two ~1 cm^2 pads: ripe tomatoes 15-30 N, apples 40-80 N,
# oranges 50-90 N (fruit firmness and bruise-threshold measurements, e.g. Li & Thomas 2014,
# Postharvest Biol. Technol. 87: 50-60, on tomato; Stropek & Golacki 2015, on apple).
_FRUIT = {
    "tomato": (0.35, (0.025, 0.040), (950.0, 1010.0), (15.0, 30.0)),
    "apple": (0.35, (0.032, 0.045), (780.0, 880.0), (40.0, 80.0)),
    "orange": (0.30, (0.032, 0.045), (850.0, 950.0), (50.0, 90.0)),
}


def egg(rng: np.random.Generator) -> Design:
    """A hen's egg lying on its side (see ``_EGG``): light, and breaks under a firm squeeze."""
    r = uniform(rng, *_EGG["radius_m"])
    half = r * uniform(rng, *_EGG["length_ratio"])
    # A prolate solid of revolution along x, sampled at 8 levels of an ellipse.
    xs = np.linspace(-half, half, 9)
    rs = r * np.sqrt(np.maximum(1.0 - (xs / half) ** 2, 0.0))
    rs[0] = rs[-1] = 0.2 * r  # flat caps keep the end pieces convex with volume
    levels = [(float(x), 0.0, float(max(rr, 0.2 * r))) for x, rr in zip(xs, rs, strict=True)]
    body = revolved(levels, axis="x", origin=(half, 0.0, _FLAT * r))
    parts = [part(rng, "shell", "egg", "revolved", body)]
    params = {"radius_m": r, "half_length_m": half, "grasp": "body", "grasp_width_m": 2 * r}
    return _design("egg", "egg", parts, params, crush=uniform(rng, *_EGG["crush_n"]))


def fruit(rng: np.random.Generator) -> Design:
    """A tomato, apple or orange (see ``_FRUIT``): a slightly flattened ball of produce."""
    kind, (_, radii, _, crush) = pick(rng, _FRUIT)
    r = uniform(rng, *radii)
    squash = uniform(rng, 0.85, 0.95)  # fruit are wider than tall
    zs = np.linspace(0.0, 2 * r * squash, 9)
    rs = r * np.sqrt(np.maximum(1.0 - ((zs - r * squash) / (r * squash)) ** 2, 0.0))
    levels = [(float(z), 0.0, float(max(rr, 0.25 * r))) for z, rr in zip(zs, rs, strict=True)]
    parts = [part(rng, "flesh", kind, "revolved", revolved(levels))]
    params = {"kind": kind, "radius_m": r, "squash": squash, "grasp": "body",
              "grasp_width_m": 2 * r}  # fmt: skip
    return _design("fruit", kind, parts, params, crush=uniform(rng, *crush))


__all__ = ["cutting_board", "egg", "fruit", "knife", "pan", "scissors", "wrench"]
