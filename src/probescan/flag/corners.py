"""Sub-pixel chessboard corners of a flag face: coarse search, model fit, polarity.

Two steps, as for the calibration boards (:mod:`probescan.camera.detection`, whose model
fit is reused here rather than copied):

1. :func:`coarse_corners`: OpenCV's ``cornerSubPix`` (gradient orthogonality) in a window
   of about a third of a square, to pull a predicted corner (a few pixels off) onto the
   saddle;
2. :func:`fine_corners`: the blurred two-edge saddle model ``a + b erf(d1/s') erf(d2/s')``
   fitted by Levenberg-Marquardt to the pixels within 0.35 squares, both edge directions
   free (perspective), all corners at once. On rendered faces it lands several times
   closer to the truth than ``cornerSubPix`` (docs/flag.md).

:func:`saddle_polarity` tells which diagonal of a corner is dark; the detector checks it
against the grid index so that a corner one square off is never given the wrong index.
"""

from __future__ import annotations

import cv2
import numpy as np

from probescan.camera.detection import refine_corners

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-2)
_MODEL_RADIUS_FRACTION = 0.35
_MODEL_RADIUS_MIN_PX = 2.5
_MODEL_RADIUS_MAX_PX = 8.0


def coarse_corners(grey: np.ndarray, q_px: np.ndarray, half_window_px: int) -> np.ndarray:
    """Corners pulled onto the nearest saddle by ``cornerSubPix``.

    Parameters
    ----------
    grey : ndarray of shape (H, W), uint8 or float32
    q_px : ndarray of shape (N, 2), float64, pixels
        Predicted corners.
    half_window_px : int
        Half side of the search window (keep it below half a square).

    Returns
    -------
    ndarray of shape (N, 2), float64, pixels
    """
    q = np.asarray(q_px, dtype=np.float32).reshape(-1, 1, 2)
    if q.shape[0] == 0:
        return np.zeros((0, 2))
    h, w = grey.shape
    margin = half_window_px + 2
    inside = (
        (q[:, 0, 0] >= margin)
        & (q[:, 0, 0] < w - margin)
        & (q[:, 0, 1] >= margin)
        & (q[:, 0, 1] < h - margin)
    )
    out = q.reshape(-1, 2).astype(np.float64)
    out[~inside] = np.nan
    if inside.any():
        hw = int(max(2, half_window_px))
        refined = cv2.cornerSubPix(
            grey, q[inside].copy(), (hw, hw), (-1, -1), _SUBPIX_CRITERIA
        ).reshape(-1, 2)
        out[inside] = refined
    return out


def fine_corners(
    grey: np.ndarray, q_px: np.ndarray, e_x: np.ndarray, e_y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Corners refined by the blurred saddle-model fit.

    Parameters
    ----------
    grey : ndarray of shape (H, W)
    q_px : ndarray of shape (N, 2), float64, pixels
        Starting corners within about a pixel (``coarse_corners``).
    e_x, e_y : ndarray of shape (N, 2), float64, pixels
        One-square steps of the grid along its i and j directions at each corner.

    Returns
    -------
    q : ndarray of shape (N, 2), float64, pixels
    fitted : ndarray of shape (N,), bool
        False where the fit failed (the corner keeps its start).
    """
    q0 = np.asarray(q_px, dtype=np.float64).reshape(-1, 2)
    spacing = np.minimum(np.linalg.norm(e_x, axis=1), np.linalg.norm(e_y, axis=1))
    radius = np.clip(_MODEL_RADIUS_FRACTION * spacing, _MODEL_RADIUS_MIN_PX, _MODEL_RADIUS_MAX_PX)
    return refine_corners(grey, q0, e_x, e_y, radius)


def grid_steps(q_px: np.ndarray, grid_ij: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-square steps along i and j at each corner of a grid, from its neighbours.

    Parameters
    ----------
    q_px : ndarray of shape (N, 2), pixels
    grid_ij : ndarray of shape (N, 2), int
        Grid index of each corner.

    Returns
    -------
    e_x, e_y : ndarray of shape (N, 2), pixels
        Central differences where both neighbours exist, one-sided otherwise; NaN for a
        corner with no neighbour along that axis.
    """
    q = np.asarray(q_px, dtype=np.float64)
    ij = np.asarray(grid_ij)
    lookup = {(int(i), int(j)): k for k, (i, j) in enumerate(ij)}
    steps = []
    for di, dj in ((1, 0), (0, 1)):
        out = np.full(q.shape, np.nan)
        for k, (i, j) in enumerate(ij):
            fwd = lookup.get((int(i) + di, int(j) + dj))
            bwd = lookup.get((int(i) - di, int(j) - dj))
            if fwd is not None and bwd is not None:
                out[k] = 0.5 * (q[fwd] - q[bwd])
            elif fwd is not None:
                out[k] = q[fwd] - q[k]
            elif bwd is not None:
                out[k] = q[k] - q[bwd]
        steps.append(out)
    return steps[0], steps[1]


def bilinear(grey: np.ndarray, q_px: np.ndarray) -> np.ndarray:
    """Grey values at sub-pixel points, shape (...,), NaN outside the image.

    Parameters
    ----------
    grey : ndarray of shape (H, W)
    q_px : ndarray of shape (..., 2), pixels (pixel-centre origin)
    """
    q = np.asarray(q_px, dtype=np.float64)
    h, w = grey.shape
    x, y = q[..., 0], q[..., 1]
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)  # False for NaN
    x = np.clip(np.where(inside, x, 0.0), 0, w - 1.000001)
    y = np.clip(np.where(inside, y, 0.0), 0, h - 1.000001)
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    g = grey
    v = (
        g[y0, x0] * (1 - fx) * (1 - fy)
        + g[y0, x0 + 1] * fx * (1 - fy)
        + g[y0 + 1, x0] * (1 - fx) * fy
        + g[y0 + 1, x0 + 1] * fx * fy
    )
    return np.where(inside, v, np.nan)


def saddle_polarity(
    grey: np.ndarray, q_px: np.ndarray, e_x: np.ndarray, e_y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Which diagonal of each corner is dark, and how clearly.

    The grey level is sampled at 0.3 squares from the corner in the four quadrants.

    Returns
    -------
    polarity : ndarray of shape (N,), float64
        Mean of the quadrants along ``e_x + e_y`` minus the mean along ``e_x - e_y``
        (negative when the squares up-left and down-right of the corner are dark).
    contrast : ndarray of shape (N,), float64
        |polarity| over the spread within each pair of opposite quadrants: well above 1
        for a true saddle, near or below 1 for an edge, a blob or flat paper.
    """
    q = np.asarray(q_px, dtype=np.float64).reshape(-1, 1, 2)
    d1 = (0.3 * (e_x + e_y))[:, None, :]
    d2 = (0.3 * (e_x - e_y))[:, None, :]
    pts = np.concatenate([q + d1, q - d1, q + d2, q - d2], axis=1)
    v = bilinear(grey, pts)
    a = 0.5 * (v[:, 0] + v[:, 1])
    b = 0.5 * (v[:, 2] + v[:, 3])
    spread = np.abs(v[:, 0] - v[:, 1]) + np.abs(v[:, 2] - v[:, 3])
    polarity = a - b
    with np.errstate(divide="ignore", invalid="ignore"):
        contrast = np.abs(polarity) / (spread + 1e-6 * (np.abs(a) + np.abs(b)) + 1e-12)
    return polarity, np.nan_to_num(contrast, nan=0.0)
