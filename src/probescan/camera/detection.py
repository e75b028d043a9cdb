"""Calibration boards found in one image: corner pixels, sub-pixel refined, in board order.

Chessboards are found by OpenCV's ``findChessboardCorners`` on a half-size copy (about
five times faster; at full size only when that fails), then refined in two steps:
``cornerSubPix`` with a window scaled to the square size seen in the image, and a fit
of a blurred-corner model to the pixels around each corner (:func:`refine_corners`).
Each corner is checked against where the homography of its grid neighbours puts it: one
too far off is started again from there, and dropped if it still disagrees, so a
detection may lack a few corners but holds no wrong one. On rendered boards the
corners land within about 0.01 px RMS of the truth (``cornerSubPix`` alone: 0.04 to
0.06 px); on the real 640x512 stereo set the calibration RMS is about a quarter below
OpenCV's usual pipeline (docs/benchmarks.md).

Corner order is deterministic and physical: corner 0 is the one whose inner square
(between corners 0, 1, cols and cols+1) is black and the grid runs right-handed in the
image (columns then rows turn clockwise on screen, as for a board seen from its
printed side). For boards whose colours are symmetric under a half turn (cols + rows
even), no image can tell the two orders apart; the order whose corner 0 lies nearest
the image's top-left is taken, and :mod:`probescan.camera.calibration` checks that the
left and right orders of a stereo pair agree.

ChArUco boards are found by ``cv2.aruco.CharucoDetector``; their ids are OpenCV's,
which are the indices of :meth:`~probescan.camera.boards.CharucoSpec.object_points`.
OpenCV's ChArUco corners are refined the same way, the model fitted only to the black
squares and the white strips between the markers and the edges.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import erf

from probescan.camera.boards import BoardSpec, CharucoSpec, ChessboardSpec
from probescan.camera.grey import to_grey
from probescan.errors import InputError

_FIND_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
_MIN_SIZE_FOR_HALF_PX = 320
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3)
# Model-fit window radius as a fraction of the shortest distance to a grid neighbour:
# large enough to hold both edges' blur, small enough to keep the neighbours out.
_MODEL_RADIUS_FRACTION = 0.45
_MODEL_RADIUS_MIN_PX = 3.0
_MODEL_RADIUS_MAX_PX = 10.0
_MODEL_ITERATIONS = 8
_MODEL_STEP_TOL_PX = 1e-3
_SQRT2 = np.sqrt(2.0)
_SQRT2_OVER_PI = np.sqrt(2.0 / np.pi)
_MIN_CHARUCO_CORNERS = 4
# A refined corner further than this from where its grid neighbours put it is wrong.
_GRID_TOL_MIN_PX = 1.0
_GRID_TOL_SQUARES = 0.15


@dataclass(frozen=True, eq=False)
class BoardDetection:
    """The corners of one board found in one image.

    Parameters
    ----------
    q_px : ndarray of shape (N, 2), float64, pixels
        Corner positions, (x, y) = (column, row), origin at the centre of the top-left
        pixel.
    corner_ids : ndarray of shape (N,), int
        Index of each corner into ``spec.object_points()``; increasing. A chessboard
        has all its corners but those that failed the neighbour check (rare).
    image_size : tuple of int
        (width, height) of the image, pixels.
    """

    q_px: np.ndarray
    corner_ids: np.ndarray
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        q = np.array(self.q_px, dtype=np.float64).reshape(-1, 2)
        ids = np.array(self.corner_ids, dtype=np.int64).reshape(-1)
        if ids.shape[0] != q.shape[0]:
            raise ValueError(f"{q.shape[0]} corners but {ids.shape[0]} ids")
        q.setflags(write=False)
        ids.setflags(write=False)
        object.__setattr__(self, "q_px", q)
        object.__setattr__(self, "corner_ids", ids)
        object.__setattr__(self, "image_size", tuple(int(v) for v in self.image_size))

    @property
    def n_corners(self) -> int:
        return int(self.q_px.shape[0])


def detect_board(image: np.ndarray, spec: BoardSpec) -> BoardDetection | None:
    """Find a calibration board in one image.

    Parameters
    ----------
    image : ndarray of shape (H, W) uint8 or uint16, or (H, W, 3) uint8 (BGR)
        The image; it is not modified.
    spec : ChessboardSpec or CharucoSpec
        The board to look for.

    Returns
    -------
    BoardDetection or None
        The refined corners in board order, or None when the board is not found (for a
        chessboard: OpenCV did not find all inner corners).

    Raises
    ------
    InputError
        When the image is not of a supported shape or type.
    """
    grey = _as_grey(image)
    grey8 = _to_uint8(grey)
    if isinstance(spec, ChessboardSpec):
        return _detect_chessboard(grey, grey8, spec)
    if isinstance(spec, CharucoSpec):
        return _detect_charuco(grey, grey8, spec)
    raise TypeError(f"unknown board spec {type(spec).__name__}")


# image preparation -------------------------------------------------------------------
def _as_grey(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16):
        raise InputError("image", f"expected uint8 or uint16 pixels, got {image.dtype}")
    try:
        return to_grey(image)
    except ValueError as exc:
        raise InputError("image", str(exc)) from None


def _to_uint8(grey: np.ndarray) -> np.ndarray:
    if grey.dtype == np.uint8:
        return grey
    lo, hi = float(grey.min()), float(grey.max())
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    return np.clip((grey.astype(np.float32) - lo) * scale + 0.5, 0, 255).astype(np.uint8)


# chessboard ---------------------------------------------------------------------------
def _detect_chessboard(
    grey: np.ndarray, grey8: np.ndarray, spec: ChessboardSpec
) -> BoardDetection | None:
    cols, rows = spec.cols, spec.rows
    q = _find_chessboard_coarse(grey8, cols, rows)
    if q is None:
        return None
    q = _order_chessboard(grey8, q.reshape(rows, cols, 2)).reshape(-1, 2)
    ids = np.arange(cols * rows)
    q, keep = _refine_grid(grey, grey8, q, np.stack([ids % cols, ids // cols], 1), (rows, cols))
    h, w = grey.shape
    return BoardDetection(q[keep], ids[keep], (w, h))


def _find_chessboard_coarse(grey8: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    h, w = grey8.shape
    # OpenCV's search costs about five times less at half size and finds the same boards
    # when their squares are not tiny; the refinement below works at full size anyway.
    if min(w, h) >= _MIN_SIZE_FOR_HALF_PX:
        small = cv2.resize(grey8, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        found, q = cv2.findChessboardCorners(small, (cols, rows), flags=_FIND_FLAGS)
        if found:
            # Half-size pixel i covers full-size pixels 2i and 2i+1: centre 2i + 0.5.
            return q.reshape(-1, 2).astype(np.float64) * 2.0 + 0.5
    found, q = cv2.findChessboardCorners(grey8, (cols, rows), flags=_FIND_FLAGS)
    return q.reshape(-1, 2).astype(np.float64) if found else None


def _grid_steps(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One-square steps along columns and rows, and the nearest-neighbour distance.

    Parameters
    ----------
    g : ndarray of shape (rows, cols, 2), pixels
        Corner grid; NaN where a corner is missing.

    Returns
    -------
    step_x, step_y : ndarray of shape (rows, cols, 2), pixels
        Mean of the differences to the grid neighbours on either side; NaN without any.
    spacing : ndarray of shape (rows, cols), pixels
        Distance to the nearest of the (up to four) grid neighbours; NaN without any.
    """
    rows, cols = g.shape[:2]
    dx = np.diff(g, axis=1)
    dy = np.diff(g, axis=0)
    fx = np.full((2, rows, cols, 2), np.nan)
    fy = np.full((2, rows, cols, 2), np.nan)
    fx[0, :, :-1], fx[1, :, 1:] = dx, dx
    fy[0, :-1], fy[1, 1:] = dy, dy
    lengths = np.concatenate([np.linalg.norm(fx, axis=3), np.linalg.norm(fy, axis=3)])
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices give NaN
        return np.nanmean(fx, axis=0), np.nanmean(fy, axis=0), np.nanmin(lengths, axis=0)


def _grid_symmetries(rows: int, cols: int) -> list[np.ndarray]:
    """Index maps (rows, cols) -> original index for each rotation of the grid onto itself."""
    idx = np.arange(rows * cols).reshape(rows, cols)
    maps = [idx, idx[::-1, ::-1]]
    if rows == cols:
        maps += [np.rot90(idx, 1), np.rot90(idx, 3)]
    return maps


def _order_chessboard(grey8: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Reorder a (rows, cols, 2) corner grid into the physical board order (module doc)."""
    rows, cols = g.shape[:2]
    ex = g[0, 1] - g[0, 0]
    ey = g[1, 0] - g[0, 0]
    if ex[0] * ey[1] - ex[1] * ey[0] < 0:  # mirrored: flip the columns
        g = g[:, ::-1]
    flat = g.reshape(-1, 2)
    candidates = [flat[m.reshape(-1)] for m in _grid_symmetries(rows, cols)]
    darkness = [_first_square_darkness(grey8, c.reshape(rows, cols, 2)) for c in candidates]
    best = max(darkness)
    # Candidates whose colours agree with the best are indistinguishable by the print.
    tied = [c for c, d in zip(candidates, darkness, strict=True) if d >= best - 1e-6 * abs(best)]
    return min(tied, key=lambda c: float(c[0] @ c[0]))


def _first_square_darkness(grey8: np.ndarray, g: np.ndarray) -> float:
    """How much darker the squares of corner 0's colour are than the others (grey levels)."""
    h, w = grey8.shape
    centres = 0.25 * (g[:-1, :-1] + g[1:, :-1] + g[:-1, 1:] + g[1:, 1:])
    x = np.clip(np.round(centres[..., 0]).astype(int), 0, w - 1)
    y = np.clip(np.round(centres[..., 1]).astype(int), 0, h - 1)
    values = grey8[y, x].astype(np.float64)
    r, c = np.indices(values.shape)
    even = (r + c) % 2 == 0
    if even.all():
        return 0.0
    return float(values[~even].mean() - values[even].mean())


# ChArUco ------------------------------------------------------------------------------
def charuco_board(spec: CharucoSpec) -> cv2.aruco.CharucoBoard:
    """OpenCV's board object for a spec (legacy layout included)."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    board = cv2.aruco.CharucoBoard(
        (spec.cols, spec.rows), spec.square_mm, spec.marker_mm, dictionary
    )
    board.setLegacyPattern(spec.legacy_pattern)
    return board


def _detect_charuco(
    grey: np.ndarray, grey8: np.ndarray, spec: CharucoSpec
) -> BoardDetection | None:
    board = charuco_board(spec)
    detector = cv2.aruco.CharucoDetector(board)
    corners, ids, _, _ = detector.detectBoard(grey8)
    if ids is None or len(ids) < _MIN_CHARUCO_CORNERS:
        return None
    ids = ids.reshape(-1).astype(np.int64)
    q = corners.reshape(-1, 2).astype(np.float64)
    order = np.argsort(ids)
    ids, q = ids[order], q[order]
    # The white squares hold markers from this far (in squares) off their edges.
    margin = 0.5 * (spec.square_mm - spec.marker_mm) / spec.square_mm
    cr = np.stack([ids % spec.inner_cols, ids // spec.inner_cols], 1)
    q, keep = _refine_grid(
        grey, grey8, q, cr, (spec.inner_rows, spec.inner_cols), marker_margin=margin
    )
    if keep.sum() < _MIN_CHARUCO_CORNERS:
        return None
    h, w = grey.shape
    return BoardDetection(q[keep], ids[keep], (w, h))


# refinement of a grid of corners, checked against the grid -------------------------------
def _refine_grid(
    grey: np.ndarray,
    grey8: np.ndarray,
    q_px: np.ndarray,
    cr: np.ndarray,
    shape: tuple[int, int],
    *,
    marker_margin: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``cornerSubPix`` then :func:`refine_corners`, each corner checked against its grid
    neighbours.

    A corner further than ``max(1 px, 0.15 squares)`` from where its neighbours put it
    (a coarse corner too far off for the window, typically at a corner of a small board)
    is started again from that prediction; one that still disagrees is dropped rather
    than returned wrong.

    Parameters
    ----------
    grey, grey8 : ndarray of shape (H, W)
        The image, and its 8-bit copy for OpenCV.
    q_px : ndarray of shape (N, 2), pixels
        Coarse corners.
    cr : ndarray of shape (N, 2), int
        Grid column and row of each corner.
    shape : tuple of int
        (rows, cols) of the grid.
    marker_margin : float, optional
        See :func:`refine_corners` (ChArUco).

    Returns
    -------
    q : ndarray of shape (N, 2), pixels
    keep : ndarray of shape (N,), bool
        Corners to report.
    """
    q = np.asarray(q_px, dtype=np.float64).copy()
    grid = np.full(shape + (2,), np.nan)
    grid[cr[:, 1], cr[:, 0]] = q
    _, _, spacing = _grid_steps(grid)
    spacing = spacing[cr[:, 1], cr[:, 0]]
    keep = np.isfinite(spacing)
    if not keep.any():
        return q, keep
    window = 0.4 if marker_margin is None else 0.8 * marker_margin
    half = int(np.clip(round(window * np.min(spacing[keep])), 2, 15))
    tol = np.maximum(_GRID_TOL_MIN_PX, _GRID_TOL_SQUARES * spacing)

    def subpix(start: np.ndarray) -> np.ndarray:
        return cv2.cornerSubPix(
            grey8, start.astype(np.float32).reshape(-1, 1, 2).copy(), (half, half), (-1, -1),
            _SUBPIX_CRITERIA,
        ).reshape(-1, 2).astype(np.float64)  # fmt: skip

    q[keep] = subpix(q[keep])
    # Corners the window could not bring in: start them again where the others put them.
    suspect = _inconsistent(cr, q, keep, tol)
    if suspect.any():
        pred = _predict_from_neighbours(cr, q, keep & ~suspect)
        restart = suspect & np.all(np.isfinite(pred), axis=1)
        q[restart] = subpix(pred[restart])
        keep &= ~_inconsistent(cr, q, keep, tol)
    grid[:] = np.nan
    grid[cr[keep, 1], cr[keep, 0]] = q[keep]
    step_x, step_y, _ = (a[cr[:, 1], cr[:, 0]] for a in _grid_steps(grid))
    keep &= np.all(np.isfinite(step_x), 1) & np.all(np.isfinite(step_y), 1)
    radius = np.clip(_MODEL_RADIUS_FRACTION * spacing, _MODEL_RADIUS_MIN_PX, _MODEL_RADIUS_MAX_PX)
    q[keep], _ = refine_corners(
        grey, q[keep], step_x[keep], step_y[keep], radius[keep], marker_margin=marker_margin
    )
    keep &= ~_inconsistent(cr, q, keep, tol)
    return q, keep


def _inconsistent(cr: np.ndarray, q: np.ndarray, valid: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Corners (N,) bool too far (> tol) from where their valid neighbours put them.

    Greedy, so that one bad corner does not condemn its neighbours: the worst offender
    is set aside and the predictions are made again without it.
    """
    valid = valid.copy()
    out = np.zeros(valid.shape, bool)
    while True:
        pred = _predict_from_neighbours(cr, q, valid)
        dev = np.linalg.norm(q - pred, axis=1)
        excess = np.where(valid & (dev > tol), dev / tol, 0.0)  # NaN (too few) passes
        if not excess.any():
            return out
        worst = int(np.argmax(excess))
        valid[worst] = False
        out[worst] = True


def _predict_from_neighbours(
    cr: np.ndarray, q: np.ndarray, valid: np.ndarray, reach: int = 2
) -> np.ndarray:
    """Each corner where the homography of its valid grid neighbours (within ``reach``
    rows and columns, itself excluded) puts it: (N, 2) pixels, NaN with fewer than 6.

    One DLT per corner, all at once: corner i's normal matrix is the sum of the
    neighbours' per-point DLT products.
    """
    n = q.shape[0]
    if valid.sum() < 6:
        return np.full((n, 2), np.nan)
    x = cr.astype(np.float64)
    x = (x - x.mean(axis=0)) / max(float(x.std()), 1.0)
    centre = q[valid].mean(axis=0)
    scale = max(float(q[valid].std()), 1e-9)
    u = np.where(valid[:, None], (q - centre) / scale, 0.0)
    one, zero = np.ones(n), np.zeros(n)
    row_u = np.stack([x[:, 0], x[:, 1], one, zero, zero, zero,
                      -u[:, 0] * x[:, 0], -u[:, 0] * x[:, 1], -u[:, 0]], 1)  # fmt: skip
    row_v = np.stack([zero, zero, zero, x[:, 0], x[:, 1], one,
                      -u[:, 1] * x[:, 0], -u[:, 1] * x[:, 1], -u[:, 1]], 1)  # fmt: skip
    products = row_u[:, :, None] * row_u[:, None, :] + row_v[:, :, None] * row_v[:, None, :]
    near = np.all(np.abs(cr[:, None, :] - cr[None, :, :]) <= reach, axis=2) & valid[None, :]
    np.fill_diagonal(near, False)
    normal = np.einsum("ij,jkl->ikl", near.astype(np.float64), products)
    _, vectors = np.linalg.eigh(normal)
    Hs = vectors[:, :, 0].reshape(n, 3, 3)
    p = np.einsum("nij,nj->ni", Hs, np.concatenate([x, one[:, None]], axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = p[:, :2] / p[:, 2:] * scale + centre
    pred[near.sum(axis=1) < 6] = np.nan
    return pred


# sub-pixel refinement by a corner model -----------------------------------------------
def refine_corners(
    grey: np.ndarray,
    q_px: np.ndarray,
    e_x: np.ndarray,
    e_y: np.ndarray,
    radius_px: np.ndarray,
    *,
    marker_margin: float | None = None,
) -> np.ndarray:
    """Refine chessboard corners by fitting a blurred two-edge model to their pixels.

    Around each corner the image is modelled as ``a + b * erf(d1 / (sqrt(2) s)) *
    erf(d2 / (sqrt(2) s))`` with ``d1, d2`` the signed distances to the two edges that
    cross at the corner (independent directions, so perspective is allowed) and ``s``
    the blur; the corner, both edge angles, ``s``, ``a`` and ``b`` are fitted by
    Levenberg-Marquardt over the pixels within ``radius_px``, all corners at once. The
    model is point-symmetric about the corner, as the printed corner is, so blur,
    gamma and mismatch of the model's shape do not move the fitted centre to first
    order.

    Parameters
    ----------
    grey : ndarray of shape (H, W), uint8 or uint16
        The image.
    q_px : ndarray of shape (N, 2), float64, pixels
        Starting corners, within about a pixel of the truth (``cornerSubPix``'s).
    e_x, e_y : ndarray of shape (N, 2), float64, pixels
        The grid's one-square steps along its columns and rows at each corner (only
        their directions matter without ``marker_margin``).
    radius_px : ndarray of shape (N,), float64, pixels
        Fit radius per corner; keep it below the distance to the neighbouring corners.
    marker_margin : float, optional
        For ChArUco: the white squares carry markers from this far (in squares) off
        their edges, so only the black squares and the white strips along the edges
        take part in the fit.

    Returns
    -------
    q : ndarray of shape (N, 2), float64, pixels
        Refined corners; a corner whose fit fails (moves by more than half its radius,
        or loses the edges' contrast) keeps its starting position.
    fitted : ndarray of shape (N,), bool
        Whether each corner's fit succeeded.
    """
    q0 = np.asarray(q_px, dtype=np.float64).reshape(-1, 2)
    n = q0.shape[0]
    if n == 0:
        return q0.copy(), np.zeros(0, bool)
    h, w = grey.shape
    radius = np.asarray(radius_px, dtype=np.float64).reshape(n)
    reach = int(np.ceil(radius.max()))
    offsets = np.arange(-reach, reach + 1)
    oy, ox = np.meshgrid(offsets, offsets, indexing="ij")
    keep = ox**2 + oy**2 <= (reach + 0.5) ** 2
    ox, oy = ox[keep], oy[keep]
    base = np.round(q0).astype(np.int64)
    px = base[:, :1] + ox
    py = base[:, 1:] + oy
    inside = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    values = grey[np.clip(py, 0, h - 1), np.clip(px, 0, w - 1)].astype(np.float64)
    # Pixel coordinates relative to the start, so the fit works on small numbers.
    rx0 = px - q0[:, :1]
    ry0 = py - q0[:, 1:]
    in_reach = (rx0**2 + ry0**2 <= radius[:, None] ** 2) & inside
    if marker_margin is not None:
        in_reach &= _off_markers(values, rx0, ry0, e_x, e_y, in_reach, marker_margin)
    disc_values = values
    # Only the pixels within each corner's own radius take part: gather them to the
    # front and drop the columns no corner uses (radii differ across a foreshortened
    # face, and the disc is the largest one's).
    used = int(in_reach.sum(axis=1).max())
    if used < in_reach.shape[1]:
        order = np.argsort(~in_reach, axis=1, kind="stable")[:, :used]
        values = np.take_along_axis(values, order, axis=1)
        rx0 = np.take_along_axis(rx0, order, axis=1)
        ry0 = np.take_along_axis(ry0, order, axis=1)
        in_reach = np.take_along_axis(in_reach, order, axis=1)
    weight = in_reach.astype(np.float64)

    theta1 = np.arctan2(e_x[:, 1], e_x[:, 0])
    theta2 = np.arctan2(e_y[:, 1], e_y[:, 0])
    offset = (values * weight).sum(1) / np.maximum(weight.sum(1), 1.0)
    params = np.stack(
        [np.zeros(n), np.zeros(n), theta1, theta2, np.ones(n), offset, np.zeros(n)], 1
    )
    terms = _corner_model_terms(params, rx0, ry0)  # independent of the levels a, b
    prod = terms[0] * terms[1]
    params[:, 6] = ((values - offset[:, None]) * prod * weight).sum(1) / np.maximum(
        (prod * prod * weight).sum(1), 1e-12
    )
    residual = values - (params[:, 5:6] + params[:, 6:7] * prod)
    jac = _corner_jacobian(params, terms)
    cost = (residual * residual * weight).sum(1)
    damping = np.full(n, 1e-3)
    eye = np.eye(7)
    active = np.arange(n)  # corners still moving: converged ones drop out
    for _ in range(_MODEL_ITERATIONS):
        jac_a, weight_a = jac[active], weight[active]
        jw = jac_a * weight_a[:, None, :]
        jtj = np.matmul(jw, jac_a.transpose(0, 2, 1))
        jtr = np.matmul(jw, residual[active][:, :, None])[:, :, 0]
        diag = np.diagonal(jtj, axis1=1, axis2=2)
        lhs = jtj + damping[active, None, None] * (diag[:, :, None] * eye + 1e-9 * eye)
        try:
            step = np.linalg.solve(lhs, jtr[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            break
        trial = params[active] + step
        trial[:, 4] = np.abs(trial[:, 4])
        trial_residual, terms = _corner_residual(trial, rx0[active], ry0[active], values[active])
        trial_cost = (trial_residual * trial_residual * weight_a).sum(1)
        better = trial_cost < cost[active]
        moved = active[better]
        params[moved] = trial[better]
        cost[moved] = trial_cost[better]
        residual[moved] = trial_residual[better]
        damping[active] = np.where(better, damping[active] * 0.3, damping[active] * 10.0)
        converged = better & (np.abs(step[:, :2]).max(axis=1) < _MODEL_STEP_TOL_PX)
        going_on = ~converged & (damping[active] < 1e8)
        # A new Jacobian only where the fit goes on from a new point.
        renew = np.flatnonzero(better & going_on)
        if renew.size:
            jac[active[renew]] = _corner_jacobian(trial[renew], tuple(x[renew] for x in terms))
        active = active[going_on]
        if active.size == 0:
            break

    shift = np.hypot(params[:, 0], params[:, 1])
    contrast = np.abs(params[:, 6])
    ok = (
        np.all(np.isfinite(params), axis=1)
        & (shift < 0.5 * radius)
        & (contrast > 0.1 * _robust_range(disc_values))
        & (params[:, 4] < radius)
    )
    q = q0.copy()
    q[ok] += params[ok, :2]
    return q, ok


def _off_markers(
    values: np.ndarray,
    rx: np.ndarray,
    ry: np.ndarray,
    e_x: np.ndarray,
    e_y: np.ndarray,
    in_reach: np.ndarray,
    margin: float,
) -> np.ndarray:
    """Pixels (N, P) in a black square or within ``margin`` squares of an edge."""
    A = np.stack([e_x, e_y], axis=2)  # (N, 2, 2): grid units -> pixels
    Ainv = np.linalg.inv(A)
    a = Ainv[:, 0, :1] * rx + Ainv[:, 0, 1:] * ry
    b = Ainv[:, 1, :1] * rx + Ainv[:, 1, 1:] * ry
    near_edge = np.minimum(np.abs(a), np.abs(b)) < 0.8 * margin
    same_sign = a * b > 0
    far = ~near_edge & in_reach
    mean_same = (values * (far & same_sign)).sum(1) / np.maximum((far & same_sign).sum(1), 1)
    mean_other = (values * (far & ~same_sign)).sum(1) / np.maximum((far & ~same_sign).sum(1), 1)
    black_same = (mean_same < mean_other)[:, None]
    return near_edge | (same_sign == black_same)


def _robust_range(values: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(values, [5, 95], axis=1)
    return 0.5 * (hi - lo)


def _corner_model_terms(params: np.ndarray, rx0: np.ndarray, ry0: np.ndarray) -> tuple:
    rx = rx0 - params[:, :1]
    ry = ry0 - params[:, 1:2]
    s1, c1 = np.sin(params[:, 2:3]), np.cos(params[:, 2:3])
    s2, c2 = np.sin(params[:, 3:4]), np.cos(params[:, 3:4])
    d1 = c1 * ry - s1 * rx
    d2 = c2 * ry - s2 * rx
    scale = 1.0 / (_SQRT2 * params[:, 4:5])
    z1 = d1 * scale
    z2 = d2 * scale
    return erf(z1), erf(z2), z1, z2, d1, d2, rx, ry, s1, c1, s2, c2


def _corner_residual(
    params: np.ndarray, rx0: np.ndarray, ry0: np.ndarray, values: np.ndarray
) -> tuple[np.ndarray, tuple]:
    """Residual (values - model) (N, P) and the model terms the Jacobian reuses."""
    terms = _corner_model_terms(params, rx0, ry0)
    return values - (params[:, 5:6] + params[:, 6:7] * (terms[0] * terms[1])), terms


def _corner_jacobian(params: np.ndarray, terms: tuple) -> np.ndarray:
    """The model's Jacobian (N, 7, P) from its terms (parameters first: each one's
    derivatives over the pixels are contiguous)."""
    e1, e2, z1, z2, d1, d2, rx, ry, s1, c1, s2, c2 = terms
    sigma = params[:, 4:5]
    b = params[:, 6:7]
    g1 = _SQRT2_OVER_PI * np.exp(-z1 * z1) / sigma  # d erf(d1 / (sqrt2 s)) / d d1
    g2 = _SQRT2_OVER_PI * np.exp(-z2 * z2) / sigma
    ge1 = g1 * e2
    ge2 = e1 * g2
    jac = np.empty((e1.shape[0], 7, e1.shape[1]))
    jac[:, 0] = b * (ge1 * s1 + ge2 * s2)
    jac[:, 1] = -b * (ge1 * c1 + ge2 * c2)
    jac[:, 2] = -b * ge1 * (c1 * rx + s1 * ry)
    jac[:, 3] = -b * ge2 * (c2 * rx + s2 * ry)
    jac[:, 4] = -b * (ge1 * d1 + ge2 * d2) / sigma
    jac[:, 5] = 1.0
    jac[:, 6] = e1 * e2
    return jac
