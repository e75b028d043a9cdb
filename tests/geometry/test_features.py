"""Feature fits: truth recovered, reference results, Chebyshev criteria, covariances, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.errors import EstimationError, IllConditionedError, InputError
from probescan.geometry.features import fit_circle_2d, fit_shape
from probescan.geometry.features.shape import basis

OFFSET = np.array([1200.0, -800.0, 450.0])  # far from the origin
AXIS = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])


def _place(local: np.ndarray) -> np.ndarray:
    return local @ basis(AXIS).T + OFFSET


def _cylinder(rng, n=40, r=10.0, length=30.0, noise=0.0):
    t = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(-length / 2, length / 2, n)
    rr = r + rng.normal(0, noise, n) if noise else np.full(n, r)
    return _place(np.column_stack([rr * np.cos(t), rr * np.sin(t), z]))


def test_gander_golub_strebel_circle():
    # BIT 34 (1994): the geometric fit of the six points.
    q = np.array([(1, 7), (2, 6), (5, 8), (7, 7), (9, 5), (3, 7)], dtype=float)
    fit = fit_circle_2d(q)
    assert fit.shape.point[:2] == pytest.approx([4.7398, 2.9835], abs=5e-5)
    assert fit.shape.radius_mm == pytest.approx(4.7142, abs=5e-5)


@pytest.mark.parametrize("method", ["lsq", "minimum-zone", "min-circumscribed", "max-inscribed"])
def test_exact_cylinder_every_method(method):
    p = _cylinder(np.random.default_rng(0))
    fit = fit_shape("cylinder", p, method=method)
    assert fit.shape.radius_mm == pytest.approx(10.0, abs=1e-9)
    assert abs(fit.shape.axis @ AXIS) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.norm(np.cross(fit.shape.point - OFFSET, AXIS)) < 1e-8
    assert fit.form_mm < 1e-9


def test_exact_cone_plane_line_sphere():
    rng = np.random.default_rng(1)
    psi = np.radians(25.0)
    z = rng.uniform(2, 20, 50)
    t = rng.uniform(0, 2 * np.pi, 50)
    p = _place(np.column_stack([z * np.tan(psi) * np.cos(t), z * np.tan(psi) * np.sin(t), z]))
    cone = fit_shape("cone", p)
    assert cone.shape.half_angle == pytest.approx(psi, abs=1e-10)
    assert cone.shape.apex == pytest.approx(OFFSET, abs=1e-8)
    assert cone.shape.axis @ AXIS == pytest.approx(1.0, abs=1e-12)  # towards the opening
    flat = _place(np.column_stack([rng.uniform(-9, 9, (20, 2)), np.zeros(20)]))
    plane = fit_shape("plane", flat, method="minimum-zone")
    assert abs(plane.shape.axis @ AXIS) == pytest.approx(1.0, abs=1e-12)
    assert plane.form_mm < 1e-9
    straight = _place(np.outer(rng.uniform(-9, 9, 10), [0, 0, 1.0]))
    line = fit_shape("line", straight)
    assert abs(line.shape.axis @ AXIS) == pytest.approx(1.0, abs=1e-12)
    u = rng.normal(size=(30, 3))
    sphere = fit_shape("sphere", OFFSET + 7.5 * u / np.linalg.norm(u, axis=1)[:, None])
    assert sphere.shape.radius_mm == pytest.approx(7.5, abs=1e-10)
    assert sphere.shape.point == pytest.approx(OFFSET, abs=1e-9)


def test_mating_sizes_bracket_the_least_squares_size():
    p = _cylinder(np.random.default_rng(2), noise=0.005)
    sizes = {m: fit_shape("cylinder", p, method=m).shape.radius_mm
             for m in ("lsq", "minimum-zone", "min-circumscribed", "max-inscribed")}  # fmt: skip
    assert sizes["max-inscribed"] < sizes["lsq"] < sizes["min-circumscribed"]
    mz = fit_shape("cylinder", p, method="minimum-zone")
    lsq = fit_shape("cylinder", p)
    assert mz.form_mm <= lsq.form_mm + 1e-12


def _exact_min_width(p: np.ndarray) -> float:
    """Minimum width of a 3-D point set from its hull: facet-vertex and edge-edge pairs."""
    from itertools import combinations

    from scipy.spatial import ConvexHull

    q = p - p.mean(axis=0)
    hull = ConvexHull(q)
    best = np.inf
    for eq in hull.equations:
        best = min(best, float(np.max(-(q @ eq[:3] + eq[3]))))
    edges = {tuple(sorted(e)) for s in hull.simplices for e in combinations(s, 2)}
    edges = np.array(sorted(edges))
    a, b = q[edges[:, 0]], q[edges[:, 1]]
    for i in range(len(edges)):
        n = np.cross(b[i] - a[i], b - a)
        norm = np.linalg.norm(n, axis=1)
        ok = norm > 1e-12
        n = n[ok] / norm[ok, None]
        d = q @ n.T
        width = d.max(axis=0) - d.min(axis=0)
        # Only planes through both edges that support the set count (the zone's faces).
        on_a = np.abs(d[edges[i, 0]] - d.max(axis=0)) < 1e-12
        on_b = np.abs(np.einsum("ij,ij->i", a[ok], n) - d.min(axis=0)) < 1e-12
        sel = (on_a & on_b) | (
            (np.abs(d[edges[i, 0]] - d.min(axis=0)) < 1e-12)
            & (np.abs(np.einsum("ij,ij->i", a[ok], n) - d.max(axis=0)) < 1e-12)
        )
        if np.any(sel):
            best = min(best, float(width[sel].min()))
    return best


def test_plane_minimum_zone_against_the_exact_hull_width():
    rng = np.random.default_rng(3)
    local = np.column_stack([rng.uniform(-20, 20, (25, 2)), rng.uniform(-0.01, 0.01, 25)])
    p = _place(local)
    fit = fit_shape("plane", p, method="minimum-zone")
    assert fit.form_mm == pytest.approx(_exact_min_width(p), abs=1e-9)
    assert fit.form_mm < fit_shape("plane", p).form_mm


def _exact_roundness(q: np.ndarray) -> float:
    """Minimum-zone roundness by enumerating the zone's possible centres: circumcentres of
    triples and intersections of two pairs' bisectors."""
    from itertools import combinations

    q = q - q.mean(axis=0)
    cands = []
    for i, j, k in combinations(range(len(q)), 3):
        a, b, c = q[i], q[j], q[k]
        A = np.array([b - a, c - a]) * 2
        if abs(np.linalg.det(A)) > 1e-12:
            cands.append(np.linalg.solve(A, [b @ b - a @ a, c @ c - a @ a]))
    pairs = list(combinations(range(len(q)), 2))
    for (i, j), (k, m) in combinations(pairs, 2):
        A = 2 * np.array([q[j] - q[i], q[m] - q[k]])
        if abs(np.linalg.det(A)) > 1e-12:
            b = [q[j] @ q[j] - q[i] @ q[i], q[m] @ q[m] - q[k] @ q[k]]
            cands.append(np.linalg.solve(A, b))
    c = np.array(cands)
    d = np.linalg.norm(q[None] - c[:, None], axis=2)
    return float(np.min(d.max(axis=1) - d.min(axis=1)))


def test_circle_minimum_zone_against_exact_enumeration():
    rng = np.random.default_rng(4)
    t = np.sort(rng.uniform(0, 2 * np.pi, 14))
    r = 5.0 + 0.004 * np.sin(3 * t) + rng.normal(0, 0.002, 14)
    q = np.column_stack([r * np.cos(t), r * np.sin(t)]) + [3000.0, -1500.0]
    fit = fit_circle_2d(q, method="minimum-zone")
    assert fit.form_mm == pytest.approx(_exact_roundness(q), abs=1e-9)


def test_covariance_from_point_covariances_matches_monte_carlo():
    rng = np.random.default_rng(5)
    p0 = _cylinder(rng, n=30, r=8.0, length=20.0)
    # Anisotropic tip covariances: larger along the world's z (the scanner's depth).
    C = np.array([np.diag([0.01, 0.015, 0.04]) ** 2 for _ in range(len(p0))])
    fit = fit_shape("cylinder", p0, cov_points=C, axis_hint=AXIS)
    L = np.linalg.cholesky(C)
    radii, points, axes = [], [], []
    for _ in range(400):
        p = p0 + np.einsum("nij,nj->ni", L, rng.normal(size=p0.shape))
        f = fit_shape("cylinder", p, axis_hint=AXIS)
        radii.append(f.shape.radius_mm)
        axes.append(f.shape.axis)
        points.append(f.shape.point + f.shape.axis * ((OFFSET - f.shape.point) @ f.shape.axis))
    assert np.std(radii) == pytest.approx(fit.std_of("radius")[0], rel=0.15)
    assert np.std(axes, axis=0) == pytest.approx(fit.std_of("axis"), rel=0.15, abs=1e-5)
    mc_point = np.std(points, axis=0)
    assert mc_point == pytest.approx(fit.std_of("point"), rel=0.2, abs=2e-4)


def test_bad_input_is_refused_clearly():
    with pytest.raises(EstimationError, match="at least 4 points"):
        fit_shape("plane", np.zeros((3, 3)) + [[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(IllConditionedError, match="collinear"):
        fit_shape("plane", np.outer(np.arange(6.0), [1, 2, 3]))
    with pytest.raises(InputError, match="minimum-zone"):
        fit_shape("plane", np.random.default_rng(0).normal(size=(9, 3)), method="max-inscribed")
    with pytest.raises(InputError, match="unknown feature kind"):
        fit_shape("torus", np.zeros((9, 3)))
    with pytest.raises(InputError, match="non-finite"):
        fit_shape("sphere", np.full((9, 3), np.nan))


def _zone_by_construction(kind, rng, delta=0.004):
    """Points whose minimum zone is known by construction: contacts alternating between the
    outer and inner surfaces (R + delta, R - delta) symmetrically, so that the optimality
    conditions hold with equal multipliers, and the other points strictly inside."""
    R = 10.0
    if kind == "cylinder":
        a = np.radians(np.arange(8) * 45.0)
        z = np.array([-15.0, 15.0])
        az, zz = np.meshgrid(a, z)
        r = np.where(np.arange(8) % 2 == 0, R + delta, R - delta)[None].repeat(2, axis=0)
        pts = [np.column_stack([(r * np.cos(az)).ravel(), (r * np.sin(az)).ravel(), zz.ravel()])]
        t, h = rng.uniform(0, 2 * np.pi, 30), rng.uniform(-15, 15, 30)
        rr = R + rng.uniform(-delta / 2, delta / 2, 30)
        pts.append(np.column_stack([rr * np.cos(t), rr * np.sin(t), h]))
    else:  # sphere: outer on the octahedron's vertices, inner on the cube's
        octa = np.vstack([np.eye(3), -np.eye(3)])
        cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) / np.sqrt(3)
        u = rng.normal(size=(30, 3))
        u /= np.linalg.norm(u, axis=1)[:, None]
        pts = [octa * (R + delta), cube * (R - delta),
               u * (R + rng.uniform(-delta / 2, delta / 2, 30))[:, None]]  # fmt: skip
    return _place(np.vstack(pts)), R, delta


@pytest.mark.parametrize("kind", ["cylinder", "sphere"])
def test_minimum_zone_and_mating_sizes_by_construction(kind):
    p, R, delta = _zone_by_construction(kind, np.random.default_rng(6))
    zone = fit_shape(kind, p, method="minimum-zone")
    assert zone.form_mm == pytest.approx(2 * delta, abs=1e-6)
    assert zone.shape.radius_mm == pytest.approx(R, abs=1e-6)
    out = fit_shape(kind, p, method="min-circumscribed").shape.radius_mm
    inner = fit_shape(kind, p, method="max-inscribed").shape.radius_mm
    assert out == pytest.approx(R + delta, abs=1e-6)
    assert inner == pytest.approx(R - delta, abs=1e-6)


def test_random_partial_cylinders_and_cones_recover_their_truth():
    """Random axes, 90-360 deg arcs, lengths 0.5-3 radii, half angles 5-70 deg, 2 m out."""
    rng = np.random.default_rng(11)
    for _ in range(40):
        axis = rng.normal(size=3)
        R = basis(axis / np.linalg.norm(axis))
        off = rng.uniform(-2000, 2000, 3)
        t = np.radians(rng.uniform(0, rng.uniform(90, 360), 30))
        r = rng.uniform(2, 50)
        length = rng.uniform(0.5, 3) * r
        z = rng.uniform(-length / 2, length / 2, 30)
        p = np.column_stack([r * np.cos(t), r * np.sin(t), z]) @ R.T + off
        cyl = fit_shape("cylinder", p + rng.normal(0, 0.002, p.shape))
        assert abs(cyl.shape.radius_mm - r) < 5 * cyl.std_of("radius")[0] + 1e-6
        psi = np.radians(rng.uniform(5, 70))
        z = rng.uniform(r, r + length, 30)
        q = np.column_stack([z * np.tan(psi) * np.cos(t), z * np.tan(psi) * np.sin(t), z])
        cone = fit_shape("cone", q @ R.T + off + rng.normal(0, 0.002, q.shape))
        sigma = np.sqrt(cone.cov_of("half_angle")[0, 0])
        assert abs(cone.shape.half_angle - psi) < 5 * sigma + 1e-7


def test_straightness_converges_where_the_zone_is_not_a_vertex():
    """Lines whose smallest cylinder touches fewer points than it has parameters plus one:
    the linear programmes creep there, the quadratic polish finishes (seed 5 holds five)."""
    rng = np.random.default_rng(5)
    for _ in range(40):
        axis = rng.normal(size=3)
        R = basis(axis / np.linalg.norm(axis))
        off = rng.uniform(-2000, 2000, 3)
        p = off + np.outer(rng.uniform(-30, 30, 30), R[:, 2]) + rng.normal(0, 0.002, (30, 3))
        zone = fit_shape("line", p, method="minimum-zone")
        assert zone.form_mm <= fit_shape("line", p).form_mm
