"""Part coordinate systems from features: the 3-2-1 alignment.

The primary feature (a plane) fixes the part's z axis and z = 0; the secondary fixes the
x and y axes and y = 0: a line (or an axis: a cylinder, a cone, a slot's normal) lies
along x, its direction projected onto the primary plane; a second plane's normal into the
material is y and the face y = 0 (the part lies at y > 0 of it). The tertiary (a point, a
plane, or the centre of a circle, sphere, cylinder or slot) fixes x = 0: a plane where it
meets the x axis (the origin is then the three planes' common point), the others at their
location. The part's z axis points out of the material of the primary face (towards the
side the probe touched it from); a line's direction runs from its first probed point
towards its last.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from probescan.errors import IllConditionedError, InputError
from probescan.geometry.registration import register_rigid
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
    b = float((s0 - o) @ y)
    a = float((p3 - o) @ x)
    if tertiary.kind == "plane":  # the origin on the plane itself: the three planes' point
        n3 = tertiary.shape.axis
        if abs(float(n3 @ x)) > np.sin(np.radians(MIN_SECONDARY_ANGLE_DEG)):
            a = float(n3 @ (p3 - o - b * y)) / float(n3 @ x)
    origin = o + x * a + y * b
    R = np.stack([x, y, z])  # rows: the part's axes in the world
    return RigidTransform(R, -R @ origin, "part", "world")


MIN_DIRECTION_SCALE_MM = 10.0
"""A feature's direction mismatch counts as if over at least this length (mm per rad)."""
_MAX_ITERATIONS = 50


def _nominal_residuals(
    T: RigidTransform, features: Sequence[Feature], nominals: Sequence[tuple]
) -> np.ndarray:
    """Deviations (M,) of the features, mapped by ``T_part_world``, from their nominals."""
    r = []
    for f, (pn, un) in zip(features, nominals, strict=True):
        loc = T.apply(feature_location(f))
        d = loc - pn
        if un is None or f.kind in ("sphere", "point"):
            r.extend(d)
            continue
        u = T.rotate(f.shape.axis)
        s = 1.0 if u @ un >= 0 else -1.0
        scale = max(MIN_DIRECTION_SCALE_MM, _extent(f))
        r.extend(scale * (s * u - un))
        if f.kind in ("plane", "slot"):
            r.append(d @ un)
        elif f.kind in ("circle",):
            r.extend(d)
        else:  # an axis: its position across itself
            r.extend(d - un * (d @ un))
    return np.array(r)


def _extent(f: Feature) -> float:
    p = f.contact_points
    return float(np.linalg.norm(p - p.mean(axis=0), axis=1).max()) if len(p) > 1 else 0.0


def align_to_nominals(
    features: Sequence[Feature],
    nominals: Sequence[tuple[np.ndarray, np.ndarray | None]],
    *,
    T_init: RigidTransform | None = None,
) -> tuple[RigidTransform, float]:
    """``T_part_world`` that best fits features onto their nominals (iterative alignment).

    Minimises, by Gauss-Newton over the part's six degrees of freedom, the squared
    deviations of each feature from its nominal in the part frame: a plane's or slot's
    offset along its nominal normal, an axis' position across it, a circle's, sphere's or
    point's centre, and every direction's mismatch times the feature's extent (at least
    :data:`MIN_DIRECTION_SCALE_MM`). Planes and axes constrain only what they fix, as a
    coordinate-measuring machine's iterative alignment does.

    Parameters
    ----------
    features : sequence of Feature
        Fitted in the world frame.
    nominals : sequence of (ndarray (3,), ndarray (3,) or None)
        Each feature's nominal location (mm) and direction (unit) in the part frame.
    T_init : RigidTransform, optional
        A start (a 3-2-1 alignment); otherwise the rigid registration of the features'
        locations onto the nominal locations.

    Returns
    -------
    RigidTransform, float
        ``T_part_world`` and the residuals' RMS (mm).

    Raises
    ------
    IllConditionedError
        Features that do not fix all six degrees of freedom (the rank is given).
    """
    nominals = [(np.asarray(pn, float), None if un is None else np.asarray(un, float) /
                 np.linalg.norm(un)) for pn, un in nominals]  # fmt: skip
    if T_init is None:
        if len(features) < 3:
            raise IllConditionedError("a best fit to nominals needs 3 or more features or a start")
        loc = np.stack([feature_location(f) for f in features])
        T_init = register_rigid(loc, np.stack([pn for pn, _ in nominals]), src="world",
                                dst="part").T  # fmt: skip
    T = T_init
    step = np.full(6, np.inf)
    for _ in range(_MAX_ITERATIONS):
        r = _nominal_residuals(T, features, nominals)
        J = np.empty((len(r), 6))
        h = 1e-7
        for k in range(6):
            dT = RigidTransform.from_rt(np.eye(6)[k] * h, "part", "part")
            J[:, k] = (_nominal_residuals(dT @ T, features, nominals) - r) / h
        sv = np.linalg.svd(J, compute_uv=False)
        rank = int(np.sum(sv > 1e-9 * sv[0]))
        if rank < 6:
            raise IllConditionedError(
                f"the nominal features fix {rank} of the part's 6 degrees of freedom: add a "
                "feature that constrains the rest"
            )
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
        T = RigidTransform.from_rt(step, "part", "part") @ T
        if np.max(np.abs(step)) < 1e-12:
            break
    r = _nominal_residuals(T, features, nominals)
    return T, float(np.sqrt(np.mean(r**2)))
