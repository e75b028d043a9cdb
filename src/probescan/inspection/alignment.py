"""Part coordinate systems from features: the 3-2-1 alignment.

The primary feature (a plane) fixes the part's z axis and z = 0; the secondary fixes the
x and y axes and y = 0: a line (or an axis: a cylinder, a cone, a slot's normal) lies
along x, its direction projected onto the primary plane; a second plane's normal into the
material is y and the face y = 0 (the part lies at y > 0 of it). The tertiary (a point, a
plane, or the centre of a circle, sphere, cylinder or slot) fixes x = 0. The part's z
axis points out of the material of the primary face (towards the side the probe touched
it from); a line's direction runs from its first probed point towards its last.
"""

from __future__ import annotations

import numpy as np

from probescan.errors import IllConditionedError, InputError
from probescan.geometry.transform import RigidTransform
from probescan.inspection.features import Feature

MIN_SECONDARY_ANGLE_DEG = 10.0
"""A secondary direction closer than this to the primary normal does not fix the x axis."""


def feature_direction(f: Feature) -> np.ndarray:
    """The unit direction of a feature's axis or normal (a line's from its first point)."""
    if f.kind == "point" or f.kind == "sphere":
        raise InputError(f.name, f"a {f.kind} has no direction")
    u = np.asarray(f.shape.axis, dtype=np.float64)
    if f.kind == "line" and len(f.contact_points) >= 2:
        if (f.contact_points[-1] - f.contact_points[0]) @ u < 0:
            u = -u
    return u


def feature_location(f: Feature, plane: Feature | None = None) -> np.ndarray:
    """A feature's location (3,): its centre or point; an axis' crossing of ``plane``."""
    p = np.asarray(f.shape.point, dtype=np.float64)
    if f.kind in ("cylinder", "cone", "line") and plane is not None:
        u, n = f.shape.axis, plane.shape.axis
        denom = float(u @ n)
        if abs(denom) > 1e-9:
            return p + u * float((plane.shape.point - p) @ n) / denom
    if f.kind == "cone":
        return np.asarray(f.shape.apex, dtype=np.float64)
    return p


def material_normal(plane: Feature) -> np.ndarray:
    """A plane feature's normal pointing out of the material (towards the probe's side)."""
    n = np.asarray(plane.shape.axis, dtype=np.float64)
    if plane.material == "inside":  # the plane's normal points into the material
        return -n
    if plane.material == "outside":
        return n
    # Unknown material side (points of a scan): towards the frame's origin, the scanner.
    return -n if float(plane.shape.point @ n) > 0 else n


def align_321(primary: Feature, secondary: Feature, tertiary: Feature) -> RigidTransform:
    """``T_part_world`` from a plane, a direction and a point (module doc).

    Raises
    ------
    InputError
        A primary that is not a plane, a secondary without a direction, a tertiary
        without a location.
    IllConditionedError
        A secondary direction within :data:`MIN_SECONDARY_ANGLE_DEG` of the primary normal.
    """
    if primary.kind != "plane":
        raise InputError(primary.name, f"the primary datum must be a plane, not a {primary.kind}")
    z = material_normal(primary)
    d = -material_normal(secondary) if secondary.kind == "plane" else feature_direction(secondary)
    v = d - z * float(d @ z)
    angle = float(np.degrees(np.arcsin(min(np.linalg.norm(v), 1.0))))
    if angle < MIN_SECONDARY_ANGLE_DEG:
        raise IllConditionedError(
            f"the secondary datum {secondary.name} is {angle:.1f} deg from the primary "
            f"{primary.name}'s normal: it does not fix the part's axes (need "
            f"{MIN_SECONDARY_ANGLE_DEG:g} deg or more)"
        )
    v /= np.linalg.norm(v)
    if secondary.kind == "plane":  # its normal into the material is y, the face y = 0
        y = v
        x = np.cross(y, z)
    else:  # its direction is x, the line y = 0
        x = v
        y = np.cross(z, x)
    o = primary.shape.point
    s0 = feature_location(secondary, primary)
    p3 = feature_location(tertiary, primary)
    origin = o + x * float((p3 - o) @ x) + y * float((s0 - o) @ y)
    R = np.stack([x, y, z])  # rows: the part's axes in the world
    return RigidTransform(R, -R @ origin, "part", "world")
