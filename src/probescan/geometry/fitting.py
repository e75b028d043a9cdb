"""Fitting of primitives to 3-D points: planes (plain and robust), spheres, plane intersections.

Every estimate comes with its residuals and a first-order covariance computed from the
residual variance of the fit (the noise is taken as isotropic, independent and equal for
all points). Degenerate data raise :class:`~probescan.errors.IllConditionedError`; too few
points raise :class:`~probescan.errors.EstimationError` naming the count.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from probescan.errors import EstimationError, IllConditionedError, InputError

# A plane's points must be spread in two directions, and thinner than wide.
_COLLINEAR_RATIO = 1e-9
_NOT_PLANAR_RATIO = 0.5
# 1.4826 * MAD is the standard deviation of a normal distribution.
_MAD_TO_SIGMA = 1.4826
_ROBUST_K = 3.0
_SPHERE_MAX_ITERATIONS = 50


@dataclass(frozen=True, eq=False)
class Plane:
    """A plane ``n . p = d`` fitted to points, with its quality.

    Parameters
    ----------
    normal : ndarray of shape (3,), float64
        Unit normal, oriented so that ``offset_mm >= 0`` (the frame's origin lies on the
        negative side).
    offset_mm : float, mm
        Signed distance of the plane from the frame's origin along ``normal``.
    centroid : ndarray of shape (3,), float64, mm
        Mean of the points the plane was fitted to (the inliers); it lies on the plane.
    residuals_mm : ndarray of shape (N,), float64, mm
        Signed distance of every input point (inlier or not) to the plane.
    inliers : ndarray of shape (N,), bool
        The points the plane was fitted to (all of them for :func:`fit_plane`).
    rms_mm : float, mm
        Root mean square of the inliers' residuals.
    cov : ndarray of shape (4, 4), float64
        First-order covariance of ``(normal[0], normal[1], normal[2], offset_mm)`` (mm^2 in
        the last row and column, mm in the cross terms). Rank 3: the normal only moves
        perpendicular to itself.
    """

    normal: np.ndarray
    offset_mm: float
    centroid: np.ndarray
    residuals_mm: np.ndarray
    inliers: np.ndarray
    rms_mm: float
    cov: np.ndarray

    @property
    def n_points(self) -> int:
        """Number of input points."""
        return int(self.inliers.size)

    @property
    def n_inliers(self) -> int:
        """Number of points the plane was fitted to."""
        return int(np.count_nonzero(self.inliers))

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """Signed distance (N,) or scalar, mm, of points (N, 3) or (3,) to the plane."""
        return np.asarray(p, dtype=np.float64) @ self.normal - self.offset_mm


@dataclass(frozen=True, eq=False)
class Sphere:
    """A sphere fitted to points, with its quality.

    Parameters
    ----------
    centre : ndarray of shape (3,), float64, mm
    radius_mm : float, mm
    residuals_mm : ndarray of shape (N,), float64, mm
        Signed radial distance of each point to the sphere (positive outside).
    rms_mm : float, mm
        Root mean square of the residuals.
    cov : ndarray of shape (4, 4), float64, mm^2
        First-order covariance of ``(centre[0], centre[1], centre[2], radius_mm)``.
    """

    centre: np.ndarray
    radius_mm: float
    residuals_mm: np.ndarray
    rms_mm: float
    cov: np.ndarray

    @property
    def n_points(self) -> int:
        """Number of input points."""
        return int(self.residuals_mm.size)


@dataclass(frozen=True, eq=False)
class PointEstimate:
    """A 3-D point estimated from other data, with its uncertainty.

    Parameters
    ----------
    p : ndarray of shape (3,), float64, mm
    cov : ndarray of shape (3, 3), float64, mm^2
        First-order covariance of ``p``.
    residuals_mm : ndarray of shape (M,), float64, mm
        Residuals of the data the point was estimated from (their meaning is the
        estimator's: for :func:`intersect_planes`, signed distances to each plane).
    """

    p: np.ndarray
    cov: np.ndarray
    residuals_mm: np.ndarray


def _as_points(p: np.ndarray, name: str, min_count: int, what: str) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(name, f"expected points of shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(name, f"{np.count_nonzero(~np.isfinite(p).all(axis=1))} non-finite points")
    if p.shape[0] < min_count:
        raise EstimationError(f"{what} needs at least {min_count} points, got {p.shape[0]}")
    return p


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _plane_lsq(p: np.ndarray) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """Total least squares plane of (M, 3) points: normal, offset, centroid, cov (4, 4)."""
    m = p.shape[0]
    centroid = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - centroid, full_matrices=False)
    if s[1] <= _COLLINEAR_RATIO * s[0]:
        raise IllConditionedError(
            f"the {m} points are collinear (spread across their line {s[1] / np.sqrt(m):.3g} mm, "
            f"along it {s[0] / np.sqrt(m):.3g} mm): no plane is defined"
        )
    if s[2] >= _NOT_PLANAR_RATIO * s[1]:
        raise IllConditionedError(
            f"the {m} points do not lie on a plane: their thickness ({s[2] / np.sqrt(m):.3g} mm "
            f"rms) is {s[2] / s[1]:.2f} of their narrower width"
        )
    normal, u1, u2 = vt[2], vt[0], vt[1]
    offset = float(normal @ centroid)
    if offset < 0:
        normal, offset = -normal, -offset
    r = (p - centroid) @ normal
    sigma2 = float(r @ r) / (m - 3)
    # First-order perturbation of the smallest eigenvector of the scatter matrix: the normal
    # tilts along u_i with variance sigma^2 lambda_i / (lambda_i - lambda_3)^2; the centroid
    # moves along the normal with variance sigma^2 / m; the three are uncorrelated.
    lam = s**2
    var_tilt = sigma2 * lam[:2] / (lam[:2] - lam[2]) ** 2
    J = np.zeros((4, 3))
    J[:3, 0], J[:3, 1] = u1, u2
    J[3] = [u1 @ centroid, u2 @ centroid, 1.0]
    cov = (J * np.array([var_tilt[0], var_tilt[1], sigma2 / m])) @ J.T
    return normal, offset, centroid, cov


def _make_plane(p: np.ndarray, inliers: np.ndarray) -> Plane:
    normal, offset, centroid, cov = _plane_lsq(p[inliers])
    residuals = p @ normal - offset
    rms = float(np.sqrt(np.mean(residuals[inliers] ** 2)))
    return Plane(
        normal=_frozen(normal),
        offset_mm=offset,
        centroid=_frozen(centroid),
        residuals_mm=_frozen(residuals),
        inliers=_frozen(inliers.copy()),
        rms_mm=rms,
        cov=_frozen(cov),
    )


def fit_plane(p: np.ndarray) -> Plane:
    """The least-squares plane through points (orthogonal distances, by SVD).

    Parameters
    ----------
    p : ndarray of shape (N, 3), float64, mm
        At least 4 points (3 define a plane, one more estimates the noise).

    Returns
    -------
    Plane
        With every point an inlier; ``cov`` from the residual variance
        ``sum(r^2) / (N - 3)``.

    Raises
    ------
    EstimationError
        Fewer than 4 points.
    IllConditionedError
        Collinear points, or a cloud as thick as it is wide.

    Examples
    --------
    >>> import numpy as np
    >>> from probescan.geometry import fit_plane
    >>> rng = np.random.default_rng(0)
    >>> p = np.c_[rng.uniform(-50, 50, (200, 2)), 5 + 0.01 * rng.standard_normal(200)]
    >>> plane = fit_plane(p)
    >>> np.abs(plane.normal).round(3), bool(0.008 < plane.rms_mm < 0.012)
    (array([0., 0., 1.]), True)
    """
    p = _as_points(p, "p", 4, "a plane fit")
    return _make_plane(p, np.ones(p.shape[0], dtype=bool))


def _plane_hypotheses(
    p: np.ndarray, rng: np.random.Generator, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Normals (T, 3) and offsets (T,) of planes through random point triples."""
    idx = rng.integers(0, p.shape[0], size=(n, 3))  # repeated indices fail the test below
    a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
    nrm = np.cross(b - a, c - a)
    length = np.linalg.norm(nrm, axis=1)
    ok = length > _COLLINEAR_RATIO * np.linalg.norm(b - a, axis=1) * np.linalg.norm(c - a, axis=1)
    nrm = nrm[ok] / length[ok, None]
    return nrm, np.einsum("ij,ij->i", nrm, a[ok])


def fit_plane_robust(
    p: np.ndarray,
    *,
    threshold_mm: float | None = None,
    rng: np.random.Generator | int = 0,
    max_trials: int = 200,
    max_score_points: int = 2000,
    max_iterations: int = 20,
) -> Plane:
    """A plane fitted to points among outliers.

    Random point triples give candidate planes, scored on a random subset of at most
    ``max_score_points`` points: by the MSAC cost ``sum(min(r^2, t^2))`` when
    ``threshold_mm`` is given, by the median squared residual (LMedS) otherwise. The best
    candidate's inliers (``|r| <= t``) are then refitted by least squares until the inlier
    set stops changing (at most ``max_iterations`` refits). Without a threshold,
    ``t = 3 sigma`` where sigma is re-estimated at each step as ``1.4826 * median(|r|)`` of
    the current inliers (the first time of all points: a robust scale that tolerates up to
    half of them being outliers).

    Parameters
    ----------
    p : ndarray of shape (N, 3), float64, mm
        At least 4 points.
    threshold_mm : float, optional, mm
        Largest distance of an inlier to the plane; estimated from the data when omitted.
    rng : numpy.random.Generator or int
        Source (or seed) of the random triples; the result is reproducible for a seed.
    max_trials : int
        Number of candidate triples.
    max_score_points : int
        Candidates are scored on at most this many points.
    max_iterations : int
        Most refits of the inlier set.

    Returns
    -------
    Plane
        ``inliers`` marks the points within the threshold of the final plane, which is the
        least-squares plane of exactly those points; ``residuals_mm`` covers all points;
        ``rms_mm`` and ``cov`` are those of the inliers' fit.

    Raises
    ------
    EstimationError
        Fewer than 4 points, fewer than 4 inliers, or no non-degenerate triple.
    IllConditionedError
        When the inliers are collinear or not planar.
    """
    p = _as_points(p, "p", 4, "a plane fit")
    if threshold_mm is not None and not threshold_mm > 0:
        raise InputError("threshold_mm", f"must be positive, got {threshold_mm}")
    rng = np.random.default_rng(rng)
    n = p.shape[0]
    score_idx = rng.choice(n, size=min(n, max_score_points), replace=False)
    normals, offsets = _plane_hypotheses(p, rng, max_trials)
    if normals.shape[0] == 0:
        raise EstimationError(f"all {max_trials} random triples of the {n} points are collinear")
    r2 = (p[score_idx] @ normals.T - offsets) ** 2
    if threshold_mm is None:
        cost = np.median(r2, axis=0)
    else:
        cost = np.minimum(r2, threshold_mm**2).sum(axis=0)
    best = int(np.argmin(cost))
    r = np.abs(p @ normals[best] - offsets[best])
    inliers = np.ones(n, dtype=bool)
    plane = None
    for _ in range(max_iterations):
        t = threshold_mm
        if t is None:
            t = _ROBUST_K * _MAD_TO_SIGMA * float(np.median(r[inliers]))
        new = r <= t
        if np.count_nonzero(new) < 4:
            raise EstimationError(
                f"only {np.count_nonzero(new)} of {n} points lie within {t:.3g} mm of the "
                "best plane; a plane fit needs at least 4"
            )
        if plane is not None and np.array_equal(new, inliers):
            break
        inliers = new
        plane = _make_plane(p, inliers)
        r = np.abs(plane.residuals_mm)
    return plane


def fit_sphere(p: np.ndarray) -> Sphere:
    """The sphere through points, minimising radial (geometric) distances.

    An algebraic fit (linear in centre and ``r^2 - |c|^2``) starts Gauss-Newton iterations
    on the radial residuals ``|p - c| - r``.

    Parameters
    ----------
    p : ndarray of shape (N, 3), float64, mm
        At least 5 points (4 define a sphere, one more estimates the noise).

    Returns
    -------
    Sphere
        ``cov = sigma^2 (J^T J)^-1`` with ``sigma^2 = sum(r^2) / (N - 4)``.

    Raises
    ------
    EstimationError
        Fewer than 5 points, or no convergence.
    IllConditionedError
        Points that do not determine a sphere (coplanar, for example).

    Examples
    --------
    >>> import numpy as np
    >>> from probescan.geometry import fit_sphere
    >>> d = np.random.default_rng(0).standard_normal((50, 3))
    >>> d /= np.linalg.norm(d, axis=1, keepdims=True)
    >>> sphere = fit_sphere(np.array([1.0, 2.0, 3.0]) + 12.5 * d)
    >>> sphere.centre.round(9), round(sphere.radius_mm, 9)
    (array([1., 2., 3.]), 12.5)
    """
    p = _as_points(p, "p", 5, "a sphere fit")
    n = p.shape[0]
    origin = p.mean(axis=0)
    q = p - origin  # conditioning: fit about the centroid
    A = np.hstack([2 * q, np.ones((n, 1))])
    sv = np.linalg.svd(A, compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        raise IllConditionedError(
            f"the {n} points do not determine a sphere (coplanar or cocircular); "
            f"singular value ratio {sv[-1] / sv[0]:.2g}"
        )
    x, *_ = np.linalg.lstsq(A, np.einsum("ij,ij->i", q, q), rcond=None)
    c, rad = x[:3], float(np.sqrt(max(x[3] + x[:3] @ x[:3], 0.0)))
    for _ in range(_SPHERE_MAX_ITERATIONS):
        d = q - c
        dist = np.linalg.norm(d, axis=1)
        res = dist - rad
        J = np.hstack([-d / dist[:, None], -np.ones((n, 1))])
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        c, rad = c + step[:3], rad + float(step[3])
        if np.linalg.norm(step) <= 1e-12 * max(rad, 1.0):
            break
    else:
        raise EstimationError(f"the sphere fit did not converge in {_SPHERE_MAX_ITERATIONS} steps")
    d = q - c
    dist = np.linalg.norm(d, axis=1)
    res = dist - rad
    J = np.hstack([-d / dist[:, None], -np.ones((n, 1))])
    JtJ = J.T @ J
    if np.linalg.cond(JtJ) > 1e12:
        raise IllConditionedError(
            f"the {n} points do not determine the sphere (condition number "
            f"{np.linalg.cond(JtJ):.2g}); do they cover too small a cap?"
        )
    cov = float(res @ res) / (n - 4) * np.linalg.inv(JtJ)
    return Sphere(
        centre=_frozen(c + origin),
        radius_mm=rad,
        residuals_mm=_frozen(res),
        rms_mm=float(np.sqrt(np.mean(res**2))),
        cov=_frozen(cov),
    )


def _normal_spread_deg(normals: np.ndarray) -> tuple[float, float]:
    """Smallest angle between two normals' lines, and how far the normals leave a plane.

    The second figure is the largest angle by which a normal leaves the plane that all
    normals lie nearest (in least squares): 0 when they are coplanar, when the planes share
    a direction and the point is undefined along it.
    """
    cos = np.abs(normals @ normals.T)
    iu = np.triu_indices(normals.shape[0], k=1)
    pair_deg = float(np.degrees(np.arccos(np.clip(cos[iu].max(), 0.0, 1.0))))
    _, _, vt = np.linalg.svd(normals)
    w = vt[-1]
    spread_deg = float(np.degrees(np.arcsin(np.clip(np.abs(normals @ w).max(), 0.0, 1.0))))
    return pair_deg, spread_deg


def intersect_planes(planes: Sequence[Plane], *, min_angle_deg: float = 20.0) -> PointEstimate:
    """The point where three (or more) planes meet, by least squares.

    Minimises the sum of squared distances to the planes (unweighted); for three planes this
    is their exact intersection.

    Parameters
    ----------
    planes : sequence of Plane
        Fitted planes in one frame, each with its normal, offset and fit covariance;
        the fits are taken as independent.
    min_angle_deg : float
        Refuse sets whose normals span less than this: the largest angle by which a normal
        leaves the plane that the normals most nearly share must reach it. For three planes
        this is at most the smallest angle between two of them.

    Returns
    -------
    PointEstimate
        ``p`` (3,) in mm in the planes' frame, ``cov`` (3, 3) in mm^2 propagated to first
        order from the fits' covariances, ``residuals_mm`` (n,) signed distances of ``p`` to
        each plane.

    Raises
    ------
    EstimationError
        Fewer than three planes.
    IllConditionedError
        When the normals are too close to parallel or to coplanar; the message gives the
        smallest angle between two normals and the spread of the normals out of a plane.
    """
    if len(planes) < 3:
        raise EstimationError(f"a point from planes needs at least 3 planes, got {len(planes)}")
    A = np.stack([pl.normal for pl in planes])
    b = np.array([pl.offset_mm for pl in planes])
    pair_deg, spread_deg = _normal_spread_deg(A)
    if spread_deg < min_angle_deg:
        raise IllConditionedError(
            f"the {len(planes)} planes do not define a point: smallest angle between two "
            f"normals {pair_deg:.2f} deg, normals within {spread_deg:.2f} deg of a common "
            f"plane (need at least {min_angle_deg:g} deg)"
        )
    G = np.linalg.inv(A.T @ A)
    p = G @ A.T @ b
    r = A @ p - b
    # Differentiating A^T A p = A^T b: dp = G (-r_i dn_i - n_i p^T dn_i + n_i dd_i) per plane.
    cov = np.zeros((3, 3))
    for n_i, r_i, pl in zip(A, r, planes, strict=True):
        J = G @ np.hstack([-(r_i * np.eye(3) + np.outer(n_i, p)), n_i[:, None]])
        cov += J @ pl.cov @ J.T
    return PointEstimate(p=_frozen(p), cov=_frozen(cov), residuals_mm=_frozen(r))
