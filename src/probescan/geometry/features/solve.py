"""The solvers every kind shares: Levenberg-Marquardt least squares, first-order
covariance propagation from per-point covariances, and a minimax solver (sequential
linear programming with a trust region, each step's LP by scipy's HiGHS).

A kind is a module with ``linearise(shape, p)``, ``step(shape, delta, p)``,
``scales(extent_mm)``, ``SIZE`` (the index of its size parameter, whose derivative is
the same for every point, or None) and ``global_jacobian(shape)``.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np
from scipy.optimize import linprog, minimize

from probescan.errors import EstimationError, IllConditionedError
from probescan.geometry.features.shape import Linearisation, Shape

MAX_ITERATIONS = 200
STEP_TOLERANCE = 1e-13
"""Iterations stop when no parameter moves a point by more than this times the extent."""
MAX_CONDITION = 1e14
"""A normal matrix worse conditioned than this (after scaling) does not determine the fit."""
CRITERIA = ("minimum-zone", "min-circumscribed", "max-inscribed")
STALL_MM = 1e-9
VERIFY_MM = 1e-7
"""A minimax fit is refused when a linear step could still narrow its criterion by this."""
STALL_ITERATIONS = 10
"""A minimax fit whose criterion improved by less than ``STALL_MM`` over the last
``STALL_ITERATIONS`` iterations has converged (a solution that is not a vertex of the LP,
where sequential linear programming creeps linearly)."""


def extent(p: np.ndarray) -> float:
    """The points' size (mm): their largest distance from their centroid (at least 1e-9)."""
    return max(float(np.linalg.norm(p - p.mean(axis=0), axis=1).max()), 1e-9)


def least_squares(
    kind: ModuleType,
    shape: Shape,
    p: np.ndarray,
    linearise=None,
    *,
    max_iterations: int = MAX_ITERATIONS,
    must_converge: bool = True,
) -> tuple[Shape, Linearisation, int]:
    """Minimise the sum of squared residuals from ``shape`` (Levenberg-Marquardt).

    Returns
    -------
    Shape, Linearisation, int
        The solution (or, where ``must_converge`` is False, the estimate after
        ``max_iterations``), its linearisation and the iterations taken.

    Raises
    ------
    EstimationError
        No convergence in ``max_iterations`` iterations (where ``must_converge``).
    """
    linearise = linearise or kind.linearise
    scale = kind.scales(extent(p))
    tol = STEP_TOLERANCE * extent(p)
    lin = linearise(shape, p)
    cost = float(lin.r @ lin.r)
    lam = 1e-6
    for it in range(1, max_iterations + 1):
        Js = lin.J / scale
        A = Js.T @ Js
        g = Js.T @ lin.r
        while True:
            D = np.diag(np.diag(A)) + 1e-300
            try:
                delta = -np.linalg.solve(A + lam * D, g) / scale
            except np.linalg.LinAlgError:
                delta = np.full(scale.shape, np.nan)
            if not np.all(np.isfinite(delta)):
                lam *= 10
            else:
                new = kind.step(shape, delta, p)
                new_lin = linearise(new, p)
                new_cost = float(new_lin.r @ new_lin.r)
                if new_cost <= cost or np.max(np.abs(delta * scale)) <= tol:
                    break
                lam *= 10
            if lam > 1e12:
                return shape, lin, it
        shape, lin, cost = new, new_lin, new_cost
        lam = max(lam / 10, 1e-12)
        if np.max(np.abs(delta * scale)) <= tol:
            return shape, lin, it
    if not must_converge:
        return shape, lin, max_iterations
    raise EstimationError(f"the {shape.kind} fit did not converge in {max_iterations} iterations")


def normal_inverse(lin: Linearisation, kind: ModuleType, p: np.ndarray) -> np.ndarray:
    """``(J^T J)^-1`` (K, K): the parameters' covariance per unit residual variance.

    Raises
    ------
    IllConditionedError
        When the data do not determine the parameters (the scaled normal matrix's condition
        number exceeds :data:`MAX_CONDITION`).
    """
    scale = kind.scales(extent(p))
    Js = lin.J / scale
    A = Js.T @ Js
    d = np.sqrt(np.diag(A))
    if np.any(d == 0):
        raise IllConditionedError(f"the points do not determine the {kind.__name__.split('.')[-1]}")
    cond = np.linalg.cond(A / np.outer(d, d))
    if not cond < MAX_CONDITION:
        raise IllConditionedError(
            f"the points do not determine the {kind.__name__.split('.')[-1]} (condition number "
            f"{cond:.2g})"
        )
    return np.linalg.inv(A) / np.outer(scale, scale)


def propagate(
    lin: Linearisation, G: np.ndarray, cov_points: np.ndarray | None, n_params: int
) -> np.ndarray:
    """First-order covariance (K, K) of least-squares parameters.

    With ``cov_points`` (N, 3, 3) mm^2: ``G J^T S J G`` where ``S`` holds each point's
    covariance projected on its residuals' gradients (a point moves its residual by
    ``grad . dp``). Without: ``sigma^2 G`` with ``sigma^2 = |r|^2 / (M - K)``.
    """
    if cov_points is None:
        dof = max(len(lin.r) - n_params, 1)
        return float(lin.r @ lin.r) / dof * G
    K = lin.J[:, :, None] * lin.grad[:, None, :]  # (M, K, 3): d(J^T r) / d(point)
    per_point = np.zeros((cov_points.shape[0], n_params, 3))
    np.add.at(per_point, lin.index, K)
    S = np.einsum("nka,nab,nlb->kl", per_point, cov_points, per_point)
    return G @ S @ G


def _objective(g: np.ndarray, criterion: str) -> float:
    if criterion == "minimum-zone":
        return float(g.max() - g.min())
    if criterion == "min-circumscribed":
        return float(g.max())
    return float(-g.min())


def _lp(g: np.ndarray, Jp: np.ndarray, criterion: str, bound: np.ndarray):
    """The linearised minimax step: (delta (K'), lower, upper, predicted objective)."""
    m, k = Jp.shape
    big = 1e300
    if criterion == "minimum-zone":
        c = np.r_[np.zeros(k), -1.0, 1.0]
        A = np.vstack([np.c_[Jp, np.zeros(m), -np.ones(m)], np.c_[-Jp, np.ones(m), np.zeros(m)]])
        b = np.r_[-g, g]
        bounds = [(-bk, bk) for bk in bound] + [(-big, big), (-big, big)]
    elif criterion == "min-circumscribed":
        c = np.r_[np.zeros(k), 1.0]
        A = np.c_[Jp, -np.ones(m)]
        b = -g
        bounds = [(-bk, bk) for bk in bound] + [(-big, big)]
    else:
        c = np.r_[np.zeros(k), -1.0]
        A = np.c_[-Jp, np.ones(m)]
        b = g
        bounds = [(-bk, bk) for bk in bound] + [(-big, big)]
    res = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
    if res.status != 0:
        raise EstimationError(f"the {criterion} step's linear programme failed: {res.message}")
    return res.x[:k], float(res.fun)


def minimax(
    kind: ModuleType, shape: Shape, p: np.ndarray, criterion: str, linearise=None
) -> tuple[Shape, Linearisation, int]:
    """Minimise a Chebyshev criterion of the residuals, from a least-squares start.

    ``g = r - c * size`` are the residuals without the size (``c`` the size's derivative):
    minimum-zone minimises ``max g - min g``, min-circumscribed ``max g`` and
    max-inscribed maximises ``min g``. Each iteration solves the criterion's linear
    programme on the linearised ``g`` within a trust region (the points moved at most
    ``radius`` by each parameter), accepts the step when the true criterion decreases, and
    stops when the predicted decrease is below :data:`STEP_TOLERANCE` times the extent, or
    when the criterion has stalled (:data:`STALL_MM`).

    Returns
    -------
    Shape, Linearisation, int
        The solution with its size set to the criterion's (the zone's middle, the
        circumscribed or inscribed radius), its linearisation and the iterations taken.
    """
    linearise = linearise or kind.linearise
    scale = kind.scales(extent(p))
    tol = STEP_TOLERANCE * extent(p)
    size = kind.SIZE
    lin = linearise(shape, p)
    k = lin.J.shape[1]
    free = [j for j in range(k) if j != size]

    def split(lin: Linearisation) -> tuple[np.ndarray, float]:
        if size is None:
            return lin.r, 0.0
        c = float(lin.J[0, size])
        return lin.r - c * _size_of(shape_, size), c

    shape_ = shape
    g, _ = split(lin)
    obj = _objective(g, criterion)
    radius = max(obj, tol * 1e3)
    it = 0
    history = [obj]
    while True:
        it += 1
        if it > STALL_ITERATIONS and history[-STALL_ITERATIONS - 1] - obj < STALL_MM:
            break
        if it > MAX_ITERATIONS:
            break
        delta_free, predicted = _lp(g, lin.J[:, free], criterion, radius / scale[free])
        if obj - predicted <= tol:
            break
        delta = np.zeros(k)
        delta[free] = delta_free
        new = kind.step(shape_, delta, p)
        new_lin = linearise(new, p)
        shape_, keep = new, shape_
        new_g, _ = split(new_lin)
        new_obj = _objective(new_g, criterion)
        ratio = (obj - new_obj) / (obj - predicted)
        if ratio > 0:
            lin, g, obj = new_lin, new_g, new_obj
            if ratio > 0.75 and np.max(np.abs(delta_free * scale[free])) > 0.9 * radius:
                radius *= 2
        else:
            shape_ = keep
        if ratio < 0.25:
            radius /= 4
        history.append(obj)
        if radius < tol:
            break
    shape_, lin = _polish(kind, shape_, p, criterion, linearise, free, scale)
    g, _ = split(lin)
    # The check: linear programmes' steps within small regions find no better zone.
    obj = _objective(g, criterion)
    for reach in (1e-3, 1e-5):
        step_free, _ = _lp(g, lin.J[:, free], criterion, reach * extent(p) / scale[free])
        delta = np.zeros(k)
        delta[free] = step_free
        gain = obj - _objective(split(linearise(kind.step(shape_, delta, p), p))[0], criterion)
        if gain > VERIFY_MM:
            raise EstimationError(
                f"the {criterion} {shape.kind} did not converge (a step still narrows it by "
                f"{gain:.2g} mm)"
            )
    if size is not None:
        c = float(lin.J[0, size])
        target = {"minimum-zone": (g.max() + g.min()) / 2, "min-circumscribed": g.max(),
                  "max-inscribed": g.min()}[criterion]  # fmt: skip
        delta = np.zeros(k)
        delta[size] = -target / c - _size_of(shape_, size)
        shape_ = kind.step(shape_, delta, p)
        lin = linearise(shape_, p)
    return shape_, lin, it


def _polish(kind, shape: Shape, p: np.ndarray, criterion: str, linearise, free, scale):
    """Sequential quadratic programming (SLSQP) from the linear programmes' solution.

    Where the Chebyshev solution is not a vertex of the linearised problem (fewer active
    points than parameters plus one: the zone touches a curved valley), linear steps only
    creep towards it; a few quasi-Newton steps on the exact constraints finish it. The
    result is kept only where it improves the criterion.
    """
    size = kind.SIZE
    k = len(scale)

    def g_at(theta: np.ndarray) -> tuple[Shape, Linearisation, np.ndarray]:
        delta = np.zeros(k)
        delta[free] = theta / scale[free]
        new = kind.step(shape, delta, p)
        lin = linearise(new, p)
        g = lin.r if size is None else lin.r - float(lin.J[0, size]) * _size_of(new, size)
        return new, lin, g

    _, lin0, g0 = g_at(np.zeros(len(free)))
    obj0 = _objective(g0, criterion)
    unit = max(abs(obj0), 1e-12)
    nf = len(free)
    if criterion == "minimum-zone":
        x0 = np.r_[np.zeros(nf), g0.min(), g0.max()]

        def fun(x):
            return (x[-1] - x[-2]) / unit

        def cons(x):
            g = g_at(x[:nf])[2]
            return np.r_[x[-1] - g, g - x[-2]] / unit
    elif criterion == "min-circumscribed":
        x0 = np.r_[np.zeros(nf), g0.max()]

        def fun(x):
            return x[-1] / unit

        def cons(x):
            return (x[-1] - g_at(x[:nf])[2]) / unit
    else:
        x0 = np.r_[np.zeros(nf), g0.min()]

        def fun(x):
            return -x[-1] / unit

        def cons(x):
            return (g_at(x[:nf])[2] - x[-1]) / unit

    res = minimize(fun, x0, constraints=[{"type": "ineq", "fun": cons}], method="SLSQP",
                   options={"ftol": 1e-15, "maxiter": 100})  # fmt: skip
    new, lin, g = g_at(res.x[:nf])
    if _objective(g, criterion) < obj0:
        return new, lin
    return shape, lin0


def _size_of(shape: Shape, size: int) -> float:
    """The current value of the size parameter (a plane's offset is 0 about its point)."""
    return 0.0 if shape.kind == "plane" else shape.radius_mm


def minimax_covariance(
    lin: Linearisation,
    criterion: str,
    cov_points: np.ndarray | None,
    sigma_mm: float,
) -> np.ndarray:
    """First-order covariance (K, K) of a minimax solution from its active points.

    At a Chebyshev solution the parameters follow the points that touch the zone's
    boundaries: linearising those equalities (``g_a + J_a delta = bound``) gives the
    parameters' response to each active point's motion; an active set that does not
    determine them all is solved in least squares (pseudo-inverse). ``sigma_mm`` stands in
    for the points' noise where ``cov_points`` is None.
    """
    r = lin.r
    k = lin.J.shape[1]
    tol = 1e-9 * max(1.0, float(np.abs(r).max()))
    if criterion == "minimum-zone":
        hi, lo = r >= r.max() - tol, r <= r.min() + tol
    elif criterion == "min-circumscribed":
        hi, lo = r >= r.max() - tol, np.zeros(len(r), bool)
    else:
        hi, lo = np.zeros(len(r), bool), r <= r.min() + tol
    active = np.flatnonzero(hi | lo)
    # Unknowns: the parameters (size included) and, for a zone, its half-width w:
    # r_a + J_a delta = +w (upper) or -w (lower).
    extra = 1 if criterion == "minimum-zone" else 0
    A = np.zeros((len(active), k + extra))
    A[:, :k] = lin.J[active]
    if extra:
        A[:, k] = np.where(hi[active], -1.0, 1.0)
    M = -np.linalg.pinv(A)  # delta = M (grad_a . dp_a)
    if cov_points is None:
        var = np.full(len(active), sigma_mm**2)
    else:
        ga, ia = lin.grad[active], lin.index[active]
        var = np.einsum("na,nab,nb->n", ga, cov_points[ia], ga)
    cov = (M * var) @ M.T
    return cov[:k, :k]
