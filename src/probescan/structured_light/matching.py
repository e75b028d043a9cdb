"""Stereo matching on projector coordinates: equal (u, v) in the two cameras is one point.

Three matchers, all vectorised over pixels (docs/reconstruction.md):

- :func:`match_two_direction`: both directions coded with sub-pixel values (phase shift).
  For every valid left pixel, the right sub-pixel position where the right maps take the
  left pixel's (u, v), by inverting the right maps locally: a coarse table of the
  inverse map gives a start, then Newton steps on the bilinear patch of the quad the
  estimate is in (one evaluation for most pixels). No rectification.
- :func:`match_codes`: both directions coded by a pure Gray code (integer codes, OpenCV's
  sequence): the centroid of each code's pixels in one camera matches the centroid of
  the same code in the other.
- :func:`match_one_direction`: one direction coded (SLMaster's vertical fringes). The
  rig rectifies the right map; each left pixel's rectified row is its epipolar line,
  along which the right phase is interpolated linearly between neighbouring pixels of
  monotonic runs, in the two rectified rows around it.

Every matcher returns pixels of the original (distorted, unrectified) images.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from probescan.camera.model import Camera, StereoRig
from probescan.errors import EstimationError, InputError
from probescan.structured_light.decode import DecodedMaps

MODES = ("two-direction", "codes", "one-direction")
# OpenCV's undistortion iterations: a fixed few first (converged for most lenses), then
# many with its own convergence test for the pixels still short of it
_UNDISTORT_FAST = (cv2.TERM_CRITERIA_COUNT, 10, 0.0)
_UNDISTORT_LONG = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
# Newton's error after a step of d px is ~ K d^2, K = |d2(u,v)/dx2| / |J| ~ 0.01 / px for
# a noisy map, and a kink between two quads leaves ~ d |delta J| / |J| ~ 0.01 d: a last
# step of 1e-3 px leaves 1e-5 px at most
_NEWTON_CONVERGED_PX = 1e-3
_CHUNK = 32_768  # points per pass: the arrays of a chunk stay in the CPU's cache


def resolve_workers(workers: int | None) -> int:
    """The threads a ``workers=`` argument asks for: ``None`` is two where the CPU has
    two cores or more, else one (numpy releases the GIL in its loops; on a busy machine
    one thread can be faster: pass ``workers=1``)."""
    if workers is None:
        return min(2, os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"workers must be at least 1, not {workers}")
    return workers


def in_chunks(n: int, work: Callable[[slice], None], workers: int | None = None) -> None:
    """Run ``work(part)`` over cache-sized slices of ``range(n)``, on ``workers`` threads
    (:func:`resolve_workers`); each call writes its own slice of preallocated outputs."""
    parts = [slice(start, min(n, start + _CHUNK)) for start in range(0, n, _CHUNK)]
    workers = resolve_workers(workers)
    if workers <= 1 or len(parts) < 2 * workers:
        for part in parts:
            work(part)
        return
    with ThreadPoolExecutor(workers) as pool:
        for _ in pool.map(work, parts):  # re-raises a worker's exception
            pass


_NEWTON_MAX_STEP_PX = 3.0


@dataclass(frozen=True, eq=False)
class Matches:
    """Corresponding pixels of the two cameras, with what is known about each pair.

    Attributes
    ----------
    q_left_px, q_right_px : ndarray of shape (N, 2), float64, pixels
        The same surface point in the original (distorted) left and right images.
    grid_index : ndarray of shape (N,), int64
        Flat index of each match in ``grid_shape``: the left pixel (two-direction mode),
        the rectified left pixel (one-direction mode) or the projector pixel (codes mode).
        Neighbours on this grid are neighbours on the surface unless an edge lies between
        them, which the cloud's outlier filters use.
    grid_shape : tuple of int
        (rows, columns) of that grid.
    modulation_left, modulation_right : ndarray of shape (N,), float32, grey levels
        Fringe modulation at the match in each camera (nearest right pixel).
    intensity : ndarray of shape (N,), float32, grey levels
        The left camera's intensity (white frame or mean) at the match.
    mode : str
        ``"two-direction"``, ``"codes"`` or ``"one-direction"``.
    n_candidates : int
        Left entries the matcher tried: valid left pixels (rectified ones in one-direction
        mode) or left codes; ``len(matches) / n_candidates`` is the matched fraction.
    """

    q_left_px: np.ndarray
    q_right_px: np.ndarray
    grid_index: np.ndarray
    grid_shape: tuple[int, int]
    modulation_left: np.ndarray
    modulation_right: np.ndarray
    intensity: np.ndarray
    mode: str
    n_candidates: int = 0

    def __len__(self) -> int:
        return int(self.q_left_px.shape[0])

    def subset(self, keep: np.ndarray) -> Matches:
        """The matches selected by a boolean mask or an index array."""
        keep = np.asarray(keep)
        rows = np.flatnonzero(keep) if keep.dtype == bool else keep  # take: 4x faster
        return Matches(
            np.take(self.q_left_px, rows, axis=0),
            np.take(self.q_right_px, rows, axis=0),
            self.grid_index[keep],
            self.grid_shape,
            self.modulation_left[keep],
            self.modulation_right[keep],
            self.intensity[keep],
            self.mode,
            self.n_candidates,
        )


# ----------------------------------------------------------------------------- rays
@functools.lru_cache(maxsize=4)
def _ray_grid_cached(K: bytes, dist: bytes, size: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """Ideal x and y of every pixel centre, two flat (H * W,) arrays in row-major order."""
    camera = Camera(np.frombuffer(K).reshape(3, 3), np.frombuffer(dist), size)
    w, h = size
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    q = np.stack([xs.ravel(), ys.ravel()], axis=1)
    if np.any(camera.dist):
        x = _undistort(camera, q, _UNDISTORT_FAST)
        # as Camera.unproject: converged to 1e-3 px or NaN (beyond the lens's domain);
        # pixels short of 1e-7 px after the fast pass get a long one
        error = np.linalg.norm(
            camera.normalized_to_pixels(camera.distort_normalized(x)) - q, axis=1
        )
        slow = np.flatnonzero(~(error <= 1e-7))
        if slow.size:
            x[slow] = _undistort(camera, q[slow], _UNDISTORT_LONG)
            back = camera.normalized_to_pixels(camera.distort_normalized(x[slow]))
            x[slow[~(np.linalg.norm(back - q[slow], axis=1) <= 1e-3)]] = np.nan
    else:
        x = camera.pixels_to_normalized(q)
    planes = (np.ascontiguousarray(x[:, 0]), np.ascontiguousarray(x[:, 1]))
    for plane in planes:
        plane.setflags(write=False)
    return planes


def _undistort(camera: Camera, q: np.ndarray, criteria: tuple) -> np.ndarray:
    x = cv2.undistortPoints(q.reshape(-1, 1, 2), camera.K, camera.dist, criteria=criteria)
    return x.reshape(-1, 2)


def ideal_coordinates(
    camera: Camera, q_px: np.ndarray, *, workers: int | None = None
) -> np.ndarray:
    """Ideal (undistorted) normalised coordinates of pixels, fast, for many points.

    The coordinates of every pixel centre are computed once per camera model (OpenCV's
    iterative undistortion, checked against the model and iterated further where it is
    not converged to 1e-7 px; NaN beyond 1e-3 px, as :meth:`Camera.unproject`) and cached;
    a sub-pixel point is interpolated bilinearly between its four pixel centres. The
    interpolation error is the distortion's curvature over one pixel: about 1e-5 px for
    the lenses of the paper's rig (tests/structured_light/test_matching.py checks it
    against :meth:`Camera.unproject`).

    Parameters
    ----------
    camera : Camera
    q_px : ndarray of shape (N, 2), float64, pixels
        Distorted pixel positions inside the image (``0 <= x <= w - 1``, same for y).
    workers : int, optional
        Threads (:func:`resolve_workers`).

    Returns
    -------
    ndarray of shape (N, 2), float64
        ``(x, y)`` on the z = 1 plane of the camera frame; NaN outside the image, where
        the distortion is not invertible or where ``q_px`` is not finite.
    """
    planes = _ray_grid_cached(camera.K.tobytes(), camera.dist.tobytes(), camera.image_size)
    q = np.asarray(q_px, dtype=np.float64)
    w, h = camera.image_size
    out = np.empty((q.shape[0], 2))

    def work(part: slice) -> None:
        out[part] = _bilinear_points(planes, w, h, q[part])

    in_chunks(q.shape[0], work, workers)
    return out


def pixel_ideal_coordinates(camera: Camera, index: np.ndarray) -> np.ndarray:
    """:func:`ideal_coordinates` of whole pixels given by flat index ``y * w + x`` (N,)."""
    planes = _ray_grid_cached(camera.K.tobytes(), camera.dist.tobytes(), camera.image_size)
    return np.stack([plane.take(index) for plane in planes], axis=1)


def affine(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``x @ A.T + b`` for points ``x`` (N, c) and ``M = [A | b]`` (d, c + 1), or
    ``x @ M.T`` for ``M`` (d, c); c and d in 1..4.

    OpenCV's ``transform`` does it in one vectorised pass; numpy's ``@`` hands such thin
    products to BLAS, whose threads cost far more than the arithmetic (and stall on a busy
    machine).
    """
    x = np.asarray(x, dtype=np.float64)
    n, c = x.shape
    M = np.asarray(M, dtype=np.float64)
    out = cv2.transform(x.reshape(n, 1, c), M)
    return out.reshape(n, M.shape[0])


def _bilinear_points(planes: tuple[np.ndarray, ...], w: int, h: int, q: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of flat (H * W,) grids at (N, 2) points (x, y); NaN outside."""
    x, y = q[:, 0], q[:, 1]
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)  # False for NaN
    xi = np.where(inside, x, 0.0)
    yi = np.where(inside, y, 0.0)
    x0 = np.minimum(xi.astype(np.int64), w - 2)
    y0 = np.minimum(yi.astype(np.int64), h - 2)
    s, t = xi - x0, yi - y0
    k = y0 * w + x0
    out = np.empty((q.shape[0], len(planes)))
    for c, plane in enumerate(planes):
        a, b = plane.take(k), plane.take(k + 1)
        top = a + s * (b - a)
        lo, hi = plane.take(k + w), plane.take(k + w + 1)
        out[:, c] = top + t * (lo + s * (hi - lo) - top)
    out[~inside] = np.nan
    return out


# ----------------------------------------------------------------------------- two directions
def _valid_queries(left: DecodedMaps) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u, v = left.u.ravel(), left.v.ravel()
    idx = np.flatnonzero(left.valid.ravel() & np.isfinite(u) & np.isfinite(v))
    return idx, u[idx], v[idx]  # float32, as decoded


def _check_same_kind(left: DecodedMaps, right: DecodedMaps) -> None:
    for name, maps in (("left", left), ("right", right)):
        if maps.u.ndim != 2 or maps.u.shape != maps.v.shape or maps.u.shape != maps.valid.shape:
            raise InputError(f"{name} maps", f"u, v and valid differ in shape ({maps.u.shape})")


def match_two_direction(
    left: DecodedMaps,
    right: DecodedMaps,
    *,
    max_step_px: float = 4.0,
    max_condition: float = 50.0,
    max_residual_px: float = 0.01,
    max_iterations: int = 12,
    workers: int | None = None,
) -> Matches:
    """Match every valid left pixel to the right sub-pixel point with the same (u, v).

    The right maps are taken as bilinear over each quad of four neighbouring valid
    pixels. A quad is usable where its corners differ by less than ``max_step_px`` in u
    and in v (a larger jump is a depth edge or a decoding error, not a surface). A
    coarse table of the inverse map, every other projector pixel's right position and
    Jacobian (:func:`_start_table`), gives each left (u, v) a start a few hundredths of
    a pixel from the solution; Newton steps on the bilinear patch of the quad the
    estimate lies in then solve ``(u_right, v_right)(x, y) = (u_left, v_left)``, all left
    pixels at once. Most pixels need one evaluation of a patch: where a step stays
    inside its quad, the patch's residual after it, and so the next step, is known in
    closed form.

    Parameters
    ----------
    left, right : DecodedMaps
        Both directions decoded (``u`` and ``v`` finite where ``valid``).
    max_step_px : float, projector pixels
        Largest change of u or v between neighbouring right pixels of one surface.
    max_condition : float
        A match is refused where the local Jacobian d(u, v)/d(x, y) of the right maps has a
        condition number above this (the inversion amplifies noise, or the quad is
        degenerate).
    max_residual_px : float, projector pixels
        A match is refused unless the right maps at the found point equal the left (u, v)
        to within this (evaluated before the last Newton step, below 1e-3 px).
    max_iterations : int
        Evaluations of the patches; one or two are usual.
    workers : int, optional
        Threads (:func:`resolve_workers`).

    Returns
    -------
    Matches
        ``mode="two-direction"``, ``grid_index`` the left pixel (row-major).
    """
    _check_same_kind(left, right)
    h, w = right.u.shape
    maps = tuple(np.where(right.valid, m, np.float32(np.nan)).ravel() for m in (right.u, right.v))
    idx, u_l, v_l = _valid_queries(left)
    n_candidates = int(idx.size)
    table = _start_table(maps[0].reshape(h, w), maps[1].reshape(h, w), max_step_px)
    if idx.size == 0 or table is None:
        return _empty_matches(left, "two-direction", n_candidates)
    x = np.empty(idx.size)
    y = np.empty(idx.size)

    def work(part: slice) -> None:
        x[part], y[part] = _start(table, u_l[part], v_l[part])
        args = (max_step_px, max_condition, max_residual_px, max_iterations)
        _invert_chunk(maps, w, h, x[part], y[part], u_l[part], v_l[part], *args)
        # near a depth edge the nearest node may hold the other surface, and at a limb
        # its model may point off the surface: the failed pixels try the other corners of
        # their cell, then the centre of the nearest node's quad
        failed = np.flatnonzero(np.isnan(x[part])) + part.start
        for corner in range(5):
            if failed.size == 0:
                break
            xf, yf = _start(table, u_l[failed], v_l[failed], corner)
            _invert_chunk(maps, w, h, xf, yf, u_l[failed], v_l[failed], *args)
            x[failed], y[failed] = xf, yf
            failed = failed[np.isnan(xf)]

    in_chunks(idx.size, work, workers)
    accept = np.isfinite(x)
    idx = idx[accept]
    q_left = np.empty((idx.size, 2))
    cols, rows = _pixel_coordinates(left.u.shape)
    q_left[:, 0], q_left[:, 1] = cols.take(idx), rows.take(idx)
    q_right = np.empty((idx.size, 2))
    q_right[:, 0], q_right[:, 1] = x[accept], y[accept]
    return _matches(
        left, right, q_left, q_right, idx, left.u.shape, "two-direction", n_candidates, idx
    )


@functools.lru_cache(maxsize=4)
def _pixel_coordinates(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Column and row (float64) of every flat pixel index of an image of ``shape``.

    Returns
    -------
    (ndarray, ndarray)
        Both of shape (H * W,), read-only (cached).
    """
    h, w = shape
    cols = np.tile(np.arange(w, dtype=np.float64), h)
    rows = np.repeat(np.arange(h, dtype=np.float64), w)
    cols.setflags(write=False)
    rows.setflags(write=False)
    return cols, rows


@dataclass(frozen=True, eq=False)
class _StartTable:
    """The right position and its derivatives (x, y, dx/du, dx/dv, dy/du, dy/dv) at the
    nodes ``(u0 + i spacing, v0 + j spacing)``, and the centre (x, y) of the quad whose
    model that is: ``values`` (nv * nu, 8) float32, NaN rows where nothing is known."""

    values: np.ndarray
    u0: float
    v0: float
    nu: int
    nv: int
    spacing: float


_QUADS_PER_NODE_SQRT = 1.6  # the start table's node spacing over its quads' width


def _start_table(
    u: np.ndarray, v: np.ndarray, max_step_px: float, stride: int = 3
) -> _StartTable | None:
    """The inverse of the right maps on a coarse grid of (u, v), for Newton's starts.

    Made from the maps at every ``stride``-th pixel: each usable quad of that grid
    (``stride`` pixels wide) gives its centre's position and inverse Jacobian, moved by
    that linear model to the nearest node of a (u, v) grid whose spacing is 1.6 quad
    widths in projector pixels (from the median Jacobian): about three quads fall on each
    node; nodes without one (a surface seen obliquely, the edges) take a neighbouring
    node's model, moved the same way (two passes). A ninth of the map's pixels and no
    exactness needed: starts within a few hundredths of a pixel of the solution where
    the map is smooth. Maps too small for the coarse grid use every pixel; None where no
    quad is usable.
    """
    n = stride
    corners = []
    for m in (u, v):  # the corners of the coarse grid's quads
        corners += [m[:-n:n, :-n:n], m[:-n:n, n::n], m[n::n, :-n:n], m[n::n, n::n]]
    ok = np.ones(corners[0].shape, bool)
    with np.errstate(invalid="ignore"):
        for m in (corners[:4], corners[4:]):
            for i, j in ((0, 1), (2, 3), (0, 2), (1, 3)):  # the four edges
                ok &= np.abs(m[i] - m[j]) < n * max_step_px  # False where NaN
    hq, wq = ok.shape
    take = np.flatnonzero(ok)
    if take.size == 0:
        return _start_table(u, v, max_step_px, 1) if n > 1 else None
    ua, ub, uc, ud, va, vb, vc, vd = (m.ravel().take(take) for m in corners)
    q = np.float32(0.5 / n)  # derivatives per camera pixel: the quad is n pixels wide
    u_x, u_y = q * ((ub - ua) + (ud - uc)), q * ((uc - ua) + (ud - ub))
    v_x, v_y = q * ((vb - va) + (vd - vc)), q * ((vc - va) + (vd - vb))
    q = np.float32(0.25)
    u_m = q * ((ua + ub) + (uc + ud))
    v_m = q * ((va + vb) + (vc + vd))
    det = u_x * v_y - u_y * v_x
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
    x_u, x_v, y_u, y_v = v_y * inv, -u_y * inv, -v_x * inv, u_x * inv
    # about three quads per node: spacing 1.6 n J for quads n J projector pixels wide
    scale = float(np.nanmedian(np.sqrt(np.abs(det[:: max(1, det.size // 10_000)]))))
    sp = max(1.0, _QUADS_PER_NODE_SQRT * n * scale) if np.isfinite(scale) else 1.0
    node_u, node_v = np.rint(u_m / sp), np.rint(v_m / sp)
    du, dv = node_u * sp - u_m, node_v * sp - v_m
    cols, rows = _pixel_coordinates((hq, wq))
    x_c = n * cols.take(take) + 0.5 * n  # the quad's centre, in pixels
    y_c = n * rows.take(take) + 0.5 * n
    i0, j0 = float(node_u.min()), float(node_v.min())
    nu, nv = int(node_u.max() - i0) + 1, int(node_v.max() - j0) + 1
    cell = (node_v - j0).astype(np.intp) * nu + (node_u - i0).astype(np.intp)
    values = np.full((nv * nu, 8), np.nan, np.float32)
    values[cell] = np.stack(
        [x_c + x_u * du + x_v * dv, y_c + y_u * du + y_v * dv, x_u, x_v, y_u, y_v, x_c, y_c],
        axis=1,
    )
    values = _fill_table(values.reshape(nv, nu, 8), sp).reshape(-1, 8)
    return _StartTable(values, i0 * sp, j0 * sp, nu, nv, sp)


def _fill_table(table: np.ndarray, spacing: float, passes: int = 2) -> np.ndarray:
    """Give empty nodes (NaN) a neighbouring node's linear model, moved to the node."""
    for _ in range(passes):
        empty = np.isnan(table[..., 0])
        if not empty.any():
            break
        filled = table.copy()
        for axis, shift in ((1, 1), (1, -1), (0, 1), (0, -1)):
            # the neighbour on the side ``shift`` along ``axis``, and the node's offset
            # from it in (u, v)
            src = np.roll(table, -shift, axis=axis)
            edge = (slice(None),) * axis + ((-1 if shift > 0 else 0),)
            src[edge] = np.nan
            take = np.isnan(filled[..., 0]) & ~np.isnan(src[..., 0])
            moved = src[take]
            offset = -shift * spacing  # in u where axis == 1, in v where axis == 0
            k = 2 if axis == 1 else 3  # dx/du or dx/dv
            moved[:, 0] += moved[:, k] * offset
            moved[:, 1] += moved[:, k + 2] * offset
            filled[take] = moved
        table = filled
    return table


def _start(table: _StartTable, u_l: np.ndarray, v_l: np.ndarray, corner: int | None = None):
    """Starts (x, y), float64 (N,), for left values: a node's linear model; NaN where
    the node is off the table or empty.

    The node is the nearest one, or with ``corner`` (0-3) that corner of the table's
    cell holding the value (for a second try where the nearest node's model belongs to
    another surface, near a depth edge); NaN then also where that corner is the nearest
    node (already tried). ``corner=4``: the centre of the nearest node's quad, inside
    the surface, where the model's extrapolation left it (at a limb).
    """
    fu = (u_l - np.float32(table.u0)) / np.float32(table.spacing)
    fv = (v_l - np.float32(table.v0)) / np.float32(table.spacing)
    iu, iv = np.rint(fu), np.rint(fv)
    tried = None
    if corner is not None and corner < 4:
        ju, jv = np.floor(fu) + (corner & 1), np.floor(fv) + (corner >> 1)
        tried = (ju == iu) & (jv == iv)
        iu, iv = ju, jv
    inside = (iu >= 0) & (iu < table.nu) & (iv >= 0) & (iv < table.nv)
    node = np.where(inside, iv * table.nu + iu, 0).astype(np.intp)
    t = table.values.take(node, axis=0).T
    du = (fu - iu) * np.float32(table.spacing)
    dv = (fv - iv) * np.float32(table.spacing)
    if corner == 4:
        x, y = t[6].copy(), t[7].copy()
    else:
        x = t[0] + t[2] * du + t[3] * dv
        y = t[1] + t[4] * du + t[5] * dv
    x[~inside if tried is None else ~inside | tried] = np.nan
    return x.astype(np.float64), y.astype(np.float64)


def _invert_chunk(
    maps, w, h, x, y, u_l, v_l, max_step_px, max_condition, max_residual_px, max_iterations
):
    """Newton on the bilinear patches for one chunk of left pixels, from the starts
    ``x``, ``y`` (NaN: none), which it overwrites with the solution or NaN.

    ``maps``: the right u and v, flat float32, NaN where invalid. Each evaluation on the
    quad holding the estimate gives the step; a point is accepted when the step after it
    is below 1e-3 px, with the residual and the Jacobian of the evaluation (the point is
    then within 1e-5 px of the solution, so evaluating again would change nothing).
    Where the step stays inside its quad the patch is exactly bilinear there: the
    residual after it, ``(c3_u, c3_v) dx dy``, and the following step are known without
    another evaluation, and both steps are taken.
    """
    active = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    xa, ya = x[active], y[active]
    ua, va = u_l[active], v_l[active]
    x[:] = np.nan
    y[:] = np.nan
    for _ in range(max_iterations):
        xi = np.clip(np.floor(xa), 0.0, w - 2.0)  # the last row, column: the quad before
        yi = np.clip(np.floor(ya), 0.0, h - 2.0)
        s64, t64 = xa - xi, ya - yi
        # float32 like the maps: u, v to 6e-5 projector px, the point to ~3e-5 px
        s, t = s64.astype(np.float32), t64.astype(np.float32)
        k = (yi * w + xi).astype(np.intp)
        corners = (k, k + 1, k + w, k + w + 1)
        spread = None
        parts = []
        for M, target in zip(maps, (ua, va), strict=True):
            a, b, c, d = (M.take(i) for i in corners)
            c1, c2 = b - a, c - a
            # the largest jump along the quad's four edges (NaN: False below)
            high = np.maximum(np.maximum(np.abs(c1), np.abs(c2)), np.abs(d - c))
            high = np.maximum(high, np.abs(d - b), out=high)
            spread = high if spread is None else np.maximum(spread, high, out=spread)
            c3 = (d - b) - c2
            g_x = c1 + t * c3
            parts.append((g_x, c2 + s * c3, c3, target - (a + s * g_x + t * c2)))
        (u_x, u_y, u3, du), (v_x, v_y, v3, dv) = parts
        det = u_x * v_y - u_y * v_x
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            dx = (v_y * du - u_y * dv) / det
            dy = (u_x * dv - v_x * du) / det
            norm = np.hypot(dx, dy)
            going = (spread < max_step_px) & (norm < np.inf)  # NaN fails
            going &= (s64 >= 0) & (s64 <= 1) & (t64 >= 0) & (t64 <= 1)  # inside the image
            s1, t1 = s + dx, t + dy
            stays = going & (s1 >= 0) & (s1 <= 1) & (t1 >= 0) & (t1 <= 1)
            # the residual after a step inside the quad, and the step that removes it
            dxdy = dx * dy
            r_u, r_v = u3 * dxdy, v3 * dxdy
            dx2 = (v_y * r_u - u_y * r_v) / det
            dy2 = (u_x * r_v - v_x * r_u) / det
            converged = norm <= _NEWTON_CONVERGED_PX
            converged |= stays & (np.hypot(dx2, dy2) <= _NEWTON_CONVERGED_PX)
            done = going & converged
            residual = np.where(stays, np.hypot(r_u, r_v), np.hypot(du, dv))
            ok = done & (residual <= max_residual_px)
            ok[ok] = _condition((u_x[ok], u_y[ok], v_x[ok], v_y[ok])) <= max_condition
            # a step that leaves the quad is at most _NEWTON_MAX_STEP_PX long; one that
            # stays is shorter than that and takes the following step too
            scale = np.minimum(1.0, _NEWTON_MAX_STEP_PX / norm)
            xa = xa + (dx * scale + dx2 * stays)
            ya = ya + (dy * scale + dy2 * stays)
        x[active[ok]] = xa[ok]
        y[active[ok]] = ya[ok]
        more = np.flatnonzero(going & ~done)
        if more.size == 0:
            break
        active = active[more]
        xa, ya = xa[more], ya[more]
        ua, va = ua[more], va[more]


def _condition(J) -> np.ndarray:
    """Condition number (ratio of singular values) of 2 x 2 matrices given by entries."""
    a, b, c, d = J
    frob = a * a + b * b + c * c + d * d
    det = np.abs(a * d - b * c)
    with np.errstate(divide="ignore", invalid="ignore"):
        # s1^2 + s2^2 = frob, s1 s2 = det; s1 / s2 = r with r + 1/r = frob / det
        q = frob / det
        return np.where(det > 0, 0.5 * (q + np.sqrt(np.maximum(q * q - 4.0, 0.0))), np.inf)


# ----------------------------------------------------------------------------- codes
def match_codes(
    left: DecodedMaps, right: DecodedMaps, *, max_spread_px: float = 2.0, min_pixels: int = 1
) -> Matches:
    """Match pure Gray codes: the centroid of each (u, v) code's pixels in both cameras.

    With integer codes a pixel knows only which projector pixel lit it; every camera
    pixel inside that projector pixel's footprint has the same code, so the footprint's
    centroid is the sub-pixel image of one projector pixel. A code whose pixels in either
    camera spread further than ``max_spread_px`` (RMS distance to their centroid) is seen
    in two places (a decoding error) and is dropped.

    Parameters
    ----------
    left, right : DecodedMaps
        Integer ``u`` and ``v`` where valid.
    max_spread_px : float, pixels
    min_pixels : int
        Fewest pixels of a code in each camera.

    Returns
    -------
    Matches
        ``mode="codes"``, one match per projector pixel seen by both cameras;
        ``grid_index`` the projector pixel ``v * width + u`` of a grid wide enough for
        both maps' codes.
    """
    _check_same_kind(left, right)
    sides = [left, right]
    u_max = max(int(np.nanmax(m.u[m.valid], initial=0)) for m in sides)
    v_max = max(int(np.nanmax(m.v[m.valid], initial=0)) for m in sides)
    shape = (v_max + 1, u_max + 1)
    n_codes = shape[0] * shape[1]
    stats = []
    for maps in sides:
        valid = maps.valid & np.isfinite(maps.u) & np.isfinite(maps.v)
        rows, cols = np.nonzero(valid)
        code = maps.v[rows, cols].astype(np.int64) * shape[1] + maps.u[rows, cols].astype(np.int64)
        count = np.bincount(code, minlength=n_codes).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            cx = np.bincount(code, cols.astype(np.float64), n_codes) / count
            cy = np.bincount(code, rows.astype(np.float64), n_codes) / count
            var = (
                np.bincount(code, cols.astype(np.float64) ** 2, n_codes) / count
                - cx * cx
                + np.bincount(code, rows.astype(np.float64) ** 2, n_codes) / count
                - cy * cy
            )
            mod = np.bincount(code, maps.modulation[rows, cols].astype(np.float64), n_codes) / count
            inten = (
                np.bincount(code, maps.intensity[rows, cols].astype(np.float64), n_codes) / count
            )
        stats.append((count, cx, cy, var, mod, inten))
    (nl, xl, yl, vl, ml, il), (nr, xr, yr, vr, mr, _) = stats
    limit = max_spread_px**2
    both = (nl >= min_pixels) & (nr >= min_pixels) & (vl <= limit) & (vr <= limit)
    code = np.flatnonzero(both)
    return Matches(
        np.stack([xl[code], yl[code]], axis=1),
        np.stack([xr[code], yr[code]], axis=1),
        code,
        shape,
        ml[code].astype(np.float32),
        mr[code].astype(np.float32),
        il[code].astype(np.float32),
        "codes",
        int(np.count_nonzero(nl >= min_pixels)),
    )


def _empty_matches(left: DecodedMaps, mode: str, n_candidates: int = 0) -> Matches:
    z2 = np.zeros((0, 2))
    z1 = np.zeros(0, np.float32)
    return Matches(
        z2, z2.copy(), np.zeros(0, np.int64), left.u.shape, z1, z1, z1, mode, n_candidates
    )


def _matches(
    left: DecodedMaps,
    right: DecodedMaps,
    q_left: np.ndarray,
    q_right: np.ndarray,
    grid_index: np.ndarray,
    grid_shape: tuple[int, int],
    mode: str,
    n_candidates: int,
    left_pixel: np.ndarray | None = None,
) -> Matches:
    """Matches with the quality maps read at the nearest pixel of each side (the left
    pixels' flat indices ``left_pixel`` where they are whole pixels)."""
    if left_pixel is None:
        left_pixel = _nearest(left.u.shape, q_left)
    right_pixel = _nearest(right.u.shape, q_right)

    def read(image: np.ndarray, pixel: np.ndarray) -> np.ndarray:
        return image.ravel().take(pixel).astype(np.float32, copy=False)

    return Matches(
        q_left,
        q_right,
        grid_index.astype(np.int64, copy=False),
        tuple(int(n) for n in grid_shape),
        read(left.modulation, left_pixel),
        read(right.modulation, right_pixel),
        read(left.intensity, left_pixel),
        mode,
        n_candidates,
    )


def _nearest(shape: tuple[int, int], q: np.ndarray) -> np.ndarray:
    """Flat index of the pixel nearest to each point (N, 2) inside the image."""
    h, w = shape
    cols = np.minimum((q[:, 0] + 0.5).astype(np.int64), w - 1)  # q >= 0: floor(q + 0.5)
    rows = np.minimum((q[:, 1] + 0.5).astype(np.int64), h - 1)
    return rows * w + cols


# ----------------------------------------------------------------------------- rectification
@dataclass(frozen=True, eq=False)
class Rectification:
    """A common orientation of both cameras in which epipolar lines are image rows.

    Both rectified cameras share the focal length ``f_px`` and the row origin ``cy_px``,
    so a point on row ``y`` of one lies on row ``y`` of the other; they differ in their
    column origin only.

    Attributes
    ----------
    R_rect_left, R_rect_right : ndarray of shape (3, 3)
        Rotate each camera's frame into the rectified frame (x along the baseline, from
        the left camera to the right one).
    f_px : float
    cx_left_px, cx_right_px, cy_px : float
    size_left, size_right : tuple of int
        (width, height) of rectified images that hold all of each original image.
    """

    R_rect_left: np.ndarray
    R_rect_right: np.ndarray
    f_px: float
    cx_left_px: float
    cx_right_px: float
    cy_px: float
    size_left: tuple[int, int]
    size_right: tuple[int, int]

    def to_rectified(self, which: str, x_ideal: np.ndarray) -> np.ndarray:
        """Ideal normalised coordinates (N, 2) of one camera to its rectified pixels (N, 2)."""
        R, cx = self._of(which)
        d = affine(x_ideal, R)  # R (x, y, 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.stack(
                [self.f_px * d[:, 0] / d[:, 2] + cx, self.f_px * d[:, 1] / d[:, 2] + self.cy_px],
                axis=1,
            )

    def rays(self, which: str, q_rect_px: np.ndarray) -> np.ndarray:
        """Rays (N, 3) in the camera's own frame of rectified pixels (N, 2) of that camera."""
        R, cx = self._of(which)
        K_inv = (
            np.array([[1.0, 0.0, -cx], [0.0, 1.0, -self.cy_px], [0.0, 0.0, self.f_px]]) / self.f_px
        )
        return affine(q_rect_px, R.T @ K_inv)  # R^T K^-1 (x, y, 1)

    def _of(self, which: str) -> tuple[np.ndarray, float]:
        if which == "left":
            return self.R_rect_left, self.cx_left_px
        return self.R_rect_right, self.cx_right_px


def rectify(rig: StereoRig) -> Rectification:
    """Rectifying rotations (Fusiello's construction) and rectified cameras for a rig.

    The rectified x axis is the baseline (left to right camera centre); y is
    perpendicular to it and to the mean of the two optical axes; the focal length is the
    mean of the four original focal lengths, so rectified pixels are about the size of
    the original ones. Each rectified image is made large enough to hold its whole
    original image.
    """
    R, t = rig.T_right_left.R, rig.T_right_left.t
    c_right = -R.T @ t  # right camera centre, left frame
    e1 = c_right / np.linalg.norm(c_right)
    axis = np.array([0.0, 0.0, 1.0]) + R.T @ np.array([0.0, 0.0, 1.0])
    e2 = np.cross(axis, e1)
    e2 /= np.linalg.norm(e2)
    e3 = np.cross(e1, e2)
    R_rect_left = np.stack([e1, e2, e3])
    R_rect_right = R_rect_left @ R.T
    f = float(np.mean([rig.left.fx, rig.left.fy, rig.right.fx, rig.right.fy]))
    boxes = []
    for R_c, cam in ((R_rect_left, rig.left), (R_rect_right, rig.right)):
        w, h = cam.image_size
        border = np.concatenate(
            [
                np.stack([np.linspace(0, w - 1, 64), np.zeros(64)], 1),
                np.stack([np.linspace(0, w - 1, 64), np.full(64, h - 1.0)], 1),
                np.stack([np.zeros(64), np.linspace(0, h - 1, 64)], 1),
                np.stack([np.full(64, w - 1.0), np.linspace(0, h - 1, 64)], 1),
            ]
        )
        d = cam.unproject(border) @ R_c.T
        if not np.all(d[:, 2] > 0):
            raise EstimationError(
                "the cameras cannot be rectified: part of an image lies behind the rectified "
                "image plane (the cameras look too far apart)"
            )
        boxes.append(f * d[:, :2] / d[:, 2:3])
    y_lo = min(np.nanmin(b[:, 1]) for b in boxes)
    y_hi = max(np.nanmax(b[:, 1]) for b in boxes)
    cy = -np.floor(y_lo)
    height = int(np.ceil(y_hi) - np.floor(y_lo)) + 1
    cxs, widths = [], []
    for b in boxes:
        cxs.append(-np.floor(np.nanmin(b[:, 0])))
        widths.append(int(np.ceil(np.nanmax(b[:, 0])) - np.floor(np.nanmin(b[:, 0]))) + 1)
    return Rectification(
        R_rect_left, R_rect_right, f, cxs[0], cxs[1], cy, (widths[0], height), (widths[1], height)
    )


@dataclass(frozen=True, eq=False)
class _Sampler:
    """Where each rectified pixel of one camera falls in its original image.

    ``index`` lists the rectified pixels (flat) that fall inside the image, ``k`` the
    flat original pixel at the top-left of their quad, ``s, t`` their position in it.
    """

    shape: tuple[int, int]  # rectified (rows, columns)
    width: int  # of the original image
    index: np.ndarray
    k: np.ndarray
    s: np.ndarray
    t: np.ndarray

    def original_px(self, which: np.ndarray) -> np.ndarray:
        """Original pixels (N, 2) of the sampled rectified pixels ``index[which]``."""
        rows, cols = np.divmod(self.k[which], self.width)
        return np.stack([cols + self.s[which], rows + self.t[which]], axis=1)


@functools.lru_cache(maxsize=2)
def _rectified(rig: StereoRig) -> tuple[Rectification, _Sampler, _Sampler]:
    """The rig's rectification and the sampling of each camera's rectified grid in its
    original image (cached per rig object: a scanner keeps its rig)."""
    rect = rectify(rig)
    samplers = []
    for which, cam, (wr, hr) in (
        ("left", rig.left, rect.size_left),
        ("right", rig.right, rect.size_right),
    ):
        ys, xs = np.mgrid[0:hr, 0:wr].astype(np.float64)
        q = cam.project(rect.rays(which, np.stack([xs.ravel(), ys.ravel()], axis=1)))
        w, h = cam.image_size
        x, y = q[:, 0], q[:, 1]
        index = np.flatnonzero((x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1))
        x, y = x[index], y[index]
        x0 = np.minimum(x.astype(np.int64), w - 2)  # the last row, column: the quad before
        y0 = np.minimum(y.astype(np.int64), h - 2)
        samplers.append(_Sampler((hr, wr), w, index, y0 * w + x0, x - x0, y - y0))
    return rect, samplers[0], samplers[1]


def _resample(
    values: np.ndarray, valid: np.ndarray, sampler: _Sampler, max_step_px: float
) -> np.ndarray:
    """Bilinear samples (Hr, Wr) of a (H, W) map on a rectified grid; NaN unless the four
    neighbours are valid and within ``max_step_px`` of each other."""
    w = sampler.width
    k = sampler.k
    v = valid.ravel()
    ok = v.take(k) & v.take(k + 1) & v.take(k + w) & v.take(k + w + 1)
    which = np.flatnonzero(ok)
    kk, s, t = k[which], sampler.s[which], sampler.t[which]
    f = values.ravel()
    a, b, c, d = f.take(kk), f.take(kk + 1), f.take(kk + w), f.take(kk + w + 1)
    top = a + s * (b - a)
    value = top + t * (c + s * (d - c) - top)
    spread = np.maximum(np.maximum(a, b), np.maximum(c, d)) - np.minimum(
        np.minimum(a, b), np.minimum(c, d)
    )
    near = spread < max_step_px
    out = np.full(sampler.shape[0] * sampler.shape[1], np.nan)
    out[sampler.index[which[near]]] = value[near]
    return out.reshape(sampler.shape)


# ----------------------------------------------------------------------------- one direction
def match_one_direction(
    left: DecodedMaps,
    right: DecodedMaps,
    rig: StereoRig,
    *,
    direction: str | None = None,
    max_step_px: float = 4.0,
    max_gap_px: int = 3,
) -> Matches:
    """Match along epipolar lines with one coded direction (phase of one fringe direction).

    Both maps are resampled on the rectified grids of :func:`rectify` (bilinear in
    float64, only between four valid neighbours within ``max_step_px`` of each other; not
    OpenCV's remap, whose weights are quantised to 1/32 px). Each valid rectified left
    pixel is matched on the same row of the right: the right values are followed along
    monotonic runs (consecutive samples rising by more than 0 and less than
    ``max_step_px`` per pixel, bridging holes of up to ``max_gap_px - 1`` pixels) and the
    crossing of the left value is interpolated linearly between the two samples around
    it. A left value held by more than one run of the right row (an occlusion fold) or by
    none (the right camera does not see the point) gives no match, and so does one held
    by more than one run of its own left row: with one coded direction, two lit points of
    an epipolar line with the same value cannot be told apart, and a left pixel hidden
    from the right camera would be matched to the other one. Both pixels of a match are
    mapped back to the original images exactly (rectified ray, then the camera's own
    projection with its distortion).

    Parameters
    ----------
    left, right : DecodedMaps
    rig : StereoRig
    direction : {"columns", "rows"}, optional
        The coded direction to match on; default the one present (columns if both).
    max_step_px : float, projector pixels
    max_gap_px : int, rectified pixels

    Returns
    -------
    Matches
        ``mode="one-direction"``; ``grid_index`` the rectified left pixel, on a grid of
        ``rectify(rig).size_left``; pixels of the original images.

    Raises
    ------
    EstimationError
        The coded direction does not change along the epipolar lines (fringes parallel
        to the baseline cannot be matched this way).
    """
    _check_same_kind(left, right)
    if direction is None:
        direction = "columns" if np.isfinite(left.u[left.valid]).any() else "rows"
    if direction not in ("columns", "rows"):
        raise ValueError(f"direction must be 'columns' or 'rows', got {direction!r}")
    rect, sampler_left, sampler_right = _rectified(rig)
    rectified = []
    for maps, sampler in ((left, sampler_left), (right, sampler_right)):
        values = (maps.u if direction == "columns" else maps.v).astype(np.float64)
        rectified.append(_resample(values, maps.valid, sampler, max_step_px))
    L_rect, R_rect = rectified
    with np.errstate(invalid="ignore"):
        along = np.diff(R_rect, axis=1)
        across = np.diff(R_rect, axis=0)
    along, across = along[np.isfinite(along)], across[np.isfinite(across)]
    sign = float(np.sign(np.median(along))) if along.size else 0.0
    # fringes parallel to the rows change along the columns only: no disparity to read
    if sign == 0.0 or (across.size and np.median(np.abs(along)) < 0.2 * np.median(np.abs(across))):
        raise EstimationError(
            f"the decoded {direction} hardly change along the epipolar lines: fringes "
            "parallel to the baseline give no disparity (code the other direction)"
        )
    wl = L_rect.shape[1]
    idx = np.flatnonzero(np.isfinite(L_rect.ravel()))
    n_candidates = int(idx.size)
    row, col = np.divmod(idx, wl)
    value = sign * L_rect.ravel()[idx]
    x_right = _Runs(sign * R_rect, max_step_px, max_gap_px).crossing(row, value)
    # one coded direction cannot tell two lit points of one epipolar line with the same
    # value apart: a left pixel the right camera does not see would match the other one.
    # So the value must also be held once in the left row, by the pixel's own run.
    x_self = _Runs(sign * L_rect, max_step_px, max_gap_px).crossing(row, value)
    ok = np.isfinite(x_right) & (np.abs(x_self - col) <= 1.0)
    idx, row, x_right = idx[ok], row[ok], x_right[ok]
    # rectified left pixel -> its entry in the sampler -> its original pixel
    q_left = sampler_left.original_px(np.searchsorted(sampler_left.index, idx))
    q_right = rig.right.project(rect.rays("right", np.stack([x_right, row.astype(float)], 1)))
    wr, hr = rig.right.image_size
    inside = (
        (q_right[:, 0] >= 0)
        & (q_right[:, 0] <= wr - 1)
        & (q_right[:, 1] >= 0)
        & (q_right[:, 1] <= hr - 1)
    )
    shape = (L_rect.shape[0], wl)
    return _matches(
        left,
        right,
        q_left[inside],
        q_right[inside],
        idx[inside],
        shape,
        "one-direction",
        n_candidates,
    )


class _Runs:
    """Monotonic runs of the rows of a rectified map, searchable for a value in a row.

    A run is a maximal chain of finite samples of one row, each the next finite sample
    after the one before it at most ``max_gap`` columns on (so that an isolated invalid
    pixel does not cut a surface in two), whose values rise by more than 0 and less than
    ``max_step`` per column. Runs are numbered in row-major order and their values rise,
    so ``run * span + value`` over all run samples is one sorted array: one binary search
    finds a value in its run. A table from (row, integer value cell) to the runs covering
    that cell gives the candidate runs of a query and tells ambiguous ones (several runs
    of the row hold the value, or one holds it and another nearly does: see
    ``reach_lo``, ``reach_hi``).
    """

    def __init__(self, M: np.ndarray, max_step: float, max_gap: int):
        hr = M.shape[0]
        self.rows = hr
        row, col = np.nonzero(np.isfinite(M))  # row-major
        val = M[row, col]
        gap = np.diff(col)
        rise = np.diff(val)
        link = (np.diff(row) == 0) & (gap <= max_gap) & (rise > 0) & (rise < max_step * gap)
        # sample i starts a run where it links to the next one but the one before does not
        into = np.concatenate([[False], link])
        out = np.concatenate([link, [False]])
        member = into | out
        start = out & ~into
        run_of = np.cumsum(start) - 1
        self.n_runs = int(np.count_nonzero(start))
        self.cols = col[member].astype(np.float64)
        self.vals = val[member]
        run_of = run_of[member]
        self.first = np.searchsorted(run_of, np.arange(self.n_runs))  # first member of run
        self.end = np.concatenate([self.first[1:], [run_of.size]])  # one past its last
        self.row = row[start]
        self.lo = self.vals[self.first] if self.n_runs else np.zeros(0)
        self.hi = self.vals[self.end - 1] if self.n_runs else np.zeros(0)
        # a run "nearly" holds values up to two end steps beyond its ends: the surface's
        # last pixel before an edge is often lost, and a value just past the end there
        # may belong to this run as much as to another one
        self.reach_lo = self.lo - 2.0 * (
            self.vals[np.minimum(self.first + 1, self.end - 1)] - self.lo
        )
        self.reach_hi = self.hi + 2.0 * (self.hi - self.vals[np.maximum(self.end - 2, self.first)])
        self.v0 = float(np.floor(val.min())) if val.size else 0.0
        self.span = float(np.ceil(val.max()) - self.v0) + 2.0 if val.size else 2.0
        self.keys = run_of * self.span + (self.vals - self.v0)
        # (row, cell) -> number of runs covering it, lowest and highest run number
        self.n_cells = int(self.span) + 1
        c_lo = np.maximum(np.floor(self.reach_lo - self.v0), 0).astype(np.int64)
        c_hi = np.minimum(np.floor(self.reach_hi - self.v0), self.span).astype(np.int64)
        n = c_hi - c_lo + 1
        run_rep = np.repeat(np.arange(self.n_runs), n)
        cell = np.arange(run_rep.size) - np.repeat(np.cumsum(n) - n, n) + np.repeat(c_lo, n)
        key = np.repeat(self.row, n) * self.n_cells + cell
        size = hr * self.n_cells
        self.count = np.bincount(key, minlength=size)
        self.run_min = np.full(size, np.iinfo(np.int64).max, np.int64)
        self.run_max = np.full(size, -1, np.int64)
        np.minimum.at(self.run_min, key, run_rep)
        np.maximum.at(self.run_max, key, run_rep)

    def crossing(self, row: np.ndarray, value: np.ndarray) -> np.ndarray:
        """Column (float) where each row reaches its value, by linear interpolation; NaN
        where no run, or more than one, holds it."""
        out = np.full(row.size, np.nan)
        cell = np.floor(value - self.v0)
        ok = (row >= 0) & (row < self.rows) & (cell >= 0) & (cell < self.n_cells)
        i = np.flatnonzero(ok)  # NaN values fail the cell test
        if i.size == 0 or self.n_runs == 0:
            return out
        key = row[i] * self.n_cells + cell[i].astype(np.int64)
        count = self.count[key]
        has = count > 0
        r_a = np.where(has, self.run_min[key], 0)
        r_b = np.where(has, self.run_max[key], 0)
        val = value[i]
        near_a = has & (self.reach_lo[r_a] <= val) & (val <= self.reach_hi[r_a])
        near_b = has & (r_b != r_a) & (self.reach_lo[r_b] <= val) & (val <= self.reach_hi[r_b])
        in_a = near_a & (self.lo[r_a] <= val) & (val <= self.hi[r_a])
        in_b = near_b & (self.lo[r_b] <= val) & (val <= self.hi[r_b])
        # one run holds the value and no other nearly does; with three or more runs over
        # the cell the middle ones are unknown: refuse
        single = (in_a & ~near_b | in_b & ~near_a) & (count <= 2)
        run = np.where(in_a, r_a, r_b)[single]
        i, val = i[single], val[single]
        pos = np.searchsorted(self.keys, run * self.span + (val - self.v0), side="right") - 1
        pos = np.clip(pos, self.first[run], self.end[run] - 2)
        a, b = self.vals[pos], self.vals[pos + 1]
        ca, cb = self.cols[pos], self.cols[pos + 1]
        out[i] = ca + (val - a) / (b - a) * (cb - ca)
        return out
