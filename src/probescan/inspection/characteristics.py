"""Characteristics of a part evaluated from its features in the part's frame.

Sizes (a diameter, a slot's width), distances and angles carry a nominal and two limits;
form (flatness, straightness, roundness, cylindricity: minimum-zone, ISO 1101's default),
orientation (parallelism, perpendicularity: the width of the narrowest zone oriented to
the datum that holds the feature's surface, or its axis over its length; a plane
perpendicular to a datum plane has its zone turned about the datum's normal to its
minimum, ISO 1101's zone) and position (the diameter
of the cylinder about the nominal location, across the feature's axis, that holds its
location; a sphere or point's: in 3-D) carry an upper limit. :func:`measure` gives one
characteristic's value; the plan (:mod:`probescan.inspection.plan`) adds its uncertainty
and its decision.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull

from probescan.errors import InputError
from probescan.geometry.features import fit_shape
from probescan.geometry.transform import RigidTransform
from probescan.inspection.alignment import feature_direction, feature_location
from probescan.inspection.features import Feature

FORM = {"flatness": "plane", "straightness": "line", "roundness": "circle",
        "cylindricity": "cylinder"}  # fmt: skip
ORIENTATION = ("parallelism", "perpendicularity")
LIMITED = ("size", "distance", "angle")
TYPES = (*LIMITED, "position", *FORM, *ORIENTATION)
_AXES = {"x": 0, "y": 1, "z": 2}
_AXIAL = ("line", "cylinder", "cone")


@dataclass(frozen=True)
class CharacteristicSpec:
    """One characteristic of an inspection plan.

    Parameters
    ----------
    name : str
    type : str
        One of :data:`TYPES`.
    features : tuple of str
        The feature (one), or the two features of a distance or an angle.
    datum : str or None
        The datum feature of an orientation.
    nominal : float or tuple of float
        mm (deg for an angle); a position's nominal location (3,) in the part frame; 0 for
        form and orientation.
    lower, upper : float
        The limits of the measured value (for form, orientation and position: 0 and the
        tolerance).
    along : str or None
        A distance's part axis (``x``, ``y``, ``z``): the distance along it only.
    """

    name: str
    type: str
    features: tuple[str, ...]
    datum: str | None
    nominal: Any
    lower: float
    upper: float
    along: str | None = None

    @property
    def unit(self) -> str:
        return "deg" if self.type == "angle" else "mm"


def spec_from_dict(d: Mapping[str, Any], source: str) -> CharacteristicSpec:
    """A characteristic from its plan entry; InputError naming ``source`` when malformed."""
    name = str(d.get("name", ""))
    where = f"characteristic {name or '(unnamed)'}"
    kind = d.get("type")
    if kind not in TYPES:
        raise InputError(source, f"{where}: type {kind!r} is not one of {', '.join(TYPES)}")
    if kind in ("distance", "angle"):
        feats = d.get("features")
        if not isinstance(feats, list | tuple) or len(feats) != 2:
            raise InputError(source, f"{where}: a {kind} needs 'features: [A, B]'")
    else:
        if "feature" not in d:
            raise InputError(source, f"{where}: needs 'feature'")
        feats = [d["feature"]]
    datum = d.get("datum")
    if kind in ORIENTATION and datum is None:
        raise InputError(source, f"{where}: a {kind} needs a 'datum'")
    tol = d.get("tolerance")
    try:
        if kind in LIMITED:
            nominal = float(d["nominal"])
            if isinstance(tol, list | tuple):
                lower, upper = nominal + float(tol[0]), nominal + float(tol[1])
            else:
                lower, upper = nominal - float(tol), nominal + float(tol)
        else:
            nominal = tuple(float(v) for v in d["nominal"]) if kind == "position" else 0.0
            if kind == "position" and len(nominal) != 3:
                raise ValueError("a position's nominal is [x, y, z]")
            lower, upper = 0.0, float(tol)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        what = " and 'nominal'" if kind in LIMITED or kind == "position" else ""
        raise InputError(source, f"{where}: needs a numeric 'tolerance'{what} ({exc})") from None
    if not lower <= upper:
        raise InputError(source, f"{where}: its lower limit exceeds its upper one")
    along = d.get("along")
    if along is not None and (kind != "distance" or along not in _AXES):
        raise InputError(source, f"{where}: 'along' is x, y or z, for a distance")
    return CharacteristicSpec(name or f"{kind} of {feats[0]}", kind, tuple(map(str, feats)),
                              None if datum is None else str(datum), nominal, lower, upper,
                              along)  # fmt: skip


def _spread(p: np.ndarray, u: np.ndarray) -> float:
    h = p @ u
    return float(h.max() - h.min())


def _length(f: Feature) -> float:
    return _spread(f.contact_points, f.shape.axis)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise InputError("characteristic", "the feature and its datum leave no zone direction")
    return v / n


_ZONE_TURN_DEG = 45.0
"""How far the minimum zone of a plane perpendicular to a datum plane may turn (about the
datum's normal) from the least-squares plane's direction."""


def _min_zone_about(p: np.ndarray, m: np.ndarray, d: np.ndarray) -> float:
    """The narrowest zone of two parallel planes containing ``d`` that holds the points
    ``p`` (n, 3), its normal turned about ``d`` by up to :data:`_ZONE_TURN_DEG` from ``m``
    (a unit vector normal to the unit ``d``): ISO 1101's zone of a plane perpendicular to
    a datum plane, which fixes its normal's tilt out of the datum's plane only.

    The zone's width, as a function of the normal's angle in the plane normal to ``d``, is
    the points' projected width: its minimum over an interval lies at an interval end or
    at a normal to an edge of their projected convex hull (rotating calipers), all tried.
    """
    w = np.cross(d, m)
    q = np.column_stack([p @ m, p @ w])
    q = q - q.mean(axis=0)
    turn = np.radians(_ZONE_TURN_DEG)
    angles = [-turn, 0.0, turn]
    if len(q) >= 3 and np.linalg.matrix_rank(q - q[0], tol=1e-12) == 2:
        hull = q[ConvexHull(q).vertices]
        e = np.roll(hull, -1, axis=0) - hull
        a = np.arctan2(e[:, 0], -e[:, 1])  # the edges' normals
        a = (a + np.pi / 2) % np.pi - np.pi / 2  # a zone's normal is defined up to its sign
        angles += [float(x) for x in a if abs(x) <= turn]
    c = np.cos(angles)
    s = np.sin(angles)
    h = q[:, :1] * c + q[:, 1:] * s
    return float(np.min(h.max(axis=0) - h.min(axis=0)))


def _orientation(kind: str, f: Feature, datum: Feature) -> float:
    d = feature_direction(datum)
    d_is_plane = datum.kind in ("plane", "slot")
    if f.kind in ("plane", "slot"):
        n = f.shape.axis
        if kind == "parallelism":
            m = d if d_is_plane else _unit(n - d * float(n @ d))
        else:
            m = _unit(n - d * float(n @ d)) if d_is_plane else d
        if f.kind == "slot":  # both faces in one pair of zones about the middle plane
            h = (f.contact_points - f.shape.point) @ m
            return float(np.ptp(np.abs(h)))
        if kind == "perpendicularity" and d_is_plane:
            return _min_zone_about(f.contact_points, m, d)
        return _spread(f.contact_points, m)
    if f.kind not in _AXIAL:
        raise InputError(f.name, f"the {kind} of a {f.kind} is not defined")
    u = feature_direction(f)
    along = abs(float(u @ d))
    across = float(np.linalg.norm(np.cross(u, d)))
    if kind == "parallelism":
        return _length(f) * (along if d_is_plane else across)
    return _length(f) * (across if d_is_plane else along)


def measure(
    spec: CharacteristicSpec,
    features: Mapping[str, Feature],
    T_part_world: RigidTransform | None = None,
    primary: Feature | None = None,
) -> float:
    """The measured value of one characteristic (mm, or deg for an angle).

    Parameters
    ----------
    spec : CharacteristicSpec
    features : mapping of str to Feature
        Fitted in the world frame.
    T_part_world : RigidTransform, optional
        The part's alignment (identity when None).
    primary : Feature, optional
        The primary datum plane: an axis' location is where it crosses it.

    Raises
    ------
    InputError
        A feature of the wrong kind for the characteristic.
    """
    f = features[spec.features[0]]
    T = T_part_world or RigidTransform.identity("part", "world")
    kind = spec.type
    if kind == "size":
        if not np.isfinite(f.size_mm):
            raise InputError(f.name, f"a {f.kind} has no size (a circle, sphere, cylinder or slot)")
        return f.size_mm
    if kind in FORM:
        if f.kind != FORM[kind]:
            raise InputError(f.name, f"{kind} is the form of a {FORM[kind]}, not of a {f.kind}")
        return fit_shape(f.kind, f.contact_points, method="minimum-zone").form_mm
    if kind in ORIENTATION:
        return _orientation(kind, f, features[spec.datum])
    if kind == "angle":
        g = features[spec.features[1]]
        c = abs(float(feature_direction(f) @ feature_direction(g)))
        return float(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))))
    loc = T.apply(feature_location(f, primary))
    if kind == "position":
        d = loc - np.asarray(spec.nominal)
        if f.kind in ("circle", "cylinder", "cone", "line", "slot"):
            u = T.rotate(f.shape.axis)
            d = d - u * float(d @ u)
        return 2.0 * float(np.linalg.norm(d))
    g = features[spec.features[1]]
    loc_g = T.apply(feature_location(g, primary))
    if spec.along is not None:
        return abs(float(loc_g[_AXES[spec.along]] - loc[_AXES[spec.along]]))
    for a, offset in ((f, loc_g - loc), (g, loc - loc_g)):
        if a.kind in ("plane", "slot"):
            return abs(float(offset @ T.rotate(a.shape.axis)))
    return float(np.linalg.norm(loc_g - loc))
