"""Plane-to-image homographies of a flag face: fitted to face points (mm) and their
image points (px), applied, and the image steps of one chessboard square."""

from __future__ import annotations

import cv2
import numpy as np


def fit_homography(src_mm: np.ndarray, dst_px: np.ndarray) -> np.ndarray | None:
    """Least-squares homography face mm -> pixels (affine from exactly 3 points)."""
    if src_mm.shape[0] == 3:
        A = cv2.getAffineTransform(src_mm.astype(np.float32), dst_px.astype(np.float32))
        return np.vstack([A, [0.0, 0.0, 1.0]])
    if src_mm.shape[0] < 4:
        return None
    return _dlt(src_mm, dst_px)


def _normaliser(p: np.ndarray) -> np.ndarray:
    c = p.mean(axis=0)
    d = p - c
    scale = np.sqrt(2.0) / max(float(np.sqrt((d * d).sum(axis=1)).mean()), 1e-12)
    return np.array([[scale, 0, -scale * c[0]], [0, scale, -scale * c[1]], [0, 0, 1.0]])


def _dlt(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """Normalised DLT homography src -> dst (Hartley), 3 x 3; None when degenerate.

    A tenth of ``cv2.findHomography``'s cost here (no iterative refinement; with
    normalised coordinates the algebraic and geometric optima agree to far below the
    corners' noise on grids like these)."""
    Ts, Td = _normaliser(src), _normaliser(dst)
    a = src @ Ts[:2, :2].T + Ts[:2, 2]
    b = dst @ Td[:2, :2].T + Td[:2, 2]
    n = a.shape[0]
    # Rows (a, 1, 0, 0, 0, -b_u a, -b_u) and (0, 0, 0, a, 1, -b_v a, -b_v).
    A = np.zeros((2 * n, 9))
    A[:n, 0:2] = a
    A[:n, 2] = 1.0
    A[n:, 3:5] = a
    A[n:, 5] = 1.0
    A[:n, 6:8] = -b[:, :1] * a
    A[n:, 6:8] = -b[:, 1:] * a
    A[:n, 8] = -b[:, 0]
    A[n:, 8] = -b[:, 1]
    values, vectors = np.linalg.eigh(A.T @ A)
    if values[1] < 1e-12 * values[-1]:  # a second null direction: degenerate points
        return None
    H = np.linalg.inv(Td) @ vectors[:, 0].reshape(3, 3) @ Ts
    if not np.all(np.isfinite(H)) or abs(H[2, 2]) < 1e-15:
        return None
    return H / H[2, 2]


def apply_homography(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
    r = p @ H[:, :2].T + H[:, 2]
    return r[:, :2] / r[:, 2:]


def square_steps(
    H: np.ndarray, p_mm: np.ndarray, square_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    """One-square image steps along i and j at face points: (N, 2) each, pixels."""
    h = 0.5 * square_mm
    n = p_mm.shape[0]
    shifts = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    ends = apply_homography(H, (p_mm[None] + shifts[:, None]).reshape(-1, 2))
    return ends[:n] - ends[n : 2 * n], ends[2 * n : 3 * n] - ends[3 * n :]


def predict_with_steps(
    H: np.ndarray, p_mm: np.ndarray, square_mm: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image points (N, 2) of face points and the one-square steps there (as
    :func:`square_steps`), all by one mapping."""
    h = 0.5 * square_mm
    n = p_mm.shape[0]
    shifts = np.array([[0.0, 0.0], [h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
    q = apply_homography(H, (p_mm[None] + shifts[:, None]).reshape(-1, 2)).reshape(5, n, 2)
    return q[0], q[1] - q[2], q[3] - q[4]
