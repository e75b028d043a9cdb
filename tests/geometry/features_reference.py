"""Reference data sets for the feature fits, certified by an independent solver.

The data sets follow ISO 10360-6's habit: complete and partial elements, with noise and
form error, far from the origin. Their least-squares solutions are computed here by a
solver that shares nothing with :mod:`probescan.geometry.features` but the definition of
the residuals: global parametrisations (spherical angles for directions, the apex for a
cone), a forward-difference Jacobian, and Gauss-Newton in mpmath at 50 significant
digits, iterated until the step is below 1e-20 (mm, rad). Minimum-zone forms of planes and
circles come from exact combinatorial algorithms (the point set's width over the convex
hull's antipodal pairs; the zone's centre among circumcentres of triples and crossings of
two pairs' bisectors), evaluated at 50 digits.

Run ``python tests/geometry/features_reference.py`` to write
``tests/data/features/reference.json`` (needs mpmath, a development dependency).
"""

from __future__ import annotations

import json
from itertools import combinations
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "data" / "features" / "reference.json"
DIGITS = 50


def _basis(axis):
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    h = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = np.cross(h, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _make(kind, rng, *, n, offset, axis, arc_deg=360.0, noise=0.003, form=0.004, **kw):
    """Points (n, 3) of a kind's element, with a lobed form error and Gaussian noise."""
    R = _basis(axis)
    t = np.radians(rng.uniform(0, arc_deg, n))
    lobes = form * np.cos(3 * t + 0.4)
    e = rng.normal(0, noise, n) + lobes
    if kind == "plane":
        xy = rng.uniform(-kw["size"], kw["size"], (n, 2))
        local = np.column_stack([xy, e + form * np.sin(xy[:, 0] / kw["size"] * 3)])
    elif kind == "line":
        z = rng.uniform(-kw["length"] / 2, kw["length"] / 2, n)
        local = np.column_stack([e, rng.normal(0, noise, n), z])
    elif kind == "circle":
        r = kw["r"] + e
        local = np.column_stack([r * np.cos(t), r * np.sin(t), rng.normal(0, noise, n)])
    elif kind == "sphere":
        lat = np.arcsin(rng.uniform(np.sin(np.radians(kw.get("min_lat_deg", -90))), 1, n))
        r = kw["r"] + e
        local = np.column_stack(
            [r * np.cos(lat) * np.cos(t), r * np.cos(lat) * np.sin(t), r * np.sin(lat)]
        )
    elif kind == "cylinder":
        r = kw["r"] + e
        z = rng.uniform(-kw["length"] / 2, kw["length"] / 2, n)
        local = np.column_stack([r * np.cos(t), r * np.sin(t), z])
    else:  # cone: the apex at the origin, the radius z tan(psi)
        z = rng.uniform(kw["z0"], kw["z1"], n)
        psi = np.radians(kw["half_angle_deg"])
        r = z * np.tan(psi) + e / np.cos(psi)
        local = np.column_stack([r * np.cos(t), r * np.sin(t), z])
    return local @ R.T + offset


CASES = [
    ("plane", "complete plane", dict(n=30, size=40.0)),
    ("plane", "narrow plane", dict(n=20, size=8.0)),
    ("line", "line", dict(n=20, length=60.0)),
    ("circle", "complete circle", dict(n=24, r=12.5)),
    ("circle", "90 deg arc", dict(n=16, r=40.0, arc_deg=90.0)),
    ("sphere", "complete sphere", dict(n=30, r=12.7)),
    ("sphere", "hemisphere", dict(n=25, r=25.0, min_lat_deg=0.0)),
    ("cylinder", "complete cylinder", dict(n=40, r=10.0, length=40.0)),
    ("cylinder", "120 deg cylinder", dict(n=40, r=30.0, length=20.0, arc_deg=120.0)),
    ("cone", "complete cone", dict(n=40, half_angle_deg=30.0, z0=10.0, z1=30.0)),
    ("cone", "180 deg cone", dict(n=40, half_angle_deg=15.0, z0=40.0, z1=60.0, arc_deg=180.0)),
]


def datasets():
    """[(kind, name, points (n, 3))] with their fixed seeds."""
    out = []
    for i, (kind, name, kw) in enumerate(CASES):
        rng = np.random.default_rng(1000 + i)
        offset = np.array([812.3, -1433.9, 2050.1]) + rng.uniform(-50, 50, 3)
        axis = rng.normal(size=3)
        out.append((kind, name, _make(kind, rng, offset=offset, axis=axis, **kw)))
    return out


# --- the independent solver (mpmath) ----------------------------------------------------


def _direction(mp, th, ph):
    return mp.matrix([mp.sin(th) * mp.cos(ph), mp.sin(th) * mp.sin(ph), mp.cos(th)])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(mp, q, u):
    return mp.matrix(
        [q[1] * u[2] - q[2] * u[1], q[2] * u[0] - q[0] * u[2], q[0] * u[1] - q[1] * u[0]]
    )


def _cross_norm(mp, q, u):
    return mp.norm(_cross(mp, q, u))


def _residuals(mp, kind, x, P, aux):
    """Residuals at global parameters ``x`` (mp numbers) for points ``P`` (mp vectors)."""
    if kind == "plane":
        u = _direction(mp, x[0], x[1])
        return [_dot(u, p) - x[2] for p in P]
    if kind == "line":
        u = _direction(mp, x[0], x[1])
        e1, e2, base = aux
        x0 = base + e1 * x[2] + e2 * x[3]
        out = []
        for p in P:
            q = p - x0
            w = q - u * _dot(q, u)
            out += [w[0], w[1], w[2]]
        return out
    if kind == "circle2":  # in-plane coordinates
        return [mp.sqrt((p[0] - x[0]) ** 2 + (p[1] - x[1]) ** 2) - x[2] for p in P]
    if kind == "sphere":
        c = mp.matrix(x[:3])
        return [mp.norm(p - c) - x[3] for p in P]
    if kind == "cylinder":
        u = _direction(mp, x[0], x[1])
        e1, e2, base = aux
        x0 = base + e1 * x[2] + e2 * x[3]
        return [_cross_norm(mp, p - x0, u) - x[4] for p in P]
    # cone: apex (3), direction (2), half angle
    u = _direction(mp, x[3], x[4])
    a = mp.matrix(x[:3])
    return [_cross_norm(mp, p - a, u) * mp.cos(x[5]) - _dot(p - a, u) * mp.sin(x[5]) for p in P]


def _gauss_newton(mp, kind, x, P, aux, max_iterations=60):
    x = [mp.mpf(v) for v in x]
    h = mp.mpf(10) ** (-DIGITS // 2)
    for _ in range(max_iterations):
        r = _residuals(mp, kind, x, P, aux)
        J = mp.matrix(len(r), len(x))
        for k in range(len(x)):
            xk = list(x)
            xk[k] += h
            rk = _residuals(mp, kind, xk, P, aux)
            for i in range(len(r)):
                J[i, k] = (rk[i] - r[i]) / h
        JtJ = J.T * J
        g = J.T * mp.matrix(r)
        step = mp.lu_solve(JtJ, -g)
        x = [x[k] + step[k] for k in range(len(x))]
        if max(abs(s) for s in step) < mp.mpf(10) ** -20:
            return x
    raise RuntimeError(f"the reference {kind} fit did not converge")


def _angles(u):
    u = np.asarray(u, float) / np.linalg.norm(u)
    return float(np.arccos(np.clip(u[2], -1, 1))), float(np.arctan2(u[1], u[0]))


def reference_lsq(mp, kind, p, start):
    """The certified least-squares solution near ``start`` (a float fit's Shape), as floats:
    point (the foot of the centroid on the axis, or the centre), axis, radius, half angle."""
    P = [mp.matrix([mp.mpf(float(v)) for v in row]) for row in p]
    n = len(P)
    cen = mp.matrix([sum(q[k] for q in P) / n for k in range(3)])
    ax = np.asarray(start.axis, float)
    if kind in ("plane", "circle"):
        th, ph = _angles(ax)
        x = _gauss_newton(mp, "plane", [th, ph, float(ax @ start.point)], P, None)
        u = _direction(mp, x[0], x[1])
        foot = cen - u * (_dot(u, cen) - x[2])
        if kind == "plane":
            return _floats(foot), _floats(u), None, None
        R = _basis(np.array(_floats(u)))
        e1 = mp.matrix([mp.mpf(float(v)) for v in R[:, 0]])
        e2 = mp.matrix([_cross(mp, u, e1)[k] for k in range(3)])
        Q = [mp.matrix([_dot(q - foot, e1), _dot(q - foot, e2), 0]) for q in P]
        c0 = np.asarray(start.point) - np.array(_floats(foot))
        y = _gauss_newton(mp, "circle2", [c0 @ R[:, 0], c0 @ R[:, 1], start.radius_mm], Q, None)
        centre = foot + e1 * y[0] + e2 * y[1]
        return _floats(centre), _floats(u), float(y[2]), None
    if kind == "sphere":
        x = _gauss_newton(mp, "sphere", [*start.point, start.radius_mm], P, None)
        return [float(v) for v in x[:3]], None, float(x[3]), None
    if kind in ("line", "cylinder"):
        R = _basis(ax)
        aux = (mp.matrix(R[:, 0].tolist()), mp.matrix(R[:, 1].tolist()),
               mp.matrix(np.asarray(start.point, float).tolist()))  # fmt: skip
        th, ph = _angles(ax)
        x0 = [th, ph, 0.0, 0.0] + ([start.radius_mm] if kind == "cylinder" else [])
        x = _gauss_newton(mp, kind, x0, P, aux)
        u = _direction(mp, x[0], x[1])
        point = aux[2] + aux[0] * x[2] + aux[1] * x[3]
        foot = point + u * _dot(cen - point, u)
        return _floats(foot), _floats(u), float(x[4]) if kind == "cylinder" else None, None
    th, ph = _angles(ax)
    x = _gauss_newton(mp, "cone", [*start.apex, th, ph, start.half_angle], P, None)
    u = _direction(mp, x[3], x[4])
    return [float(v) for v in x[:3]], _floats(u), None, float(x[5])


def _floats(v):
    return [float(v[k]) for k in range(3)]


def exact_min_width(mp, p):
    """Minimum-zone flatness: the smallest width over the hull's facet-vertex and
    edge-edge antipodal pairs (exact for a 3-D point set), at 50 digits."""
    from scipy.spatial import ConvexHull

    c = p.mean(axis=0)
    hull = ConvexHull(p - c)
    P = [mp.matrix([mp.mpf(float(v)) for v in row]) for row in p]
    verts = sorted(set(hull.vertices.tolist()))
    normals = []
    for s in hull.simplices:
        a, b, d = (P[i] for i in s)
        normals.append(_cross(mp, b - a, d - a))
    edges = sorted({tuple(sorted(e)) for s in hull.simplices for e in combinations(s, 2)})
    for (i, j), (k, m) in combinations(edges, 2):
        nrm = _cross(mp, P[j] - P[i], P[m] - P[k])
        if mp.norm(nrm) > mp.mpf(10) ** -20:
            normals.append(nrm)
    best = None
    for nrm in normals:
        u = nrm / mp.norm(nrm)
        h = [_dot(u, P[i]) for i in verts]
        w = max(h) - min(h)
        best = w if best is None or w < best else best
    return float(best)


def exact_roundness(mp, q):
    """Minimum-zone roundness of 2-D points (their candidate centres enumerated), 50 digits."""
    Q = [(mp.mpf(float(a)), mp.mpf(float(b))) for a, b in q]
    cands = []
    for (ax, ay), (bx, by), (cx, cy) in combinations(Q, 3):
        det = 4 * ((bx - ax) * (cy - ay) - (by - ay) * (cx - ax))
        if abs(det) > mp.mpf(10) ** -20:
            r1 = bx**2 + by**2 - ax**2 - ay**2
            r2 = cx**2 + cy**2 - ax**2 - ay**2
            cands.append(((r1 * 2 * (cy - ay) - r2 * 2 * (by - ay)) / det,
                          (2 * (bx - ax) * r2 - 2 * (cx - ax) * r1) / det))  # fmt: skip
    for (a, b), (c, d) in combinations(list(combinations(Q, 2)), 2):
        m11, m12 = 2 * (b[0] - a[0]), 2 * (b[1] - a[1])
        m21, m22 = 2 * (d[0] - c[0]), 2 * (d[1] - c[1])
        det = m11 * m22 - m12 * m21
        if abs(det) > mp.mpf(10) ** -20:
            r1 = b[0] ** 2 + b[1] ** 2 - a[0] ** 2 - a[1] ** 2
            r2 = d[0] ** 2 + d[1] ** 2 - c[0] ** 2 - c[1] ** 2
            cands.append(((r1 * m22 - r2 * m12) / det, (m11 * r2 - m21 * r1) / det))
    best = None
    for cx, cy in cands:
        d = [mp.sqrt((x - cx) ** 2 + (y - cy) ** 2) for x, y in Q]
        w = max(d) - min(d)
        best = w if best is None or w < best else best
    return float(best)


def main() -> None:
    import mpmath

    from probescan.geometry.features import fit_shape
    from probescan.geometry.features.shape import basis

    mpmath.mp.dps = DIGITS
    records = []
    for kind, name, p in datasets():
        start = fit_shape(kind, p).shape
        point, axis, radius, half_angle = reference_lsq(mpmath.mp, kind, p, start)
        rec = {"kind": kind, "name": name, "points": p.tolist(),
               "lsq": {"point": point, "axis": axis, "radius_mm": radius,
                       "half_angle": half_angle}}  # fmt: skip
        if kind == "plane":
            rec["minimum_zone_form_mm"] = exact_min_width(mpmath.mp, p)
        if kind == "circle":
            R = basis(np.array(axis))
            q = (p - np.array(point)) @ R[:, :2]
            rec["minimum_zone_form_mm"] = exact_roundness(mpmath.mp, q)
        records.append(rec)
        print(f"{name}: done")
    doc = {"format": "probescan.feature_reference", "version": 1, "units": "mm, rad",
           "solver": __doc__.split("\n\n")[1].replace("\n", " "), "datasets": records}  # fmt: skip
    OUT.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
