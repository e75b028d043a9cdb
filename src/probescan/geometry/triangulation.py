"""Two-view triangulation from ideal (undistorted) normalised image coordinates:
:func:`triangulate`, by one of :data:`METHODS`.

The left camera's frame is the reference: a point ``p_left`` is seen by the left camera at
``x_left = (X / Z, Y / Z)`` and by the right camera at the same projection of
``p_right = R_right_left @ p_left + t_right_left``. Lens distortion is not this module's
business: the camera layer removes it before (``Camera.unproject``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probescan._workers import in_chunks
from probescan.errors import InputError

METHODS = ("refined", "optimal", "midpoint")
"""How :func:`triangulate` finds each point: ``"refined"`` minimises the reprojection error
by Levenberg-Marquardt from the midpoint; ``"optimal"`` reaches the same minimum in closed
form (Lindstrom's correction onto the epipolar constraint, then the corrected rays'
intersection), about 0.1 s a million points; ``"midpoint"`` is the midpoint of the rays'
closest approach (the others' start)."""

# Rays closer to parallel than this (sine of their angle) meet nowhere in floating point.
_PARALLEL_SIN = 1e-12
_PARALLEL_SIN2 = 1e-24  # its square, for the optimal method's test
_SECOND_ITERATION_PX = 0.05  # Lindstrom's second iteration only for corrections above this
_LM_LAMBDA0 = 1e-3
# the floor keeps every damped system positive definite
_LM_LAMBDA_MIN, _LM_LAMBDA_MAX = 1e-9, 1e9
_STEP_TOL = 1e-12
_COST_TOL = 1e-10


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Triangulated points with their reprojection residuals.

    Parameters
    ----------
    p : ndarray of shape (N, 3), float64, mm
        Points in the left camera's frame; NaN where ``valid`` is False.
    reprojection_px : ndarray of shape (N, 2), float64, pixels
        Length of the reprojection residual of each point in the left (column 0) and right
        (column 1) image, in pixels of the ideal pinhole camera (no distortion); NaN where
        ``valid`` is False.
    valid : ndarray of shape (N,), bool
        False where an input was not finite, the two rays are parallel, or the point lies
        behind either camera.
    """

    p: np.ndarray
    reprojection_px: np.ndarray
    valid: np.ndarray

    @property
    def n_valid(self) -> int:
        """Number of valid points."""
        return int(np.count_nonzero(self.valid))


def _check_pair(x_left, x_right, R, t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    xl = np.asarray(x_left, dtype=np.float64)
    xr = np.asarray(x_right, dtype=np.float64)
    for name, x in (("x_left", xl), ("x_right", xr)):
        if x.ndim != 2 or x.shape[1] != 2:
            raise InputError(name, f"expected coordinates of shape (N, 2), got {x.shape}")
    if xl.shape != xr.shape:
        raise InputError("x_right", f"has {xr.shape[0]} points, x_left has {xl.shape[0]}")
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if R.shape != (3, 3) or t.shape != (3,):
        raise InputError("R_right_left, t_right_left", f"shapes {R.shape} and {t.shape}")
    return xl, xr, R, t


def _midpoint(
    x_left: np.ndarray,
    x_right: np.ndarray,
    R_right_left: np.ndarray,
    t_right_left: np.ndarray,
) -> np.ndarray:
    """The midpoint of the closest approach of the two rays of each correspondence.

    The midpoint method rather than the DLT: with calibrated cameras it has a closed form
    of 2 x 2 systems (vectorised over N without an SVD per point), it minimises a
    Euclidean quantity (the gap between the rays) rather than an algebraic one, and it is
    an accurate enough start for the ``refined`` method, which minimises the
    reprojection error.

    Parameters
    ----------
    x_left, x_right : ndarray of shape (N, 2), float64
        Ideal normalised coordinates (on the z = 1 plane) of the same points in the left and
        right cameras.
    R_right_left : ndarray of shape (3, 3), float64
    t_right_left : ndarray of shape (3,), float64, mm
        ``p_right = R_right_left @ p_left + t_right_left``.

    Returns
    -------
    p_left : ndarray of shape (N, 3), float64, mm
        The midpoints, in the left camera's frame; NaN where an input is not finite or the
        rays are parallel. A midpoint may lie behind the cameras: this function does not
        judge (:func:`triangulate` does).
    """
    xl, xr, R, t = _check_pair(x_left, x_right, R_right_left, t_right_left)
    n = xl.shape[0]
    a = np.concatenate([xl, np.ones((n, 1))], axis=1)  # left ray, from the origin
    b = np.concatenate([xr, np.ones((n, 1))], axis=1) @ R  # right ray (R^T v), left frame
    c = -R.T @ t  # right camera centre, left frame
    # minimise |lam a - (c + mu b)|^2 over lam, mu
    aa, bb, ab = (a * a).sum(1), (b * b).sum(1), (a * b).sum(1)
    ac, bc = a @ c, b @ c
    det = aa * bb - ab * ab
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (ac * bb - ab * bc) / det
        mu = (ab * ac - aa * bc) / det
    p = 0.5 * (lam[:, None] * a + c + mu[:, None] * b)
    p[~(det > _PARALLEL_SIN**2 * aa * bb)] = np.nan
    return p


def _residuals(p, xl, xr, R, t, Al, Ar) -> tuple[np.ndarray, np.ndarray]:
    """Pixel residuals (M, 4) and their Jacobian (M, 4, 3) with respect to ``p_left``."""
    m = p.shape[0]
    out_r, out_j = [], []
    for q, x, A, dq in ((p, xl, Al, np.eye(3)), (p @ R.T + t, xr, Ar, R)):
        inv_z = 1.0 / q[:, 2]
        proj = q[:, :2] * inv_z[:, None]
        Jp = np.zeros((m, 2, 3))  # d proj / d q
        Jp[:, 0, 0] = Jp[:, 1, 1] = inv_z
        Jp[:, :, 2] = -proj * inv_z[:, None]
        Jp = (Jp.reshape(-1, 3) @ dq).reshape(m, 2, 3)  # d proj / d p_left
        out_r.append((proj - x) @ A.T)
        out_j.append(A @ Jp)
    return np.concatenate(out_r, axis=1), np.concatenate(out_j, axis=1)


def _refined(
    x_left: np.ndarray,
    x_right: np.ndarray,
    R_right_left: np.ndarray,
    t_right_left: np.ndarray,
    *,
    K_left: np.ndarray,
    K_right: np.ndarray,
    max_iterations: int = 20,
) -> Triangulation:
    """Points that minimise the reprojection error in pixels of both cameras.

    Starts from :func:`_midpoint` and runs Levenberg-Marquardt on the 3
    coordinates of every point, all points at once (a batch of 3 x 3 systems per
    iteration); a step is kept only where it lowers the point's cost, so no point ends
    worse than its midpoint. A point stops when its step moves it by less than 1e-12 of
    its distance or lowers its cost by less than 1e-10 of it; all stop after
    ``max_iterations``. Two or three iterations are usual.

    Parameters
    ----------
    x_left, x_right : ndarray of shape (N, 2), float64
        Ideal normalised coordinates of the same points in the left and right cameras.
    R_right_left : ndarray of shape (3, 3), float64
    t_right_left : ndarray of shape (3,), float64, mm
        ``p_right = R_right_left @ p_left + t_right_left``.
    K_left, K_right : ndarray of shape (3, 3), float64, pixels
        Camera matrices that turn normalised errors into pixels (only the upper-left
        2 x 2 block, focal lengths and skew, matters).
    max_iterations : int

    Returns
    -------
    Triangulation
        Points in the left frame, per-camera reprojection residual lengths in ideal
        pinhole pixels, and the validity mask.
    """
    xl, xr, R, t = _check_pair(x_left, x_right, R_right_left, t_right_left)
    Al = np.asarray(K_left, dtype=np.float64).reshape(3, 3)[:2, :2]
    Ar = np.asarray(K_right, dtype=np.float64).reshape(3, 3)[:2, :2]
    p = _midpoint(xl, xr, R, t)
    n = p.shape[0]

    def in_front(q: np.ndarray) -> np.ndarray:
        return np.all(np.isfinite(q), axis=1) & (q[:, 2] > 0) & ((q @ R[2]) + t[2] > 0)

    idx = np.flatnonzero(in_front(p) & np.all(np.isfinite(xl) & np.isfinite(xr), axis=1))
    q, ql, qr = p[idx], xl[idx], xr[idx]
    r, J = _residuals(q, ql, qr, R, t, Al, Ar)
    cost = (r * r).sum(1)
    lam = np.full(idx.size, _LM_LAMBDA0)
    act = np.arange(idx.size)  # points still moving
    for _ in range(max_iterations):
        Ja, ra = J[act], r[act]
        JtJ = Ja.transpose(0, 2, 1) @ Ja
        g = np.einsum("mki,mk->mi", Ja, ra)
        H = JtJ + lam[act, None, None] * (JtJ * np.eye(3))
        step = -np.linalg.solve(H, g[:, :, None])[:, :, 0]
        trial = q[act] + step
        r_new, J_new = _residuals(trial, ql[act], qr[act], R, t, Al, Ar)
        cost_new = np.where(in_front(trial), (r_new * r_new).sum(1), np.inf)
        better = cost_new < cost[act]
        keep = act[better]
        q[keep], r[keep], J[keep] = trial[better], r_new[better], J_new[better]
        gain = cost[keep] - cost_new[better]
        cost[keep] = cost_new[better]
        lam[act] = np.clip(
            np.where(better, lam[act] * 0.1, lam[act] * 10.0), _LM_LAMBDA_MIN, _LM_LAMBDA_MAX
        )
        # done: the step is negligible, or it gained nothing beyond rounding
        small = np.linalg.norm(step, axis=1) <= _STEP_TOL * np.linalg.norm(trial, axis=1)
        flat = np.zeros(act.size, dtype=bool)
        flat[better] = gain <= _COST_TOL * cost[keep]
        act = act[~(small | flat)]
        if act.size == 0:
            break

    p_out = np.full((n, 3), np.nan)
    reproj = np.full((n, 2), np.nan)
    p_out[idx] = q
    reproj[idx] = np.stack(
        [np.linalg.norm(r[:, :2], axis=1), np.linalg.norm(r[:, 2:], axis=1)], axis=1
    )
    valid = np.zeros(n, dtype=bool)
    valid[idx] = True
    for a in (p_out, reproj, valid):
        a.setflags(write=False)
    return Triangulation(p=p_out, reprojection_px=reproj, valid=valid)

def triangulate(
    x_left: np.ndarray,
    x_right: np.ndarray,
    R_right_left: np.ndarray,
    t_right_left: np.ndarray,
    *,
    K_left: np.ndarray,
    K_right: np.ndarray,
    method: str = "refined",
    max_iterations: int = 20,
    workers: int | None = None,
) -> Triangulation:
    """Points seen at ``x_left`` by the left camera and ``x_right`` by the right one.

    Parameters
    ----------
    x_left, x_right : ndarray of shape (N, 2), float64
        Ideal normalised coordinates (on the z = 1 plane) of the same points in the left
        and right cameras.
    R_right_left : ndarray of shape (3, 3), float64
    t_right_left : ndarray of shape (3,), float64, mm
        ``p_right = R_right_left @ p_left + t_right_left``.
    K_left, K_right : ndarray of shape (3, 3), float64, pixels
        Camera matrices that turn normalised errors into pixels.
    method : {"refined", "optimal", "midpoint"}
        See :data:`METHODS`: ``refined`` and ``optimal`` give the same points (to 1e-6 mm
        for matches within pixels of their epipolar lines), ``optimal`` for many points.
    max_iterations : int
        Of ``refined``.
    workers : int, optional
        Threads of ``optimal`` (:func:`probescan._workers.resolve_workers`).

    Returns
    -------
    Triangulation
        Points in the left frame, the reprojection residual lengths in each camera's ideal
        pinhole pixels (for ``optimal``: the corrections of the two pixels), and the
        validity mask (False where an input is not finite, the rays are parallel or the
        point lies behind a camera; the point is NaN there).

    Raises
    ------
    InputError
        Coordinates not of shape (N, 2) or of different lengths, or R, t of other shapes.
    ValueError
        An unknown method.

    Examples
    --------
    >>> import numpy as np
    >>> from probescan.geometry import triangulate
    >>> K = np.array([[1000.0, 0, 320], [0, 1000.0, 240], [0, 0, 1]])
    >>> p = np.array([[10.0, -5.0, 500.0]])
    >>> t = np.array([-100.0, 0.0, 0.0])  # the right camera 100 mm to the right
    >>> x_left, x_right = p[:, :2] / p[:, 2:], (p + t)[:, :2] / p[:, 2:]
    >>> [triangulate(x_left, x_right, np.eye(3), t, K_left=K, K_right=K, method=m).p.round(9)
    ...  for m in ("refined", "optimal", "midpoint")]  # doctest: +NORMALIZE_WHITESPACE
    [array([[ 10.,  -5., 500.]]), array([[ 10.,  -5., 500.]]), array([[ 10.,  -5., 500.]])]
    """
    if method not in METHODS:
        raise ValueError(f"unknown triangulation method {method!r}; expected one of {METHODS}")
    if method == "optimal":
        return _optimal(x_left, x_right, R_right_left, t_right_left, K_left, K_right, workers)
    iterations = 0 if method == "midpoint" else max_iterations
    return _refined(
        x_left, x_right, R_right_left, t_right_left,
        K_left=K_left, K_right=K_right, max_iterations=iterations,
    )  # fmt: skip


def _optimal(x_left, x_right, R_right_left, t_right_left, K_left, K_right, workers):
    """The ``optimal`` method, in chunks that stay in the CPU's cache, on ``workers``
    threads: each pair is moved onto its epipolar constraint by the smallest correction in
    pixels (Lindstrom's iteration, "Triangulation made easy", CVPR 2010; a second
    iteration where the first corrects by more than 0.05 px, converged to 1e-9 px for
    matches within pixels of their epipolar lines), then the corrected rays are
    intersected. A hundred vector operations on cache-sized chunks instead of an
    iterative solver."""
    xl, xr, R, t = _check_pair(x_left, x_right, R_right_left, t_right_left)
    n = xl.shape[0]
    p = np.empty((n, 3))
    reproj = np.empty((n, 2))
    valid = np.empty(n, bool)
    constants = _Constants.of(
        R, t, np.asarray(K_left, dtype=np.float64), np.asarray(K_right, dtype=np.float64)
    )

    def work(part: slice) -> None:
        _triangulate_chunk(constants, xl[part], xr[part], p[part], reproj[part], valid[part])

    in_chunks(n, work, workers)
    p[~valid] = np.nan
    reproj[~valid] = np.nan
    for array in (p, reproj, valid):
        array.setflags(write=False)
    return Triangulation(p=p, reprojection_px=reproj, valid=valid)


@dataclass(frozen=True)
class _Constants:
    """The pair's numbers as plain floats, for the per-chunk arithmetic."""

    Kl: tuple[float, ...]  # fx, skew, cx, fy, cy
    Kr: tuple[float, ...]
    F: tuple[tuple[float, ...], ...]  # x_r^T F x_l = 0 in ideal pixels
    R: tuple[tuple[float, ...], ...]  # left frame to right frame: p_right = R p + t
    t: tuple[float, ...]

    @classmethod
    def of(cls, R: np.ndarray, t: np.ndarray, K_left: np.ndarray, K_right: np.ndarray):
        tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
        F = np.linalg.inv(K_right).T @ (tx @ R) @ np.linalg.inv(K_left)

        def k(K):
            return (K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2])

        return cls(
            k(K_left),
            k(K_right),
            tuple(map(tuple, F.tolist())),
            tuple(map(tuple, R.tolist())),
            tuple(t.tolist()),
        )


def _triangulate_chunk(
    k: _Constants,
    x_left: np.ndarray,
    x_right: np.ndarray,
    p: np.ndarray,
    reproj: np.ndarray,
    valid: np.ndarray,
) -> None:
    """Lindstrom's correction and the intersection of the corrected rays, column-wise,
    into ``p`` (M, 3), ``reproj`` (M, 2) and ``valid`` (M,).

    Everything runs on 1-D arrays with scalar coefficients: no (N, 2) x (2, 3) products
    (numpy would hand them to BLAS, whose threads cost more than the arithmetic).
    """
    (fxl, sl, cxl, fyl, cyl), (fxr, sr, cxr, fyr, cyr) = k.Kl, k.Kr
    (F00, F01, F02), (F10, F11, F12), (F20, F21, F22) = k.F
    # ideal pixels
    l0 = fxl * x_left[:, 0] + sl * x_left[:, 1] + cxl
    l1 = fyl * x_left[:, 1] + cyl
    r0 = fxr * x_right[:, 0] + sr * x_right[:, 1] + cxr
    r1 = fyr * x_right[:, 1] + cyr
    Fl0 = F00 * l0 + F01 * l1 + F02  # F [x_l, 1]
    Fl1 = F10 * l0 + F11 * l1 + F12
    Fr0 = F00 * r0 + F10 * r1 + F20  # F^T [x_r, 1]
    Fr1 = F01 * r0 + F11 * r1 + F21
    c = Fl0 * r0 + Fl1 * r1 + (F20 * l0 + F21 * l1 + F22)  # the epipolar constraint
    # Lindstrom's first iteration, at the measured pixels: the constraint's gradients
    # there are F x_l (in x_r) and F^T x_r (in x_l) themselves
    a = Fl0 * (F00 * Fr0 + F01 * Fr1) + Fl1 * (F10 * Fr0 + F11 * Fr1)
    b = Fl0 * Fl0 + Fl1 * Fl1 + Fr0 * Fr0 + Fr1 * Fr1
    with np.errstate(invalid="ignore", divide="ignore"):
        lam = 2.0 * c / (b + np.sqrt(np.maximum(b * b - 4.0 * a * c, 0.0)))
    hr0, hr1 = r0 - lam * Fl0, r1 - lam * Fl1
    hl0, hl1 = l0 - lam * Fr0, l1 - lam * Fr1
    # the second iteration moves a point by ~3e-4 mm x (correction in px)^2 on the paper's
    # rig: only corrections above _SECOND_ITERATION_PX need it (1e-6 mm below)
    again = np.flatnonzero(~(lam * lam * b <= _SECOND_ITERATION_PX**2))
    if again.size:
        g = again
        el0, el1, er0, er1 = hl0[g], hl1[g], hr0[g], hr1[g]
        nr0 = F00 * el0 + F01 * el1 + F02  # gradient of the constraint in x_r at the estimate
        nr1 = F10 * el0 + F11 * el1 + F12
        nl0 = F00 * er0 + F10 * er1 + F20  # in x_l
        nl1 = F01 * er0 + F11 * er1 + F21
        a = nr0 * (F00 * nl0 + F01 * nl1) + nr1 * (F10 * nl0 + F11 * nl1)
        b = nr0 * Fl0[g] + nr1 * Fl1[g] + nl0 * Fr0[g] + nl1 * Fr1[g]
        cg = c[g]
        with np.errstate(invalid="ignore", divide="ignore"):
            lam = 2.0 * cg / (b + np.sqrt(np.maximum(b * b - 4.0 * a * cg, 0.0)))
        hr0[g], hr1[g] = r0[g] - lam * nr0, r1[g] - lam * nr1
        hl0[g], hl1[g] = l0[g] - lam * nl0, l1[g] - lam * nl1
    reproj[:, 0] = np.hypot(l0 - hl0, l1 - hl1)
    reproj[:, 1] = np.hypot(r0 - hr0, r1 - hr1)

    # the corrected rays meet (to 1e-6 mm): the depth along the left ray m = (xl, yl, 1)
    # at which R p + t lies on the right ray (xr, yr, 1), by least squares over its two
    # equations depth (R0 m - xr R2 m) = xr t2 - t0 and the same in y
    yl = (hl1 - cyl) / fyl
    xl = (hl0 - cxl - sl * yl) / fxl
    yr = (hr1 - cyr) / fyr
    xr = (hr0 - cxr - sr * yr) / fxr
    (R00, R01, R02), (R10, R11, R12), (R20, R21, R22) = k.R
    t0, t1, t2 = k.t
    m2 = R20 * xl + R21 * yl + R22
    a0 = R00 * xl + R01 * yl + R02 - xr * m2
    a1 = R10 * xl + R11 * yl + R12 - yr * m2
    b0 = xr * t2 - t0
    b1 = yr * t2 - t1
    den = a0 * a0 + a1 * a1
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (a0 * b0 + a1 * b1) / den
    p[:, 0] = depth * xl
    p[:, 1] = depth * yl
    p[:, 2] = depth
    z_right = depth * m2 + t2
    with np.errstate(invalid="ignore"):
        # den = |(R m) x (xr, yr, 1)|^2 less its third component: 0 for parallel rays
        valid[:] = (
            (den > _PARALLEL_SIN2 * (xl * xl + yl * yl + 1.0) * (xr * xr + yr * yr + 1.0))
            & (depth > 0)
            & (z_right > 0)
            & np.isfinite(depth)
        )
