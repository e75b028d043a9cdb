"""Probed points against the scanned cloud: local fits of the scan around each point.

Against the cloud (:func:`deviations_from_cloud`): around each probed point the scan's
points within a radius are fitted by a plane or a quadric surface; the signed distance is
measured along the fitted normal, oriented towards the scanner (positive: the probed point
lies on the scanner's side of the scanned surface, outside the material). Where the scan
has too few points near a probed point (a hidden surface) the distance is NaN and the
status says why. A point at the edge of a gap in the scan (its neighbours all on one side:
an angular gap of more than 180 degrees around it in the tangent plane) would be measured
by extrapolating the fit, which a quadric does badly (0.025 mm RMS on a 50 mm sphere with
0.01 mm noise, against 0.002 mm when surrounded); for the quadric the radius is widened
(``WIDENING_FACTORS``) until the neighbours surround the point, and where they never do
the distance is measured from the first widened neighbourhood (twice the support, half the
relative extrapolation: on the demo's seed-0 quick scan the nine seen points at the scan's
edge were off the true surface's distance by 0.033 mm RMS, 0.093 at worst, with the 3 mm
quadric, by 0.006 and 0.009 with the 6 mm one) and its status says it was extrapolated.
Where the surface turns too fast for that (a point about 1 mm beyond the scan's edge near
the blade's rim), the extrapolation fails without a sign in the fit's residual: the
quick demo's scans at seeds 1 and 2 put three such points 0.12-0.23 mm off a scan that was
itself within 0.005 mm of the truth there. The quadrics of the two widened neighbourhoods
then disagree (by 0.057-0.071 mm at those three points, against at most 0.038 mm at the 20
other extrapolated points at noise 1, whose distances were right to 0.040 mm): beyond
:data:`MAX_EXTRAPOLATION_SPREAD_MM` the point is not measured and its status gives the
spread.
A plane is not widened (its curvature bias grows with the radius squared); its status
says the same.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from probescan.errors import InputError
from probescan.inspection._points import checked_points, frozen

SURFACE_MODELS = ("plane", "quadric")
RADIUS_MM = 3.0
MIN_NEIGHBOURS = 15
WIDENING_FACTORS = (2.0, 3.0)
"""The neighbourhoods (times ``radius_mm``) tried in turn to surround a point at a gap."""
MAX_EXTRAPOLATION_SPREAD_MM = 0.05
"""A point the widened neighbourhoods never surround is measured by extrapolating the
first one's quadric; when the two widened quadrics put it further apart than this, the
surface does not follow a quadric out to the point and it is not measured (module doc)."""
_MIN_QUADRIC = 10





@dataclass(frozen=True, eq=False)
class CloudDeviation:
    """Probed points against local fits of the scanned cloud.

    Parameters
    ----------
    distance_mm : ndarray of shape (N,), float64, mm
        Signed distance along the fitted normal (positive towards the scanner); NaN where
        no surface was fitted.
    normal_world : ndarray of shape (N, 3)
        The fitted surface's unit normal at the point, towards the scanner; NaN where none.
    n_neighbours : ndarray of shape (N,), int
        Scan points within the radius the fit used.
    fit_rms_mm : ndarray of shape (N,), float64, mm
        RMS residual of the local fit; NaN where none.
    fit_radius_mm : ndarray of shape (N,), float64, mm
        The neighbourhood's radius: ``radius_mm``, or wider where the scan has a gap next to
        the point (module doc); NaN where no surface was fitted.
    status : tuple of str
        ``"ok"``, or why there is no distance (``"no scan: 3 points within 3 mm"``), or
        ``"one-sided scan: extrapolated"`` where no neighbourhood up to
        ``max(WIDENING_FACTORS) * radius_mm`` surrounds the point (distance measured from the
        first widened one, less sure), or ``"one-sided scan: the 6 and 9 mm fits disagree
        by 0.071 mm (not measured)"`` where those extrapolations part (no distance).
    model : str
        ``"plane"`` or ``"quadric"``.
    radius_mm : float
    """

    distance_mm: np.ndarray
    normal_world: np.ndarray
    n_neighbours: np.ndarray
    fit_rms_mm: np.ndarray
    fit_radius_mm: np.ndarray
    status: tuple[str, ...]
    model: str
    radius_mm: float


def _largest_angular_gap(nb: np.ndarray, p: np.ndarray) -> float:
    """Largest empty angle around p among its neighbours, in their tangent plane, rad.

    Parameters
    ----------
    nb : ndarray of shape (K, 3), mm
        The neighbours (K >= 3).
    p : ndarray of shape (3,), mm

    Returns
    -------
    float
        In [0, 2 pi]: below pi the neighbours surround p, above it they lie on one side.
    """
    c = nb.mean(axis=0)
    _, _, vt = np.linalg.svd(nb - c, full_matrices=False)
    rel = nb - p
    angles = np.sort(np.arctan2(rel @ vt[1], rel @ vt[0]))
    return float(np.max(np.diff(np.append(angles, angles[0] + 2 * np.pi))))


def _local_fit(
    nb: np.ndarray, p: np.ndarray, towards: np.ndarray, model: str
) -> tuple[float, np.ndarray, float]:
    """Signed distance, normal and fit rms of point p to the surface of neighbours nb."""
    c = nb.mean(axis=0)
    _, s, vt = np.linalg.svd(nb - c, full_matrices=False)
    n = vt[2]
    if n @ (towards - c) < 0:
        n = -n
    u, v = vt[0], vt[1]
    if model == "plane":
        r = (nb - c) @ n
        return float((p - c) @ n), n, float(np.sqrt(np.mean(r**2)))
    # quadric height field over the tangent plane: w = h(x, y)
    x, y, w = (nb - c) @ u, (nb - c) @ v, (nb - c) @ n
    A = np.column_stack([x * x, x * y, y * y, x, y, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(A, w, rcond=None)
    r = w - A @ coef
    px, py, pw = (p - c) @ u, (p - c) @ v, (p - c) @ n
    a, b, cc, d, e, f = coef
    h = a * px * px + b * px * py + cc * py * py + d * px + e * py + f
    hx, hy = 2 * a * px + b * py + d, b * px + 2 * cc * py + e
    g = np.sqrt(1.0 + hx * hx + hy * hy)
    normal = (n - hx * u - hy * v) / g
    return float((pw - h) / g), normal, float(np.sqrt(np.mean(r**2)))


def deviations_from_cloud(
    p_world: np.ndarray,
    cloud_world: np.ndarray,
    *,
    radius_mm: float = RADIUS_MM,
    model: str = "plane",
    min_neighbours: int = MIN_NEIGHBOURS,
    viewpoint_world: np.ndarray | None = None,
    max_spread_mm: float = MAX_EXTRAPOLATION_SPREAD_MM,
) -> CloudDeviation:
    """Signed distances of probed points to local fits of the scanned surface.

    Parameters
    ----------
    p_world : ndarray of shape (N, 3), float64, mm
        Probed points (surface contact points).
    cloud_world : ndarray of shape (K, 3), float64, mm
        The scanned cloud, same frame.
    radius_mm : float
        Neighbourhood of each point.
    model : str
        ``"plane"`` (flat within the radius) or ``"quadric"`` (curved surfaces: a
        second-order height field over the local tangent plane).
    min_neighbours : int
        Fewer scan points within the radius: no distance (``status`` says so).
    viewpoint_world : ndarray of shape (3,), optional
        Where the scanner looks from; default the world origin (the left camera).
    max_spread_mm : float
        A quadric extrapolated to a point beyond the scan's edge is kept only when the
        smallest and largest widened neighbourhoods' fits put the point within this of
        each other (:data:`MAX_EXTRAPOLATION_SPREAD_MM`).

    Returns
    -------
    CloudDeviation
    """
    p = checked_points(p_world, "p_world")
    cloud = checked_points(cloud_world, "cloud_world")
    if model not in SURFACE_MODELS:
        raise InputError("model", f"must be one of {SURFACE_MODELS}, got {model!r}")
    if model == "quadric":
        min_neighbours = max(min_neighbours, _MIN_QUADRIC)
    towards = np.zeros(3) if viewpoint_world is None else np.asarray(viewpoint_world, float)
    tree = cKDTree(cloud)
    n = p.shape[0]
    dist = np.full(n, np.nan)
    normal = np.full((n, 3), np.nan)
    count = np.zeros(n, dtype=np.int64)
    rms = np.full(n, np.nan)
    fit_radius = np.full(n, np.nan)
    status = []
    for i, idx in enumerate(tree.query_ball_point(p, radius_mm)):
        count[i] = len(idx)
        if len(idx) < min_neighbours:
            status.append(f"no scan: {len(idx)} points within {radius_mm:g} mm")
            continue
        radius, state = radius_mm, "ok"
        if _largest_angular_gap(cloud[idx], p[i]) > np.pi:
            state = "one-sided scan: extrapolated"
        if state != "ok" and model == "quadric":
            widened = [
                (tree.query_ball_point(p[i], f * radius_mm), f * radius_mm)
                for f in WIDENING_FACTORS
            ]
            around = [w for w in widened if _largest_angular_gap(cloud[w[0]], p[i]) <= np.pi]
            # never surrounded: the first widening still halves the relative extrapolation
            (idx, radius), state = (around[0], "ok") if around else (widened[0], state)
        count[i] = len(idx)
        d, nrm, r = _local_fit(cloud[idx], p[i], towards, model)
        if state != "ok" and model == "quadric":
            # the widest neighbourhood's extrapolation must agree with the one kept
            spread = abs(d - _local_fit(cloud[widened[-1][0]], p[i], towards, model)[0])
            if spread > max_spread_mm:
                status.append(
                    f"one-sided scan: the {radius:g} and {widened[-1][1]:g} mm fits disagree "
                    f"by {spread:.3f} mm (not measured)"
                )
                continue
        dist[i], normal[i], rms[i], fit_radius[i] = d, nrm, r, radius
        status.append(state)
    return CloudDeviation(
        distance_mm=frozen(dist),
        normal_world=frozen(normal),
        n_neighbours=frozen(count),
        fit_rms_mm=frozen(rms),
        fit_radius_mm=frozen(fit_radius),
        status=tuple(status),
        model=model,
        radius_mm=float(radius_mm),
    )
