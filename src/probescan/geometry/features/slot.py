"""A slot with round ends: two arcs of one radius in one plane, by least squares.

The plane is the least-squares plane of both ends' points; in it, the two circles
(centres c1, c2, common radius r) minimise the squared radial residuals
``|q - c_k| - r`` of each end's projected points, by Gauss-Newton from each end's
algebraic circle. The slot's width is ``2 r``, its length ``|c2 - c1| + 2 r``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probescan.errors import EstimationError, IllConditionedError
from probescan.geometry.features import circle, plane
from probescan.geometry.features.shape import Linearisation, basis

PARAMS = ("c1x", "c1y", "c2x", "c2y", "r")
_MAX_ITERATIONS = 100


@dataclass(frozen=True, eq=False)
class TwoArcs:
    """Two coplanar arcs of one radius.

    Parameters
    ----------
    centres : ndarray of shape (2, 3), mm
    radius_mm : float
    normal : ndarray of shape (3,)
        The plane's unit normal.
    lin : Linearisation
        The residuals (both ends' points, a's first), their derivatives with respect to
        ``PARAMS`` (in-plane coordinates of the plane's basis) and to the points.
    unit_cov : ndarray of shape (5, 5)
        ``(J^T J)^-1``.
    basis : ndarray of shape (3, 3)
        The plane's basis (its third column the normal): in-plane x, y of the parameters.
    """

    centres: np.ndarray
    radius_mm: float
    normal: np.ndarray
    lin: Linearisation
    unit_cov: np.ndarray
    basis: np.ndarray


def _linearise(x: np.ndarray, qa: np.ndarray, qb: np.ndarray, R: np.ndarray) -> Linearisation:
    rows_r, rows_J, rows_g = [], [], []
    for k, q in enumerate((qa, qb)):
        d = q - x[2 * k : 2 * k + 2]
        rho = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-300)
        u = d / rho[:, None]
        J = np.zeros((len(q), 5))
        J[:, 2 * k : 2 * k + 2] = -u
        J[:, 4] = -1.0
        rows_r.append(rho - x[4])
        rows_J.append(J)
        rows_g.append(u @ R[:, :2].T)
    n = len(qa) + len(qb)
    return Linearisation(np.concatenate(rows_r), np.vstack(rows_J), np.vstack(rows_g), np.arange(n))


def fit_two_arcs(p_a: np.ndarray, p_b: np.ndarray) -> TwoArcs:
    """The two ends' arcs (module doc).

    Parameters
    ----------
    p_a, p_b : ndarray of shape (Na, 3) and (Nb, 3), mm
        Points on each end, at least 3 each.

    Raises
    ------
    IllConditionedError
        Collinear points, or ends whose arcs do not determine the circles.
    EstimationError
        No convergence.
    """
    p = np.vstack([p_a, p_b])
    pl = plane.start(p)[0]
    R = basis(pl.axis)
    qa, qb = ((x - pl.point) @ R[:, :2] for x in (p_a, p_b))
    x = np.empty(5)
    radii = []
    for k, pts in enumerate((p_a, p_b)):
        c = circle.start(pts - np.outer((pts - pl.point) @ pl.axis, pl.axis), pl.axis, pl.point)
        x[2 * k : 2 * k + 2] = (c[0].point - pl.point) @ R[:, :2]
        radii.append(c[0].radius_mm)
    x[4] = float(np.mean(radii))
    for _ in range(_MAX_ITERATIONS):
        lin = _linearise(x, qa, qb, R)
        step, *_ = np.linalg.lstsq(lin.J, -lin.r, rcond=None)
        x = x + step
        if np.max(np.abs(step)) < 1e-13 * max(1.0, x[4]):
            break
    else:
        raise EstimationError(f"the slot's two arcs did not converge in {_MAX_ITERATIONS} steps")
    lin = _linearise(x, qa, qb, R)
    A = lin.J.T @ lin.J
    if np.linalg.cond(A) > 1e12:
        raise IllConditionedError("the slot's end points do not determine its two arcs")
    centres = pl.point + np.stack([x[:2], x[2:4]]) @ R[:, :2].T
    return TwoArcs(centres, float(x[4]), R[:, 2], lin, np.linalg.inv(A), R)
