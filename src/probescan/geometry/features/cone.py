"""The cone: starts along the points' principal axes, local parameters (x0, y0, a, b, psi, s).

Local frame: origin at the axis' point, z along the axis towards the opening; the cone's
radius at height z is ``s + z tan(psi)``. A point's residual is its orthogonal distance
``(rho - s) cos(psi) - z sin(psi)`` (positive outside), with derivatives at zero
``(-c x / rho, -c y / rho, -c x z / rho - s_ x, -c y z / rho - s_ y,
-(rho - s) s_ - z c, -c)`` where ``c = cos(psi)``, ``s_ = sin(psi)`` (Forbes).
"""

from __future__ import annotations

import numpy as np

from probescan.geometry.features.cylinder import _circle_about, candidate_axes
from probescan.geometry.features.shape import (
    Linearisation,
    Shape,
    basis,
    foot_on_axis,
    local,
    tilted,
)

PARAMS = ("x0", "y0", "a", "b", "psi", "s")
SIZE = 5
_MIN_HALF_ANGLE = 1e-4


def _cone_about(p: np.ndarray, axis: np.ndarray) -> Shape | None:
    """The algebraic cone about a direction: ``x^2 + y^2 = (s + t z)^2`` about an unknown
    axis position (x0, y0) is linear in (x0, y0, s^2 - |x0|^2, 2 s t, t^2)."""
    R = basis(axis)
    c = p.mean(axis=0)
    q = (p - c) @ R
    x, y, z = q.T
    A = np.column_stack([2 * x, 2 * y, np.ones(len(p)), z, z * z])
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        return None
    k, *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    if k[4] <= 0:
        return None
    t = float(np.sqrt(k[4]))
    s = k[3] / (2 * t)
    axis = R[:, 2]
    point = foot_on_axis(c + R[:, :2] @ k[:2], axis, p)
    s_at = s + t * float((point - c) @ axis)  # the radius at the foot of the centroid
    if s_at < 0:  # the points lie on the other nappe: the cone opens along -axis
        axis, s_at = -axis, -s_at
    psi = float(np.clip(np.arctan(t), _MIN_HALF_ANGLE, np.pi / 2 - _MIN_HALF_ANGLE))
    return Shape("cone", point, axis, float(s_at), psi)


def start(p: np.ndarray, axis_hint: np.ndarray | None = None) -> list[Shape]:
    """One start per candidate axis (:func:`~probescan.geometry.features.cylinder.candidate_axes`):
    the algebraic cone about it (or the projections' circle and a straight line of the
    radius against the height, where that fails)."""
    starts = []
    for axis in candidate_axes(p, axis_hint):
        axis = axis / np.linalg.norm(axis)
        algebraic = _cone_about(p, axis)
        if algebraic is not None:
            starts.append(algebraic)
            continue
        circle = _circle_about(p, axis)
        if circle is None:
            continue
        point = foot_on_axis(circle[0], axis, p)
        q = (p - point) @ basis(axis)
        rho = np.hypot(q[:, 0], q[:, 1])
        slope, s = np.polyfit(q[:, 2], rho, 1)
        if slope < 0:
            axis, slope = -axis, -slope
        psi = float(np.clip(np.arctan(slope), _MIN_HALF_ANGLE, np.pi / 2 - _MIN_HALF_ANGLE))
        starts.append(Shape("cone", point, axis, float(s), psi))
    return starts


def linearise(shape: Shape, p: np.ndarray) -> Linearisation:
    q, R = local(shape, p)
    x, y, z = q.T
    rho = np.maximum(np.hypot(x, y), 1e-300)
    ux, uy = x / rho, y / rho
    c, s_ = np.cos(shape.half_angle), np.sin(shape.half_angle)
    s = shape.radius_mm
    r = (rho - s) * c - z * s_
    J = np.column_stack([
        -c * ux, -c * uy, -c * ux * z - s_ * x, -c * uy * z - s_ * y,
        -(rho - s) * s_ - z * c, np.full(len(p), -c),
    ])  # fmt: skip
    grad = np.outer(c * ux, R[:, 0]) + np.outer(c * uy, R[:, 1]) - s_ * R[:, 2]
    return Linearisation(r, J, grad, np.arange(len(p)))


def step(shape: Shape, delta: np.ndarray, p: np.ndarray) -> Shape:
    R = basis(shape.axis)
    point = shape.point + R[:, :2] @ delta[:2]
    axis = tilted(R, delta[2], delta[3])
    psi = float(np.clip(shape.half_angle + delta[4], _MIN_HALF_ANGLE, np.pi / 2 - _MIN_HALF_ANGLE))
    s = shape.radius_mm + float(delta[5])
    foot = foot_on_axis(point, axis, p)
    return Shape("cone", foot, axis, s + float((foot - point) @ axis) * np.tan(psi), psi)


def scales(extent_mm: float) -> np.ndarray:
    """How far each local parameter moves a point, per unit (for trust regions)."""
    return np.array([1.0, 1.0, extent_mm, extent_mm, extent_mm, 1.0])


def global_jacobian(shape: Shape) -> dict[str, np.ndarray]:
    """Derivatives of the axis' point, direction, half angle, radius at the point, apex."""
    R = basis(shape.axis)
    z = np.zeros((3, 2))
    t, s = np.tan(shape.half_angle), shape.radius_mm
    za = -s / t  # the apex's height in the local frame
    apex = np.column_stack([
        R[:, 0], R[:, 1], R[:, 0] * za, R[:, 1] * za,
        R[:, 2] * s / np.sin(shape.half_angle) ** 2, -R[:, 2] / t,
    ])  # fmt: skip
    return {
        "point": np.column_stack([R[:, :2], z, np.zeros((3, 2))]),
        "axis": np.column_stack([z, R[:, :2], np.zeros((3, 2))]),
        "half_angle": np.eye(1, 6, 4),
        "radius": np.eye(1, 6, 5),
        "apex": apex,
    }
