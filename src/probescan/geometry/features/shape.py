"""The record of a fitted shape and the local frame its solvers work in.

Every solver works about the current estimate: the points are moved into a frame whose
origin is the shape's point and whose z axis is its axis (normal), so that the shape's
small corrections are a handful of local parameters whose Jacobians are simple and exact
at zero (Forbes' parametrisation, as Shakarji's NIST paper uses it). Far from the frame's
origin the points are thus never squared in the world's coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from probescan.errors import EstimationError, InputError

KINDS = ("plane", "line", "circle", "sphere", "cylinder", "cone")
MIN_POINTS = {"plane": 3, "line": 2, "circle": 3, "sphere": 4, "cylinder": 5, "cone": 6}
"""The points that determine each kind exactly (one more is needed to see any form)."""


@dataclass(frozen=True, eq=False)
class Shape:
    """A geometric element's parameters.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    point : ndarray of shape (3,), float64, mm
        Plane: the foot of the points' centroid on it. Line, cylinder, cone: the foot of the
        centroid on the axis. Circle, sphere: the centre.
    axis : ndarray of shape (3,), float64
        Unit normal (plane, circle) or direction (line, cylinder, cone; for a cone, towards
        its opening); ``(0, 0, 1)`` for a sphere (unused).
    radius_mm : float, mm
        Circle, sphere, cylinder; for a cone its radius at ``point``; NaN otherwise.
    half_angle : float, rad
        Cone only (between 0 and pi/2); NaN otherwise.
    """

    kind: str
    point: np.ndarray
    axis: np.ndarray
    radius_mm: float = float("nan")
    half_angle: float = float("nan")

    @property
    def apex(self) -> np.ndarray:
        """The cone's apex (3,), mm; NaN for the other kinds."""
        if self.kind != "cone":
            return np.full(3, np.nan)
        return self.point - self.axis * (self.radius_mm / np.tan(self.half_angle))


def basis(axis: np.ndarray) -> np.ndarray:
    """A right-handed orthonormal basis (3, 3) whose third column is ``axis`` (unit)."""
    z = np.asarray(axis, dtype=np.float64)
    z = z / np.sqrt(z @ z)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = _cross(helper, z)
    x /= np.sqrt(x @ x)
    return np.column_stack([x, _cross(z, x), z])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product of two 3-vectors (numpy's general one is slow for one pair)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def local(shape: Shape, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points (N, 3) in the shape's local frame, and that frame's basis R (3, 3)."""
    R = basis(shape.axis)
    return (p - shape.point) @ R, R


def tilted(R: np.ndarray, a: float, b: float) -> np.ndarray:
    """The unit vector ``R @ (a, b, 1) / |(a, b, 1)|``: the local z axis tilted by (a, b)."""
    v = R @ np.array([a, b, 1.0])
    return v / np.linalg.norm(v)


def foot_on_axis(point: np.ndarray, axis: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The foot (3,) of the centroid of ``p`` on the line through ``point`` along ``axis``."""
    return point + axis * float((p.mean(axis=0) - point) @ axis)


def with_point(shape: Shape, point: np.ndarray) -> Shape:
    return replace(shape, point=np.asarray(point, dtype=np.float64))


def check_points(p: np.ndarray, kind: str, name: str = "points") -> np.ndarray:
    """Points (N, 3) float64, finite and at least enough for ``kind``; else a clear error."""
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(name, f"expected points of shape (N, 3), got {p.shape}")
    bad = ~np.isfinite(p).all(axis=1)
    if np.any(bad):
        raise InputError(name, f"{int(np.count_nonzero(bad))} non-finite points")
    need = MIN_POINTS[kind] + 1
    if p.shape[0] < need:
        raise EstimationError(
            f"a {kind} fit needs at least {need} points ({MIN_POINTS[kind]} determine it, one "
            f"more shows its form), got {p.shape[0]}"
        )
    return p


@dataclass(frozen=True, eq=False)
class Linearisation:
    """A shape's residuals about its current estimate and their first derivatives.

    Parameters
    ----------
    r : ndarray of shape (M,), float64, mm
        Residuals: one signed orthogonal distance per point (a line has two rows per point,
        the components of its distance vector).
    J : ndarray of shape (M, K), float64
        Derivatives of ``r`` with respect to the kind's K local parameters at zero.
    grad : ndarray of shape (M, 3), float64
        Derivatives of ``r`` with respect to the points' world coordinates (for a distance,
        the unit normal of the shape at the point's foot, pointing to the point).
    index : ndarray of shape (M,), int
        The point of each row.
    """

    r: np.ndarray
    J: np.ndarray
    grad: np.ndarray
    index: np.ndarray
