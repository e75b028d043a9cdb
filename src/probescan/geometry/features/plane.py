"""The plane: least squares by SVD, local parameters (offset, tilt a, tilt b).

Local frame: origin at the plane's point, z along its normal. A point's residual is its
height ``(q - (0, 0, c)) . (a, b, 1) / |(a, b, 1)|``: at zero ``z``, with derivatives
``(-1, x, y)``.
"""

from __future__ import annotations

import numpy as np

from probescan.errors import IllConditionedError
from probescan.geometry.features.shape import Linearisation, Shape, basis, local, tilted

PARAMS = ("offset", "a", "b")
SIZE = 0
_COLLINEAR_RATIO = 1e-9


def start(p: np.ndarray) -> list[Shape]:
    """The total-least-squares plane (the exact orthogonal least squares solution)."""
    centroid = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - centroid, full_matrices=False)
    if s[1] <= _COLLINEAR_RATIO * s[0]:
        raise IllConditionedError(
            f"the {len(p)} points are collinear (spread across their line "
            f"{s[1] / np.sqrt(len(p)):.3g} mm, along it {s[0] / np.sqrt(len(p)):.3g} mm): "
            "no plane is defined"
        )
    return [Shape("plane", centroid, vt[2])]


def linearise(shape: Shape, p: np.ndarray) -> Linearisation:
    q, R = local(shape, p)
    n = len(p)
    J = np.column_stack([-np.ones(n), q[:, 0], q[:, 1]])
    grad = np.broadcast_to(R[:, 2], (n, 3)).copy()
    return Linearisation(q[:, 2].copy(), J, grad, np.arange(n))


def step(shape: Shape, delta: np.ndarray, p: np.ndarray) -> Shape:
    R = basis(shape.axis)
    point = shape.point + R[:, 2] * delta[0]
    normal = tilted(R, delta[1], delta[2])
    c = p.mean(axis=0)
    return Shape("plane", c - normal * float((c - point) @ normal), normal)


def scales(extent_mm: float) -> np.ndarray:
    """How far each local parameter moves a point, per unit (for trust regions)."""
    return np.array([1.0, extent_mm, extent_mm])


def global_jacobian(shape: Shape) -> dict[str, np.ndarray]:
    """Derivatives of the plane's point (along its normal) and normal: (3, 3) each."""
    R = basis(shape.axis)
    return {
        "point": np.column_stack([R[:, 2], np.zeros(3), np.zeros(3)]),
        "axis": np.column_stack([np.zeros(3), R[:, 0], R[:, 1]]),
    }
