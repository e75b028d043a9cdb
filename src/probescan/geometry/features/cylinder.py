"""The cylinder: starts along the points' principal axes, local parameters (x0, y0, a, b, r).

Local frame: origin at the axis' point, z along the axis. A point's residual is
``rho - r`` with ``rho = |(x, y)|`` its distance to the axis; at zero its derivatives are
``(-x / rho, -y / rho, -x z / rho, -y z / rho, -1)`` (Forbes; Shakarji's NIST paper).
"""

from __future__ import annotations

import numpy as np

from probescan.geometry.features.shape import (
    Linearisation,
    Shape,
    basis,
    foot_on_axis,
    local,
    tilted,
)

PARAMS = ("x0", "y0", "a", "b", "r")
SIZE = 4


def _circle_about(p: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Kasa circle of the points projected along ``axis``: its centre (3,) and radius."""
    R = basis(axis)
    c = p.mean(axis=0)
    q = (p - c) @ R[:, :2]
    A = np.column_stack([2 * q, np.ones(len(p))])
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        return None
    x, *_ = np.linalg.lstsq(A, np.einsum("ij,ij->i", q, q), rcond=None)
    return c + R[:, :2] @ x[:2], float(np.sqrt(max(x[2] + x[:2] @ x[:2], 0.0)))


def candidate_axes(p: np.ndarray, axis_hint: np.ndarray | None = None) -> list[np.ndarray]:
    """Axes to start from: the hint; else the points' principal axes and the principal axes
    of their algebraic quadric (a cylinder's or cone's axis is one of the quadric's, also on
    a partial surface, where the points' own principal axes can all miss it)."""
    if axis_hint is not None:
        return [np.asarray(axis_hint, dtype=np.float64)]
    c = p.mean(axis=0)
    q = (p - c) / max(float(np.abs(p - c).max()), 1e-300)
    _, _, vt = np.linalg.svd(q, full_matrices=False)
    axes = list(vt)
    if len(p) >= 10:
        x, y, z = q.T
        M = np.column_stack([x * x, y * y, z * z, x * y, x * z, y * z, x, y, z, np.ones(len(p))])
        a = np.linalg.svd(M, full_matrices=False)[2][-1]
        A = np.array([[a[0], a[3] / 2, a[4] / 2], [a[3] / 2, a[1], a[5] / 2],
                      [a[4] / 2, a[5] / 2, a[2]]])  # fmt: skip
        axes += list(np.linalg.eigh(A)[1].T)
    return axes


def start(p: np.ndarray, axis_hint: np.ndarray | None = None) -> list[Shape]:
    """One start per candidate axis (:func:`candidate_axes`): the circle of the projections."""
    axes = candidate_axes(p, axis_hint)
    starts = []
    for axis in axes:
        circle = _circle_about(p, axis)
        if circle is not None:
            axis = axis / np.linalg.norm(axis)
            starts.append(Shape("cylinder", foot_on_axis(circle[0], axis, p), axis, circle[1]))
    return starts


def linearise(shape: Shape, p: np.ndarray) -> Linearisation:
    q, R = local(shape, p)
    rho = np.maximum(np.hypot(q[:, 0], q[:, 1]), 1e-300)
    ux, uy = q[:, 0] / rho, q[:, 1] / rho
    J = np.column_stack([-ux, -uy, -ux * q[:, 2], -uy * q[:, 2], -np.ones(len(p))])
    grad = np.outer(ux, R[:, 0]) + np.outer(uy, R[:, 1])
    return Linearisation(rho - shape.radius_mm, J, grad, np.arange(len(p)))


def step(shape: Shape, delta: np.ndarray, p: np.ndarray) -> Shape:
    R = basis(shape.axis)
    point = shape.point + R[:, :2] @ delta[:2]
    axis = tilted(R, delta[2], delta[3])
    return Shape("cylinder", foot_on_axis(point, axis, p), axis, shape.radius_mm + float(delta[4]))


def scales(extent_mm: float) -> np.ndarray:
    """How far each local parameter moves a point, per unit (for trust regions)."""
    return np.array([1.0, 1.0, extent_mm, extent_mm, 1.0])


def global_jacobian(shape: Shape) -> dict[str, np.ndarray]:
    """Derivatives of the axis' point (across it), direction and radius."""
    R = basis(shape.axis)
    z = np.zeros((3, 2))
    return {
        "point": np.column_stack([R[:, :2], z, np.zeros(3)]),
        "axis": np.column_stack([z, R[:, :2], np.zeros(3)]),
        "radius": np.eye(1, 5, 4),
    }
