"""Probed points against the scanned cloud and against a nominal mesh.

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

Against a mesh (:func:`deviations_from_mesh`): the exact closest point on the triangles,
signed by the triangle's normal (positive outside for a consistently wound mesh). When the
mesh is not in the world frame, :func:`align_mesh` finds ``T_world_mesh`` by point-to-plane
ICP of points (the scanned cloud, the probed points or both) onto it.

:func:`summarize` gives count, mean, standard deviation and largest magnitude;
:func:`inspect_points` puts it together, one :class:`ProbedPoint` per point.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from probescan.errors import EstimationError, InputError
from probescan.geometry.transform import RigidTransform
from probescan.probe.measure import TipMeasurement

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
_CANDIDATES = 16


def _points(p: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim == 1 and p.shape == (3,):
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(name, f"expected points of shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(name, "contains non-finite points")
    return p


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# --- against the scanned cloud --------------------------------------------------------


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
    p = _points(p_world, "p_world")
    cloud = _points(cloud_world, "cloud_world")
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
        distance_mm=_frozen(dist),
        normal_world=_frozen(normal),
        n_neighbours=_frozen(count),
        fit_rms_mm=_frozen(rms),
        fit_radius_mm=_frozen(fit_radius),
        status=tuple(status),
        model=model,
        radius_mm=float(radius_mm),
    )


# --- against a mesh ---------------------------------------------------------------------


def _closest_on_triangles(p, a, b, c) -> np.ndarray:
    """Closest points (..., 3) on triangles (a, b, c) to points p (Ericson's regions)."""

    def dot(x, y):
        return np.einsum("...i,...i->...", x, y)

    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        out = a + ab * (vb / denom)[..., None] + ac * (vc / denom)[..., None]
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        t_ac = d2 / (d2 - d6)
        t_ab = d1 / (d1 - d3)
    # Later assignments take precedence, in the reverse of Ericson's order of tests.
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + (c - b) * t_bc[..., None]),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + ac * t_ac[..., None]),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + ab * t_ab[..., None]),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    ]
    for mask, value in regions:
        out = np.where(mask[..., None], value, out)
    return out


@dataclass(frozen=True, eq=False)
class MeshIndex:
    """A mesh prepared for closest-point queries (built once, queried many times).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        In its own frame (``mesh``).
    """

    mesh: trimesh.Trimesh

    def __post_init__(self) -> None:
        m = self.mesh
        if len(m.faces) == 0:
            raise InputError("mesh", "has no triangles")
        tri = np.asarray(m.triangles, dtype=np.float64)
        centroid = tri.mean(axis=1)
        # Seeds: each triangle's centroid, a point near each corner, and area samples; the
        # triangles of the nearest seeds are the candidates of the exact search.
        corners = tri + 0.05 * (centroid[:, None, :] - tri)
        n_area = int(min(max(4 * len(m.faces), 20000), 400000))
        area_pts, area_faces = trimesh.sample.sample_surface(m, n_area, seed=0)
        seeds = np.concatenate([centroid, corners.reshape(-1, 3), area_pts])
        seed_face = np.concatenate(
            [np.arange(len(tri)), np.repeat(np.arange(len(tri)), 3), area_faces]
        )
        object.__setattr__(self, "_tri", tri)
        object.__setattr__(self, "_normals", np.asarray(m.face_normals, dtype=np.float64))
        object.__setattr__(self, "_tree", cKDTree(seeds))
        object.__setattr__(self, "_seed_face", seed_face)

    def closest(self, p_mesh: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest points (N, 3), their triangles (N,) and signed distances (N,), mesh frame."""
        k = min(_CANDIDATES, self._tree.n)
        _, seed = self._tree.query(p_mesh, k=k)
        seed = np.atleast_2d(seed)
        cand = self._seed_face[seed]  # (N, k)
        tri = self._tri[cand]  # (N, k, 3, 3)
        q = _closest_on_triangles(p_mesh[:, None, :], tri[:, :, 0], tri[:, :, 1], tri[:, :, 2])
        d2 = np.sum((q - p_mesh[:, None, :]) ** 2, axis=2)
        best = np.argmin(d2, axis=1)
        rows = np.arange(len(p_mesh))
        foot = q[rows, best]
        face = cand[rows, best]
        sign = np.sign(np.einsum("ij,ij->i", p_mesh - foot, self._normals[face]))
        sign[sign == 0] = 1.0
        return foot, face, sign * np.sqrt(d2[rows, best])

    def nearest_face(self, p_mesh: np.ndarray) -> np.ndarray:
        """The triangle (N,) of the nearest seed of each point: cheap, near the true one."""
        _, seed = self._tree.query(p_mesh, k=1)
        return self._seed_face[seed]

    def face_normals(self, face: np.ndarray) -> np.ndarray:
        return self._normals[face]

    def plane_distance(self, p_mesh: np.ndarray, face: np.ndarray) -> np.ndarray:
        """Signed distances (N,) of points to the planes of their triangles."""
        return np.einsum("ij,ij->i", p_mesh - self._tri[face, 0], self._normals[face])


@dataclass(frozen=True, eq=False)
class MeshDeviation:
    """Probed points against a mesh.

    Parameters
    ----------
    distance_mm : ndarray of shape (N,), float64, mm
        Signed distance to the closest point of the mesh (positive on the side the
        closest triangle's normal points to: outside).
    foot_world : ndarray of shape (N, 3), mm
        The closest points, world frame.
    normal_world : ndarray of shape (N, 3)
        The closest triangles' normals, world frame.
    triangle : ndarray of shape (N,), int
    """

    distance_mm: np.ndarray
    foot_world: np.ndarray
    normal_world: np.ndarray
    triangle: np.ndarray


def deviations_from_mesh(
    p_world: np.ndarray,
    mesh: trimesh.Trimesh | MeshIndex,
    *,
    T_world_mesh: RigidTransform | None = None,
) -> MeshDeviation:
    """Signed distances of points to a mesh (exact closest points on its triangles).

    Parameters
    ----------
    p_world : ndarray of shape (N, 3), mm
    mesh : trimesh.Trimesh or MeshIndex
        The nominal surface, in mm.
    T_world_mesh : RigidTransform, optional
        Where the mesh lies in the world (from :func:`align_mesh`); identity by default.

    Returns
    -------
    MeshDeviation
    """
    p = _points(p_world, "p_world")
    index = mesh if isinstance(mesh, MeshIndex) else MeshIndex(mesh)
    T = T_world_mesh or RigidTransform.identity("world", "mesh")
    if (T.dst, T.src) != ("world", "mesh"):
        raise InputError("T_world_mesh", f"expected T_world_mesh, got {T.name}")
    foot, face, d = index.closest(T.inverse().apply(p))
    return MeshDeviation(
        distance_mm=_frozen(d),
        foot_world=_frozen(T.apply(foot)),
        normal_world=_frozen(T.rotate(index.face_normals(face))),
        triangle=_frozen(face),
    )


@dataclass(frozen=True, eq=False)
class MeshAlignment:
    """The best-fit pose of a mesh onto points.

    Parameters
    ----------
    T_world_mesh : RigidTransform
    residuals_mm : ndarray of shape (N,), mm
        Signed point-to-mesh distances of the points used, after alignment.
    inliers : ndarray of shape (N,), bool
        Points kept in the last iteration (within 3 robust sigmas).
    rms_mm : float
        RMS of the inliers' residuals.
    n_iterations : int
    cov_rt : ndarray of shape (6, 6)
        First-order covariance of the last step's small motion (rotation in rad about the
        points' centre, then translation in mm, mesh frame), from the residual variance.
    """

    T_world_mesh: RigidTransform
    residuals_mm: np.ndarray
    inliers: np.ndarray
    rms_mm: float
    n_iterations: int
    cov_rt: np.ndarray

    @property
    def translation_std_mm(self) -> float:
        """Standard deviation of the translation along its worst direction, mm: large when
        the points leave the mesh free to slide (faces that share a direction)."""
        return float(np.sqrt(np.linalg.eigvalsh(self.cov_rt[3:, 3:])[-1]))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def align_mesh(
    mesh: trimesh.Trimesh | MeshIndex,
    p_world: np.ndarray,
    *,
    T_init: RigidTransform | None = None,
    max_iterations: int = 50,
    tolerance_mm: float = 1e-6,
    max_points: int = 5000,
    rng: int = 0,
) -> MeshAlignment:
    """``T_world_mesh`` that best fits the mesh to points, by point-to-plane ICP.

    Each iteration pairs every point with the plane of the triangle nearest to it (through
    a k-d tree of points seeded on the surface), leaves out points farther than 3 robust
    sigmas (1.4826 MAD) of the signed distances, and solves the linearised point-to-plane
    least squares for a small motion; it stops when the motion moves no point by more than
    ``tolerance_mm``. The residuals reported are exact point-to-mesh distances.

    Parameters
    ----------
    mesh : trimesh.Trimesh or MeshIndex
    p_world : ndarray of shape (N, 3), mm
        The points the mesh is fitted to (scan cloud and/or probed points), at least 6,
        spread over the part so that they fix all six degrees of freedom.
    T_init : RigidTransform, optional
        Starting ``T_world_mesh`` (a rough alignment); identity by default. ICP converges
        to the nearest minimum: the start must be within a fraction of the part's size.
    max_iterations : int
    tolerance_mm : float
    max_points : int
        A random subset of at most this many points is used.
    rng : int
        Seed of the subset.

    Returns
    -------
    MeshAlignment

    Raises
    ------
    EstimationError
        Too few points, or points that do not fix the pose (a plane slides on a plane).
    """
    p = _points(p_world, "p_world")
    if p.shape[0] < 6:
        raise EstimationError(f"a mesh alignment needs at least 6 points, got {p.shape[0]}")
    if p.shape[0] > max_points:
        p = p[np.random.default_rng(rng).choice(p.shape[0], max_points, replace=False)]
    index = mesh if isinstance(mesh, MeshIndex) else MeshIndex(mesh)
    T = T_init or RigidTransform.identity("world", "mesh")
    T_mesh_world = T.inverse()
    keep = np.ones(p.shape[0], dtype=bool)
    extent = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    n_iterations = 0
    cov = np.full((6, 6), np.nan)
    for n_iterations in range(1, max_iterations + 1):  # noqa: B007 (reported)
        q = T_mesh_world.apply(p)
        face = index.nearest_face(q)
        d = index.plane_distance(q, face)
        sigma = 1.4826 * float(np.median(np.abs(d - np.median(d))))
        keep = np.abs(d - np.median(d)) <= max(3.0 * sigma, 1e-9)
        n = index.face_normals(face)[keep]
        centre = q[keep].mean(axis=0)  # turn about the points' centre: better conditioned
        qk = q[keep] - centre
        r = d[keep]
        A = np.hstack([np.cross(qk, n), n])
        s = np.linalg.svd(A, compute_uv=False)
        if s[-1] <= 1e-9 * s[0]:
            raise EstimationError(
                "the points do not fix the mesh's pose (they slide along it: condition "
                f"number {s[0] / max(s[-1], 1e-300):.2g}); use points on several faces"
            )
        x = np.linalg.lstsq(A, -r, rcond=None)[0]
        res = A @ x + r
        cov = float(res @ res) / max(len(r) - 6, 1) * np.linalg.inv(A.T @ A)
        turn = RigidTransform.from_rt(x, "mesh", "mesh")
        step = RigidTransform(turn.R, centre - turn.R @ centre + turn.t, "mesh", "mesh")
        T_mesh_world = step @ T_mesh_world
        if np.linalg.norm(x[:3]) * extent + np.linalg.norm(x[3:]) < tolerance_mm:
            break
    _, _, d = index.closest(T_mesh_world.apply(p))
    return MeshAlignment(
        T_world_mesh=T_mesh_world.inverse(),
        residuals_mm=_frozen(d),
        inliers=_frozen(keep),
        rms_mm=float(np.sqrt(np.mean(d[keep] ** 2))),
        n_iterations=n_iterations,
        cov_rt=_frozen(cov),
    )


# --- summaries and the per-point record ------------------------------------------------


@dataclass(frozen=True)
class DeviationSummary:
    """Statistics of signed distances (NaN entries counted as missing).

    Attributes
    ----------
    count : int
        Points with a distance.
    n_missing : int
        Points without one.
    mean_mm, std_mm, rms_mm, mean_abs_mm, max_abs_mm : float, mm
        NaN when ``count`` is 0; ``std_mm`` is the sample standard deviation (NaN for one
        point).
    """

    count: int
    n_missing: int
    mean_mm: float
    std_mm: float
    rms_mm: float
    mean_abs_mm: float
    max_abs_mm: float


def summarize(distance_mm: np.ndarray) -> DeviationSummary:
    """Count, mean, standard deviation, RMS, mean and largest magnitude of distances."""
    d = np.asarray(distance_mm, dtype=np.float64).reshape(-1)
    ok = d[np.isfinite(d)]
    n = int(ok.size)
    if n == 0:
        nan = float("nan")
        return DeviationSummary(0, int(d.size), nan, nan, nan, nan, nan)
    return DeviationSummary(
        count=n,
        n_missing=int(d.size - n),
        mean_mm=float(ok.mean()),
        std_mm=float(ok.std(ddof=1)) if n > 1 else float("nan"),
        rms_mm=float(np.sqrt(np.mean(ok**2))),
        mean_abs_mm=float(np.mean(np.abs(ok))),
        max_abs_mm=float(np.max(np.abs(ok))),
    )


@dataclass(frozen=True, eq=False)
class ProbedPoint:
    """One probed point and how it compares (a row of ``probe_points.csv``).

    Attributes
    ----------
    point_id : int
    p_world : ndarray of shape (3,), mm
    std_mm : float
        The tip's predicted 3-D standard deviation.
    face_ids : tuple of int
        Flag faces that gave the pose.
    distance_scan_mm : float
        Signed distance to the scanned surface (NaN where the scan does not reach).
    distance_mesh_mm : float
        Signed distance to the nominal mesh (NaN without a mesh).
    status : str
        ``"ok"``, or what is missing or wrong.
    """

    point_id: int
    p_world: np.ndarray
    std_mm: float
    face_ids: tuple[int, ...]
    distance_scan_mm: float
    distance_mesh_mm: float
    status: str


@dataclass(frozen=True, eq=False)
class Inspection:
    """Probed points compared with the scan and/or the nominal mesh.

    Attributes
    ----------
    points : tuple of ProbedPoint
    scan : DeviationSummary or None
        None without a scan.
    mesh : DeviationSummary or None
        None without a mesh.
    cloud : CloudDeviation or None
    mesh_deviation : MeshDeviation or None
    alignment : MeshAlignment or None
        Where the mesh was aligned (None when given in the world frame).
    """

    points: tuple[ProbedPoint, ...]
    scan: DeviationSummary | None
    mesh: DeviationSummary | None
    cloud: CloudDeviation | None
    mesh_deviation: MeshDeviation | None
    alignment: MeshAlignment | None


def inspect_points(
    p_world: np.ndarray,
    *,
    std_mm: Sequence[float] | None = None,
    face_ids: Sequence[tuple[int, ...]] | None = None,
    point_ids: Sequence[int] | None = None,
    cloud_world: np.ndarray | None = None,
    mesh: trimesh.Trimesh | MeshIndex | None = None,
    T_world_mesh: RigidTransform | MeshAlignment | None = None,
    radius_mm: float = RADIUS_MM,
    model: str = "plane",
    min_neighbours: int = MIN_NEIGHBOURS,
    viewpoint_world: np.ndarray | None = None,
) -> Inspection:
    """Probed points against the scan (local fits) and/or the mesh, with summaries.

    Parameters
    ----------
    p_world : ndarray of shape (N, 3), mm
        Probed surface points (a ball tip already compensated).
    std_mm, face_ids, point_ids : sequences of length N, optional
        Carried into the per-point records (default NaN, (), 1..N).
    cloud_world : ndarray of shape (K, 3), optional
        The scanned cloud.
    mesh : trimesh.Trimesh or MeshIndex, optional
        The nominal surface.
    T_world_mesh : RigidTransform or MeshAlignment, optional
        The mesh's pose; identity by default (a MeshAlignment is recorded in the result).
    radius_mm, model, min_neighbours, viewpoint_world : see :func:`deviations_from_cloud`.

    Returns
    -------
    Inspection
    """
    p = _points(p_world, "p_world")
    n = p.shape[0]
    std = np.full(n, np.nan) if std_mm is None else np.asarray(std_mm, dtype=np.float64)
    faces = [()] * n if face_ids is None else [tuple(f) for f in face_ids]
    ids = list(range(1, n + 1)) if point_ids is None else [int(i) for i in point_ids]
    if not (len(std) == len(faces) == len(ids) == n):
        raise InputError("inspect_points", f"std_mm, face_ids and point_ids must have {n} entries")
    cloud = None
    if cloud_world is not None:
        cloud = deviations_from_cloud(
            p,
            cloud_world,
            radius_mm=radius_mm,
            model=model,
            min_neighbours=min_neighbours,
            viewpoint_world=viewpoint_world,
        )
    alignment = T_world_mesh if isinstance(T_world_mesh, MeshAlignment) else None
    T = alignment.T_world_mesh if alignment is not None else T_world_mesh
    mesh_dev = None if mesh is None else deviations_from_mesh(p, mesh, T_world_mesh=T)
    d_scan = cloud.distance_mm if cloud is not None else np.full(n, np.nan)
    d_mesh = mesh_dev.distance_mm if mesh_dev is not None else np.full(n, np.nan)
    points = []
    for i in range(n):
        status = "ok" if cloud is None else cloud.status[i]
        points.append(
            ProbedPoint(
                ids[i], _frozen(p[i].copy()), float(std[i]), faces[i],
                float(d_scan[i]), float(d_mesh[i]), status,
            )
        )  # fmt: skip
    return Inspection(
        points=tuple(points),
        scan=summarize(d_scan) if cloud is not None else None,
        mesh=summarize(d_mesh) if mesh_dev is not None else None,
        cloud=cloud,
        mesh_deviation=mesh_dev,
        alignment=alignment,
    )


def inspect_measurements(measurements: Sequence[TipMeasurement], **kwargs) -> Inspection:
    """:func:`inspect_points` of accepted sharp-tip measurements (ids count from 1).

    Raises
    ------
    InputError
        A ball-tip measurement (compensate it first with the surface normal:
        :func:`probescan.probe.measure.ball_contact_point`), or none accepted.
    """
    if any(m.tip.kind != "sharp" for m in measurements):
        raise InputError(
            "measurements", "ball-tip centres: compensate them along the surface normal first"
        )
    kept = [(i + 1, m) for i, m in enumerate(measurements) if m.accepted]
    if not kept:
        raise InputError("measurements", "no accepted measurement to inspect")
    return inspect_points(
        np.stack([m.p_world for _, m in kept]),
        std_mm=[m.std_mm for _, m in kept],
        face_ids=[m.face_ids for _, m in kept],
        point_ids=[i for i, _ in kept],
        **kwargs,
    )
