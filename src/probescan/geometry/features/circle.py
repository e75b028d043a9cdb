"""The circle in its plane: local parameters (cx, cy, r).

A 3-D circle is the least-squares plane of its points and a circle in that plane through
the points' projections (the definition of ISO 10360-6 and of Shakarji's NIST paper): the
3-D distance to a circle is second order in the plane's tilt for coplanar points, so the
plane is fitted first. Local frame: origin at the centre, z along the plane's normal; a
point's residual is its in-plane radial distance ``rho - r``, with derivatives
``(-x / rho, -y / rho, -1)``.
"""

from __future__ import annotations

import numpy as np

from probescan.errors import IllConditionedError
from probescan.geometry.features.shape import Linearisation, Shape, basis, local

PARAMS = ("cx", "cy", "r")
SIZE = 2


def start(p: np.ndarray, normal: np.ndarray, origin: np.ndarray) -> list[Shape]:
    """The algebraic (Kasa) circle of the points projected on the plane through ``origin``."""
    R = basis(normal)
    q = (p - origin) @ R[:, :2]
    o = q.mean(axis=0)
    q = q - o
    A = np.column_stack([2 * q, np.ones(len(p))])
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        raise IllConditionedError(
            f"the {len(p)} points do not determine a circle (they lie on a line in its plane)"
        )
    x, *_ = np.linalg.lstsq(A, np.einsum("ij,ij->i", q, q), rcond=None)
    r = float(np.sqrt(max(x[2] + x[:2] @ x[:2], 0.0)))
    return [Shape("circle", origin + R[:, :2] @ (o + x[:2]), R[:, 2], r)]


def linearise(shape: Shape, p: np.ndarray) -> Linearisation:
    q, R = local(shape, p)
    rho = np.maximum(np.hypot(q[:, 0], q[:, 1]), 1e-300)
    ux, uy = q[:, 0] / rho, q[:, 1] / rho
    J = np.column_stack([-ux, -uy, -np.ones(len(p))])
    grad = np.outer(ux, R[:, 0]) + np.outer(uy, R[:, 1])
    return Linearisation(rho - shape.radius_mm, J, grad, np.arange(len(p)))


def step(shape: Shape, delta: np.ndarray, p: np.ndarray) -> Shape:
    R = basis(shape.axis)
    return Shape(
        "circle", shape.point + R[:, :2] @ delta[:2], shape.axis, shape.radius_mm + float(delta[2])
    )


def scales(extent_mm: float) -> np.ndarray:
    """How far each local parameter moves a point, per unit (for trust regions)."""
    return np.ones(3)


def global_jacobian(shape: Shape) -> dict[str, np.ndarray]:
    """Derivatives of the centre (3, 3) and the radius (1, 3) (in the fixed plane)."""
    R = basis(shape.axis)
    return {"point": np.column_stack([R[:, :2], np.zeros(3)]), "radius": np.eye(1, 3, 2)}
