"""A probed block for the plan's tests: datum faces A (top), B (side), C (end), a bore and a
slot, measured with a ball tip, placed far from the scanner with a rotation."""

from __future__ import annotations

import numpy as np

from probescan.geometry.transform import RigidTransform

BALL = 1.5
BORE = (30.0, 20.0, 10.0)  # centre x, y and radius in the part frame
SLOT = (60.0, 6.0)  # the slot's middle x and half width
T_WORLD_PART = RigidTransform.from_rt([0.3, -0.5, 0.9, 120.0, -80.0, 600.0], "world", "part")


def probed_block(seed: int = 0, noise_mm: float = 0.0, tilt_bore: float = 0.0):
    """Ball centres (N, 3) in the world, their ids (from 1) and the plan's groups of ids.

    The block fills x in [0, 80], y in [0, 40], z in [-20, 0]; its material is below the top
    face A (z = 0), beyond the side face B (y = 0) and the end face C (x = 0).
    """
    rng = np.random.default_rng(seed)
    groups, pts = {}, []

    def add(name, p):
        start = len(pts) + 1
        pts.extend(p)
        groups[name] = list(range(start, start + len(p)))

    xy = rng.uniform([5, 5], [75, 35], (10, 2))
    add("A", np.column_stack([xy, np.full(10, BALL)]))
    xz = rng.uniform([5, -18], [75, -3], (6, 2))
    add("B", np.column_stack([xz[:, 0], np.full(6, -BALL), xz[:, 1]]))
    yz = rng.uniform([5, -18], [35, -3], (4, 2))
    add("C", np.column_stack([np.full(4, -BALL), yz[:, 0], yz[:, 1]]))
    t = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    z = np.tile([-4.0, -10.0, -16.0, -7.0], 4)
    r = BORE[2] - BALL
    add("bore", np.column_stack([BORE[0] + r * np.cos(t) + tilt_bore * z,
                                 BORE[1] + r * np.sin(t), z]))  # fmt: skip
    ys = rng.uniform(5, 35, (2, 5))
    zs = rng.uniform(-8, -2, (2, 5))
    add("slot_a", np.column_stack([np.full(5, SLOT[0] - SLOT[1] + BALL), ys[0], zs[0]]))
    add("slot_b", np.column_stack([np.full(5, SLOT[0] + SLOT[1] - BALL), ys[1], zs[1]]))
    p = np.array(pts) + rng.normal(0, noise_mm, (len(pts), 3))
    return T_WORLD_PART.apply(p), list(range(1, len(pts) + 1)), groups


def plan_dict(groups):
    out = {
        "A": T_WORLD_PART.rotate([0, 0, 1.0]).tolist(),
        "B": T_WORLD_PART.rotate([0, -1.0, 0]).tolist(),
        "C": T_WORLD_PART.rotate([-1.0, 0, 0]).tolist(),
    }
    return {
        "format": "probescan.inspection_plan",
        "version": 1,
        "features": [
            {"name": "A", "kind": "plane", "points": groups["A"], "outward": out["A"]},
            {"name": "B", "kind": "plane", "points": groups["B"], "outward": out["B"]},
            {"name": "C", "kind": "plane", "points": groups["C"], "outward": out["C"]},
            {"name": "bore", "kind": "cylinder", "points": groups["bore"], "material": "outside"},
            {
                "name": "slot",
                "kind": "slot",
                "points_a": groups["slot_a"],
                "points_b": groups["slot_b"],
                "material": "outside",
            },
        ],  # fmt: skip
        "alignment": {"primary": "A", "secondary": "B", "tertiary": "C"},
        "characteristics": [
            {
                "name": "bore diameter",
                "type": "size",
                "feature": "bore",
                "nominal": 20.0,
                "tolerance": 0.02,
            },
            {
                "name": "bore position",
                "type": "position",
                "feature": "bore",
                "nominal": [BORE[0], BORE[1], 0.0],
                "tolerance": 0.05,
            },
            {
                "name": "bore perpendicular to A",
                "type": "perpendicularity",
                "feature": "bore",
                "datum": "A",
                "tolerance": 0.02,
            },
            {"name": "flatness of A", "type": "flatness", "feature": "A", "tolerance": 0.02},
            {
                "name": "B perpendicular to A",
                "type": "perpendicularity",
                "feature": "B",
                "datum": "A",
                "tolerance": 0.02,
            },
            {
                "name": "slot width",
                "type": "size",
                "feature": "slot",
                "nominal": 12.0,
                "tolerance": [-0.01, 0.03],
            },
            {
                "name": "slot from C",
                "type": "distance",
                "features": ["C", "slot"],
                "nominal": SLOT[0],
                "tolerance": 0.05,
            },
            {
                "name": "A to B",
                "type": "angle",
                "features": ["A", "B"],
                "nominal": 90.0,
                "tolerance": 0.05,
            },
            {
                "name": "bore cylindricity",
                "type": "cylindricity",
                "feature": "bore",
                "tolerance": 0.02,
            },
            {
                "name": "bore from B along y",
                "type": "distance",
                "features": ["B", "bore"],
                "nominal": BORE[1],
                "tolerance": 0.05,
                "along": "y",
            },
        ],  # fmt: skip
    }
