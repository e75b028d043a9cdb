"""The sphere: an algebraic start, local parameters (cx, cy, cz, r).

Local frame: origin at the centre (the world's axes). A point's residual is
``|q - c| - r``, with derivatives ``(-q / |q|, -1)`` at zero.
"""

from __future__ import annotations

import numpy as np

from probescan.errors import IllConditionedError
from probescan.geometry.features.shape import Linearisation, Shape

PARAMS = ("cx", "cy", "cz", "r")
SIZE = 3
_Z = np.array([0.0, 0.0, 1.0])


def start(p: np.ndarray) -> list[Shape]:
    """The algebraic sphere (linear in the centre and ``r^2 - |c|^2``), about the centroid."""
    o = p.mean(axis=0)
    q = p - o
    A = np.column_stack([2 * q, np.ones(len(p))])
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        raise IllConditionedError(
            f"the {len(p)} points do not determine a sphere (coplanar or cocircular)"
        )
    x, *_ = np.linalg.lstsq(A, np.einsum("ij,ij->i", q, q), rcond=None)
    return [Shape("sphere", o + x[:3], _Z, float(np.sqrt(max(x[3] + x[:3] @ x[:3], 0.0))))]


def linearise(shape: Shape, p: np.ndarray) -> Linearisation:
    q = p - shape.point
    rho = np.maximum(np.linalg.norm(q, axis=1), 1e-300)
    u = q / rho[:, None]
    J = np.column_stack([-u, -np.ones(len(p))])
    return Linearisation(rho - shape.radius_mm, J, u, np.arange(len(p)))


def step(shape: Shape, delta: np.ndarray, p: np.ndarray) -> Shape:
    return Shape("sphere", shape.point + delta[:3], _Z, shape.radius_mm + float(delta[3]))


def scales(extent_mm: float) -> np.ndarray:
    """How far each local parameter moves a point, per unit (for trust regions)."""
    return np.ones(4)


def global_jacobian(shape: Shape) -> dict[str, np.ndarray]:
    """Derivatives of the centre (3, 4) and the radius (1, 4)."""
    return {"point": np.eye(3, 4), "radius": np.eye(1, 4, 3)}
