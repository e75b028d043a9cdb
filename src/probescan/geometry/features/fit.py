"""Fitting geometric elements to points: least squares and the Chebyshev criteria.

:func:`fit_shape` fits one kind (:data:`~probescan.geometry.features.shape.KINDS`) by a
criterion of :data:`METHODS`: ``lsq`` (orthogonal distances, Gaussian: Levenberg-Marquardt
from an algebraic start, closed form for planes and lines), ``minimum-zone`` (the
narrowest zone between two coaxial or parallel surfaces: ISO 1101's form), and, for
circles, spheres and cylinders, ``min-circumscribed`` and ``max-inscribed`` (the mating
sizes of shafts and holes). The Chebyshev fits start from the least-squares fit.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np

from probescan.errors import EstimationError, InputError
from probescan.geometry.features import circle, cone, cylinder, line, plane, sphere
from probescan.geometry.features.shape import KINDS, Shape, basis, check_points
from probescan.geometry.features.solve import (
    least_squares,
    minimax,
    minimax_covariance,
    normal_inverse,
    propagate,
)

METHODS = ("lsq", "minimum-zone", "min-circumscribed", "max-inscribed")
_MODULES: dict[str, ModuleType] = {
    "plane": plane, "line": line, "circle": circle, "sphere": sphere,
    "cylinder": cylinder, "cone": cone,
}  # fmt: skip
ALLOWED_METHODS = {
    "plane": METHODS[:2], "line": METHODS[:2], "cone": METHODS[:2],
    "circle": METHODS, "sphere": METHODS, "cylinder": METHODS,
}  # fmt: skip


@dataclass(frozen=True, eq=False)
class ShapeFit:
    """A fitted element with its residuals and its parameters' covariance.

    Parameters
    ----------
    shape : Shape
    method : str
        One of :data:`METHODS`.
    residuals_mm : ndarray of shape (N,), float64, mm
        Signed orthogonal distance of each point (positive outside a circle, sphere,
        cylinder or cone, on the normal's side of a plane); a circle's in its plane; a
        line's the distance to it (never negative).
    normals : ndarray of shape (N, 3), float64
        For each point the unit normal of the surface at its foot, in the direction of a
        positive residual (NaN for a line).
    params : tuple of str
        The local parameters ``cov`` is about (the kind's ``PARAMS``; a circle's plane's
        then its own).
    cov : ndarray of shape (K, K)
        First-order covariance of the local parameters (mm^2, mm rad, rad^2).
    cov_source : str
        ``"point covariances"`` (propagated from them) or ``"residuals"`` (the residual
        variance as the points' isotropic noise).
    unit_cov : ndarray of shape (K, K)
        The least-squares covariance per unit isotropic point variance, ``(J^T J)^-1``:
        how well the points' layout determines each parameter (a Chebyshev fit carries
        its least-squares start's).
    jacobians : dict of str to ndarray of shape (D, K)
        Derivatives of the global quantities (``point``, ``axis``, ``radius``,
        ``half_angle``, ``apex``) with respect to the local parameters.
    iterations : int
    """

    shape: Shape
    method: str
    residuals_mm: np.ndarray
    normals: np.ndarray
    params: tuple[str, ...]
    cov: np.ndarray
    cov_source: str
    unit_cov: np.ndarray
    jacobians: dict[str, np.ndarray]
    iterations: int

    @property
    def n_points(self) -> int:
        return int(self.residuals_mm.size)

    @property
    def rms_mm(self) -> float:
        """Root mean square of the residuals, mm."""
        return float(np.sqrt(np.mean(self.residuals_mm**2)))

    @property
    def form_mm(self) -> float:
        """Peak to valley of the residuals, mm (a line's: twice the largest distance)."""
        r = self.residuals_mm
        return float(2 * r.max()) if self.shape.kind == "line" else float(r.max() - r.min())

    @property
    def worst_point(self) -> int:
        """Index of the point with the largest residual magnitude."""
        return int(np.argmax(np.abs(self.residuals_mm)))

    def cov_of(self, name: str, cov: np.ndarray | None = None) -> np.ndarray:
        """Covariance (D, D) of a global quantity (``point``, ``axis``, ``radius``...)."""
        J = self.jacobians[name]
        return J @ (self.cov if cov is None else cov) @ J.T

    def std_of(self, name: str) -> np.ndarray:
        """Standard deviations (D,) of a global quantity's components."""
        return np.sqrt(np.maximum(np.diag(self.cov_of(name)), 0.0))


def _check_cov(cov_points: np.ndarray | None, n: int) -> np.ndarray | None:
    if cov_points is None:
        return None
    c = np.asarray(cov_points, dtype=np.float64)
    if c.shape != (n, 3, 3) or not np.all(np.isfinite(c)):
        raise InputError("cov_points", f"expected finite covariances of shape ({n}, 3, 3)")
    return c


_SCOUT_ITERATIONS = 8
"""Each start of a kind with several runs this many iterations; the best is finished."""


def _best_lsq(kind: ModuleType, starts: list[Shape], p: np.ndarray, linearise=None):
    if len(starts) == 1:
        return least_squares(kind, starts[0], p, linearise)
    if not starts:
        raise EstimationError("the points give no start for the fit (are they collinear?)")
    scouts = [
        least_squares(kind, s, p, linearise, max_iterations=_SCOUT_ITERATIONS, must_converge=False)
        for s in starts
    ]
    best = min(scouts, key=lambda fit: float(fit[1].r @ fit[1].r))
    shape, lin, it = least_squares(kind, best[0], p, linearise)
    return shape, lin, it + best[2]


def fit_shape(
    kind: str,
    p: np.ndarray,
    *,
    method: str = "lsq",
    cov_points: np.ndarray | None = None,
    axis_hint: np.ndarray | None = None,
) -> ShapeFit:
    """Fit one geometric element to points.

    Parameters
    ----------
    kind : str
        ``plane``, ``line``, ``circle`` (3-D: in the points' least-squares plane),
        ``sphere``, ``cylinder`` or ``cone``.
    p : ndarray of shape (N, 3), float64, mm
        At least one point more than determine the kind (4 for a plane, 3 for a line, 4 for
        a circle, 5 for a sphere, 6 for a cylinder, 7 for a cone).
    method : str
        One of :data:`ALLOWED_METHODS` for the kind.
    cov_points : ndarray of shape (N, 3, 3), mm^2, optional
        Each point's covariance (a probe's tip covariances): the parameters' covariance is
        propagated from them; without them it comes from the residual variance.
    axis_hint : ndarray of shape (3,), optional
        A cylinder's or cone's approximate axis (otherwise each principal axis of the points
        is tried and the best least-squares fit kept).

    Returns
    -------
    ShapeFit

    Raises
    ------
    InputError
        An unknown kind or method, points of the wrong shape or not finite.
    EstimationError
        Too few points, or no convergence.
    IllConditionedError
        Points that do not determine the element (collinear points for a plane, coplanar
        ones for a sphere...).

    Examples
    --------
    A circle of 20 mm radius probed at 8 points in the plane z = 2 mm, by least squares
    and as the smallest circle that contains the points:

    >>> import numpy as np
    >>> from probescan.geometry import fit_shape
    >>> t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    >>> p = np.c_[20 * np.cos(t), 20 * np.sin(t), np.full(8, 2.0)]
    >>> p[0, 0] += 0.05  # one point 0.05 mm outside
    >>> lsq = fit_shape("circle", p)
    >>> lsq.shape.kind, lsq.shape.point.round(2) + 0.0, round(lsq.shape.radius_mm, 2)
    ('circle', array([0.01, 0.  , 2.  ]), 20.01)
    >>> outer = fit_shape("circle", p, method="min-circumscribed")
    >>> bool(np.all(outer.residuals_mm <= 1e-9)), bool(outer.shape.radius_mm > lsq.shape.radius_mm)
    (True, True)
    """
    if kind not in KINDS:
        raise InputError("kind", f"unknown feature kind {kind!r} (one of {', '.join(KINDS)})")
    if method not in ALLOWED_METHODS[kind]:
        raise InputError(
            "method", f"a {kind} is fitted by {', '.join(ALLOWED_METHODS[kind])}, not {method!r}"
        )
    p = check_points(p, kind)
    cov_points = _check_cov(cov_points, len(p))
    if kind == "circle":
        return _fit_circle(p, method, cov_points)
    mod = _MODULES[kind]
    starts = mod.start(p, axis_hint) if kind in ("cylinder", "cone") else mod.start(p)
    shape, lin, iterations = _best_lsq(mod, starts, p)
    G = normal_inverse(lin, mod, p)
    cov = propagate(lin, G, cov_points, len(mod.PARAMS))
    if method != "lsq":
        scalar = line.distances if kind == "line" else None
        # A line's zone is the cylinder about it: the smallest that holds the points.
        criterion = "min-circumscribed" if kind == "line" else method
        sigma = float(np.sqrt(np.mean(lin.r**2)))
        shape, lin, it = minimax(mod, shape, p, criterion, scalar)
        iterations += it
        cov = minimax_covariance(lin, criterion, cov_points, sigma)
    if kind == "line":
        residuals = line.distances(shape, p).r
        normals = np.full((len(p), 3), np.nan)
    else:
        residuals, normals = lin.r, lin.grad
    return ShapeFit(
        shape=shape, method=method, residuals_mm=_frozen(residuals), normals=_frozen(normals),
        params=mod.PARAMS, cov=_frozen(cov),
        cov_source="point covariances" if cov_points is not None else "residuals",
        unit_cov=_frozen(G), jacobians=mod.global_jacobian(shape), iterations=iterations,
    )  # fmt: skip


def _fit_circle(p: np.ndarray, method: str, cov_points: np.ndarray | None) -> ShapeFit:
    """The plane first, then the circle of the points' projections (module doc)."""
    pl = plane.start(p)[0]
    pl_lin = plane.linearise(pl, p)
    G_plane = normal_inverse(pl_lin, plane, p)
    cov_plane = propagate(pl_lin, G_plane, cov_points, 3)
    q = p - np.outer((p - pl.point) @ pl.axis, pl.axis)  # projected on the plane
    shape, lin, iterations = _best_lsq(circle, circle.start(q, pl.axis, pl.point), q)
    G = normal_inverse(lin, circle, q)
    cov = propagate(lin, G, cov_points, 3)
    if method != "lsq":
        sigma = float(np.sqrt(np.mean(lin.r**2)))
        shape, lin, it = minimax(circle, shape, q, method)
        iterations += it
        cov = minimax_covariance(lin, method, cov_points, sigma)
    R = basis(pl.axis)
    rel = (shape.point - pl.point) @ R[:, :2]
    jac = circle.global_jacobian(shape)
    J_point = np.zeros((3, 6))
    J_point[:, 0] = R[:, 2]
    J_point[:, 1:3] = np.outer(R[:, 2], rel)
    J_point[:, 3:] = jac["point"]
    J_axis = np.zeros((3, 6))
    J_axis[:, 1:3] = R[:, :2]
    block = np.zeros((6, 6))
    block[:3, :3], block[3:, 3:] = cov_plane, cov
    unit = np.zeros((6, 6))
    unit[:3, :3], unit[3:, 3:] = G_plane, G
    return ShapeFit(
        shape=shape, method=method, residuals_mm=_frozen(lin.r.copy()),
        normals=_frozen(lin.grad.copy()), params=plane.PARAMS + circle.PARAMS,
        cov=_frozen(block), cov_source="point covariances" if cov_points is not None
        else "residuals", unit_cov=_frozen(unit),
        jacobians={"point": J_point, "axis": J_axis, "radius": np.eye(1, 6, 5)},
        iterations=iterations,
    )  # fmt: skip


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def fit_circle_2d(q: np.ndarray, *, method: str = "lsq") -> ShapeFit:
    """A circle through 2-D points (N, 2) mm: :func:`fit_shape` of them on z = 0."""
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 2:
        raise InputError("points", f"expected 2-D points of shape (N, 2), got {q.shape}")
    return fit_shape("circle", np.column_stack([q, np.zeros(len(q))]), method=method)
