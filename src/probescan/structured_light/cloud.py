"""Point clouds: the record, outlier removal, and the noise measure of docs/reconstruction.md.

Two families of filters. A cloud made by the scanner is *organised*: every point comes
from one cell of a grid (a left pixel, or a projector pixel for pure Gray codes), and
neighbouring cells are neighbouring surface points unless a depth edge lies between
them. :func:`grid_outliers` uses that grid (a few vectorised passes and one OpenCV
connected-components call: fast enough for millions of points); it needs a grid whose
cells are mostly filled, which a left pixel grid is and a projector grid seen at about
one camera pixel per projector pixel is not (there most codes lack a decoded grid
neighbour). :func:`spacing_outliers` finds neighbours in 3-D with a k-d tree
(:class:`scipy.spatial.cKDTree`) and scales its links to the local point spacing, so it
works at any sampling; :func:`statistical_outliers` and :func:`small_clusters` are the
classic k-d tree filters.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from probescan.errors import EstimationError, InputError

_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True, eq=False)
class PointCloud:
    """Points with an intensity and a quality each.

    Attributes
    ----------
    p : ndarray of shape (N, 3), float64, mm
        Points in ``frame`` (the left camera's frame, the scanner's world).
    intensity : ndarray of shape (N,), float32, grey levels
        The left camera's brightness of the point (white frame or mean).
    quality : ndarray of shape (N,), float32, in [0, 1]
        Trust in the point (docs/reconstruction.md: from the fringe modulation of both
        cameras and the reprojection residual); 1 is best.
    grid_index : ndarray of shape (N,), int64
        Flat index of each point's cell in ``grid_shape`` (see ``Matches.grid_index``).
    grid_shape : tuple of int
        (rows, columns) of that grid.
    frame : str
    """

    p: np.ndarray
    intensity: np.ndarray
    quality: np.ndarray
    grid_index: np.ndarray
    grid_shape: tuple[int, int]
    frame: str = "cam_left"

    def __len__(self) -> int:
        return int(self.p.shape[0])

    def subset(self, keep: np.ndarray) -> PointCloud:
        """The points selected by a boolean mask or an index array."""
        keep = np.asarray(keep)
        rows = np.flatnonzero(keep) if keep.dtype == bool else keep  # take: 4x faster
        return PointCloud(
            np.take(self.p, rows, axis=0),
            self.intensity[keep],
            self.quality[keep],
            self.grid_index[keep],
            self.grid_shape,
            self.frame,
        )


# ----------------------------------------------------------------------------- organised
def grid_outliers(
    p: np.ndarray,
    grid_index: np.ndarray,
    grid_shape: tuple[int, int],
    *,
    max_ratio: float = 8.0,
    min_neighbours: int = 2,
    min_cluster_points: int = 100,
) -> tuple[np.ndarray, np.ndarray]:
    """Outliers of an organised cloud: points far from their grid neighbours, small islands.

    Two grid neighbours (of the 4 beside a cell) are *linked* when their distance,
    divided by their mean depth ``z``, is at most ``max_ratio`` times the median of that
    ratio over the neighbour pairs of the cloud. The median is the typical point spacing
    per unit depth (the angle of one grid cell, stretched by the surface's typical
    slant), so the test follows the sampling wherever the surface is.

    - **Neighbour test** (the statistical filter): a point with fewer than
      ``min_neighbours`` linked neighbours is an outlier; a spike or a lone point off
      the surface has none, a point on a depth edge keeps the neighbours on its side.
    - **Small clusters**: the points that pass, connected through their links, form
      clusters; clusters of fewer than ``min_cluster_points`` points are
      islands of wrong matches and are removed.

    Parameters
    ----------
    p : ndarray of shape (N, 3), float64, mm
    grid_index : ndarray of shape (N,), int64
        Distinct flat indices into ``grid_shape``.
    grid_shape : tuple of int
    max_ratio, min_neighbours, min_cluster_points : see above

    Returns
    -------
    isolated : ndarray of shape (N,), bool
        Failed the neighbour test.
    small : ndarray of shape (N,), bool
        Passed it but lie in a small cluster.
    """
    n = len(grid_index)
    rows, cols = grid_shape
    if n == 0:
        return np.zeros(0, bool), np.zeros(0, bool)
    # the cloud as images of x, y, z (NaN where no point), float32: 1e-7 of the depth
    images = []
    for k in range(3):
        image = np.full(rows * cols, np.nan, np.float32)
        image[grid_index] = p[:, k]
        images.append(image.reshape(rows, cols))
    exists = np.isfinite(images[2])

    def ratio2(dr: int, dc: int) -> np.ndarray:
        """Squared distance / squared mean depth of each point and its neighbour (dr, dc)
        in (0, 1), (1, 0): an image of the pairs (NaN where either is missing)."""
        a = (slice(0, rows - dr), slice(0, cols - dc))
        b = (slice(dr, rows), slice(dc, cols))
        d2 = sum((im[a] - im[b]) ** 2 for im in images)
        zm = 0.5 * (images[2][a] + images[2][b])
        return d2 / (zm * zm)

    right, down = ratio2(0, 1), ratio2(1, 0)
    # the typical spacing per unit depth: a sample of the pairs is plenty for a median
    step = max(1, int(np.sqrt(n / 100_000)))
    sample = np.concatenate([right[::step, ::step].ravel(), down[::step, ::step].ravel()])
    sample = sample[np.isfinite(sample)]
    if sample.size == 0:
        sample = np.concatenate([right.ravel(), down.ravel()])
        sample = sample[np.isfinite(sample)]
    if sample.size == 0:
        return np.ones(n, bool), np.zeros(n, bool)
    limit2 = max_ratio**2 * float(np.median(sample))
    with np.errstate(invalid="ignore"):
        right_ok, down_ok = right <= limit2, down <= limit2  # False where NaN
    linked = np.zeros((rows, cols), np.int8)
    linked[:, :-1] += right_ok
    linked[:, 1:] += right_ok
    linked[:-1, :] += down_ok
    linked[1:, :] += down_ok
    alive = exists & (linked >= min_neighbours)

    # clusters: nodes at even positions of a doubled grid, links between them
    node = np.zeros((2 * rows - 1, 2 * cols - 1), np.uint8)
    node[::2, ::2] = alive
    node[::2, 1::2] = right_ok & alive[:, :-1] & alive[:, 1:]
    node[1::2, ::2] = down_ok & alive[:-1, :] & alive[1:, :]
    _, labels = cv2.connectedComponents(node, connectivity=4, ltype=cv2.CV_32S)
    label = labels[::2, ::2].ravel()[grid_index]
    keep = alive.ravel()[grid_index]
    size = np.bincount(label[keep], minlength=int(label.max()) + 1)
    return ~keep, keep & (size[label] < min_cluster_points)


# ----------------------------------------------------------------------------- unorganised
def spacing_outliers(
    p: np.ndarray,
    *,
    k: int = 8,
    max_ratio: float = 4.0,
    min_neighbours: int = 2,
    min_cluster_points: int = 100,
) -> tuple[np.ndarray, np.ndarray]:
    """Outliers of any cloud: points far from their 3-D neighbours, small islands.

    The 3-D counterpart of :func:`grid_outliers`, for clouds whose grid is sparse (codes
    of a projector finer than the cameras resolve) or absent. With ``d_i`` the distance
    of point ``i`` to its nearest neighbour, the *local spacing* ``s_i`` is the median of
    ``d`` over ``i`` and its ``k`` nearest neighbours: the sampling of the surface there,
    which a lone point off the surface does not change (its neighbours' ``d`` are
    small). Point ``i`` and one of its ``k`` nearest neighbours ``j`` are *linked* when
    ``|p_i - p_j| <= max_ratio * max(s_i, s_j)``.

    - **Neighbour test**: a point with fewer than ``min_neighbours`` links is isolated.
    - **Small clusters**: the other points, connected through their links, form
      clusters; those of fewer than ``min_cluster_points`` points are removed.

    Parameters
    ----------
    p : ndarray of shape (N, 3), float64, mm
    k : int
        Neighbours searched per point (8: the 4 grid neighbours and the diagonal ones of
        a regular sampling).
    max_ratio, min_neighbours, min_cluster_points : see above

    Returns
    -------
    isolated : ndarray of shape (N,), bool
        Failed the neighbour test.
    small : ndarray of shape (N,), bool
        Passed it but lie in a small cluster.
    """
    p = _points(p)
    n = p.shape[0]
    if n <= k:
        return np.ones(n, bool), np.zeros(n, bool)
    d, nb = cKDTree(p).query(p, k=k + 1, workers=-1)
    d, nb = d[:, 1:], nb[:, 1:]  # the first neighbour is the point itself
    nearest = d[:, 0]
    spacing = np.median(np.concatenate([nearest[:, None], nearest[nb]], axis=1), axis=1)
    link = d <= max_ratio * np.maximum(spacing[:, None], spacing[nb])
    # a link counts for both points: symmetric by taking either side's k-neighbourhood
    rows = np.repeat(np.arange(n), k)[link.ravel()]
    cols = nb.ravel()[link.ravel()]
    graph = coo_matrix((np.ones(rows.size, np.int8), (rows, cols)), shape=(n, n)).tocsr()
    graph = ((graph + graph.T) > 0).astype(np.int8)
    degree = np.diff(graph.indptr)
    alive = degree >= min_neighbours
    kept = np.flatnonzero(alive)
    _, label = connected_components(graph[kept][:, kept], directed=False)
    small = np.zeros(n, bool)
    small[kept] = np.bincount(label)[label] < min_cluster_points
    return ~alive, small


def _points(p: np.ndarray, name: str = "p") -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(name, f"expected points of shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(name, "contains non-finite points")
    return p


def statistical_outliers(p: np.ndarray, *, k: int = 16, std_ratio: float = 3.0) -> np.ndarray:
    """Points whose mean distance to their k nearest neighbours is unusually large.

    The classic statistical outlier filter: with ``d_i`` the mean distance of point ``i``
    to its ``k`` nearest neighbours, a point is an outlier where ``d_i`` exceeds the
    median of ``d`` by more than ``std_ratio`` robust standard deviations (1.4826 MAD).

    Parameters
    ----------
    p : ndarray of shape (N, 3), float64, mm
    k : int
    std_ratio : float

    Returns
    -------
    ndarray of shape (N,), bool
        True for outliers.
    """
    p = _points(p)
    if p.shape[0] <= k:
        raise EstimationError(f"the statistical filter needs more than k = {k} points")
    d, _ = cKDTree(p).query(p, k=k + 1, workers=-1)
    mean = d[:, 1:].mean(axis=1)  # the first neighbour is the point itself
    centre = np.median(mean)
    spread = _MAD_TO_SIGMA * np.median(np.abs(mean - centre))
    return mean > centre + std_ratio * spread


def small_clusters(p: np.ndarray, *, radius_mm: float, min_points: int) -> np.ndarray:
    """Points in clusters of fewer than ``min_points`` (points within ``radius_mm`` linked).

    Returns
    -------
    ndarray of shape (N,), bool
        True for the points of small clusters.
    """
    p = _points(p)
    n = p.shape[0]
    if n == 0:
        return np.zeros(0, bool)
    pairs = cKDTree(p).query_pairs(radius_mm, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    return np.bincount(label)[label] < min_points


# ----------------------------------------------------------------------------- noise
@dataclass(frozen=True, eq=False)
class LocalNoise:
    """Local noise of a cloud: scatter about surfaces fitted to each point's neighbourhood.

    Attributes
    ----------
    median_mm : float, mm
        Median over the points of ``sigma_i`` (the cloud's noise figure).
    rms_mm : float, mm
        ``sqrt(mean(sigma_i^2))``: the RMS over the points (outlier-sensitive).
    sigma_mm : ndarray of shape (M,), float64, mm
        ``sigma_i`` of every evaluated point.
    index : ndarray of shape (M,), int64
        Which points of the cloud were evaluated (those with a full neighbourhood).
    k : int
    degree : int
        1: planes; 2: quadrics.
    """

    median_mm: float
    rms_mm: float
    sigma_mm: np.ndarray
    index: np.ndarray
    k: int
    degree: int


_CHUNK = 20_000


def local_noise(
    p: np.ndarray,
    *,
    k: int = 24,
    radius_mm: float | None = None,
    degree: int = 2,
    sample: int | None = None,
    seed: int = 0,
) -> LocalNoise:
    """The noise measure of docs/reconstruction.md: scatter about local surfaces.

    For point ``i``, take its ``k`` nearest neighbours (itself included), all within
    ``radius_mm``. Their total-least-squares plane gives a local frame (normal ``n``,
    in-plane axes ``a``, ``b``). With ``degree=1`` the residuals ``r_ij`` are the distances
    to that plane; with ``degree=2`` they are the residuals, along ``n``, of the least-
    squares quadric ``h = c0 + c1 a + c2 b + c3 a^2 + c4 ab + c5 b^2``, which follows the
    surface's curvature. Then ``sigma_i = sqrt(sum_j r_ij^2 / (k - m))`` with ``m`` the
    fitted parameters (3 for the plane, 6 for the quadric), so that for independent noise
    of standard deviation sigma along the normal, ``sigma_i^2`` is unbiased on a plane
    (and on a quadric patch). Points without ``k`` neighbours within the radius (borders,
    sparse parts) are skipped.

    A plane also counts the surface's shape as noise: on a sphere of radius ``R`` a
    neighbourhood of radius ``a`` leaves about ``a^2 / (4 sqrt 5 R)`` (2 um for ``a`` = 1
    mm, ``R`` = 50 mm), and far more on fine relief such as a bust's hair; the quadric
    removes the curvature and leaves only finer relief.

    Parameters
    ----------
    p : ndarray of shape (N, 3), float64, mm
    k : int
        Neighbourhood size (20 to 30 recommended).
    radius_mm : float, optional
        Largest neighbour distance; no bound by default.
    degree : {1, 2}
    sample : int, optional
        Evaluate this many points drawn at random (``seed``) rather than all.

    Returns
    -------
    LocalNoise

    Raises
    ------
    EstimationError
        Too few points, or no point with a full neighbourhood.
    """
    p = _points(p)
    n = p.shape[0]
    if degree not in (1, 2):
        raise ValueError(f"degree must be 1 or 2, got {degree!r}")
    m = 3 if degree == 1 else 6
    if k <= m + 1 or n < k:
        raise EstimationError(f"the noise measure needs k > {m + 1} and at least k = {k} points")
    index = np.arange(n)
    if sample is not None and sample < n:
        index = np.sort(np.random.default_rng(seed).choice(n, sample, replace=False))
    bound = np.inf if radius_mm is None else float(radius_mm)
    _, nb = cKDTree(p).query(p[index], k=k, distance_upper_bound=bound, workers=-1)
    full = np.all(nb < n, axis=1)
    index, nb = index[full], nb[full]
    if index.size == 0:
        raise EstimationError(
            f"no point has {k} neighbours within {radius_mm} mm: the radius is too small "
            "for the point spacing"
        )
    sigma = np.concatenate(
        [_hood_sigma(p[nb[s : s + _CHUNK]], degree) for s in range(0, nb.shape[0], _CHUNK)]
    )
    sigma = np.sqrt(np.maximum(sigma, 0.0) / (k - m))
    return LocalNoise(
        median_mm=float(np.median(sigma)),
        rms_mm=float(np.sqrt(np.mean(sigma**2))),
        sigma_mm=sigma,
        index=index,
        k=k,
        degree=degree,
    )


def _hood_sigma(hood: np.ndarray, degree: int) -> np.ndarray:
    """Sum of squared residuals of each (M, k, 3) neighbourhood's plane or quadric fit."""
    centred = hood - hood.mean(axis=1, keepdims=True)
    cov = np.einsum("mki,mkj->mij", centred, centred)
    eigval, eigvec = np.linalg.eigh(cov)
    if degree == 1:
        # the smallest eigenvalue of the scatter matrix is the sum of squared distances
        return eigval[:, 0]
    local = np.einsum("mki,mij->mkj", centred, eigvec)  # (a, b, h): h along the normal
    a, b, h = local[..., 2], local[..., 1], local[..., 0]
    design = np.stack([np.ones_like(a), a, b, a * a, a * b, b * b], axis=-1)
    scale = np.sqrt(np.mean(a * a + b * b, axis=1))[:, None]  # conditioning of the squares
    design[..., 1:3] /= scale[..., None]
    design[..., 3:] /= (scale * scale)[..., None]
    coef = _batched_lstsq(design, h)
    r = h - np.einsum("mkc,mc->mk", design, coef)
    return (r * r).sum(axis=1)


def _batched_lstsq(A: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least squares of (M, k, c) systems by their normal equations (c small, A scaled)."""
    AtA = np.einsum("mkc,mkd->mcd", A, A)
    Aty = np.einsum("mkc,mk->mc", A, y)
    return np.linalg.solve(AtA, Aty[..., None])[..., 0]
