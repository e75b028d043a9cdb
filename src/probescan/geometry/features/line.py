"""The 3-D line: least squares by SVD, local parameters (x0, y0, a, b).

Local frame: origin at the line's point, z along it. A point's residual is its distance
vector from the line, two rows per point (its x and y components at zero), with
derivatives ``(-1, 0, -z, 0)`` and ``(0, -1, 0, -z)``. The minimax criteria use the
distance ``rho = |(x, y)|`` (no size parameter: the zone is a cylinder about the line).
"""

from __future__ import annotations

import numpy as np

from probescan.errors import IllConditionedError
from probescan.geometry.features.shape import Linearisation, Shape, basis, local, tilted

PARAMS = ("x0", "y0", "a", "b")
SIZE = None
_COINCIDENT = 1e-12


def start(p: np.ndarray) -> list[Shape]:
    """The total-least-squares line (the exact orthogonal least squares solution)."""
    centroid = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - centroid, full_matrices=False)
    if s[0] <= _COINCIDENT * max(1.0, float(np.abs(centroid).max())):
        raise IllConditionedError(f"the {len(p)} points coincide: no line is defined")
    return [Shape("line", centroid, vt[0])]


def linearise(shape: Shape, p: np.ndarray) -> Linearisation:
    q, R = local(shape, p)
    n = len(p)
    zero, one = np.zeros(n), np.ones(n)
    r = np.concatenate([q[:, 0], q[:, 1]])
    J = np.vstack([
        np.column_stack([-one, zero, -q[:, 2], zero]),
        np.column_stack([zero, -one, zero, -q[:, 2]]),
    ])  # fmt: skip
    grad = np.vstack([np.broadcast_to(R[:, 0], (n, 3)), np.broadcast_to(R[:, 1], (n, 3))])
    return Linearisation(r, J, grad.copy(), np.concatenate([np.arange(n), np.arange(n)]))


def distances(shape: Shape, p: np.ndarray) -> Linearisation:
    """The points' distances to the line (N,) and their derivatives (for minimax)."""
    q, R = local(shape, p)
    rho = np.maximum(np.hypot(q[:, 0], q[:, 1]), _COINCIDENT)
    ux, uy = q[:, 0] / rho, q[:, 1] / rho
    J = np.column_stack([-ux, -uy, -ux * q[:, 2], -uy * q[:, 2]])
    grad = np.outer(ux, R[:, 0]) + np.outer(uy, R[:, 1])
    return Linearisation(rho, J, grad, np.arange(len(p)))


def step(shape: Shape, delta: np.ndarray, p: np.ndarray) -> Shape:
    R = basis(shape.axis)
    point = shape.point + R[:, :2] @ delta[:2]
    axis = tilted(R, delta[2], delta[3])
    return Shape("line", point + axis * float((p.mean(axis=0) - point) @ axis), axis)


def scales(extent_mm: float) -> np.ndarray:
    """How far each local parameter moves a point, per unit (for trust regions)."""
    return np.array([1.0, 1.0, extent_mm, extent_mm])


def global_jacobian(shape: Shape) -> dict[str, np.ndarray]:
    """Derivatives of the line's point (across the line) and direction: (3, 4) each."""
    R = basis(shape.axis)
    z = np.zeros((3, 2))
    return {
        "point": np.column_stack([R[:, :2], z]),
        "axis": np.column_stack([z, R[:, :2]]),
    }
