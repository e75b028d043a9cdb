"""Array kernels the renderer's stages share: row-wise dot products, rigid maps and
bilinear look-ups of large point arrays (written by columns: faster than matmul with a
transposed 3x3 and free of BLAS threads, which stall when cores are shared)."""

from __future__ import annotations

import numpy as np

from probescan.geometry.transform import RigidTransform


def affine(R: np.ndarray, t: np.ndarray | None, p: np.ndarray) -> np.ndarray:
    """``p @ R.T + t`` (``t`` None: no translation) of points ``p`` (N, 3): (N, 3) float64."""
    out = np.empty_like(p, dtype=np.float64)
    for i in range(3):
        out[:, i] = p[:, 0] * R[i, 0] + p[:, 1] * R[i, 1] + p[:, 2] * R[i, 2]
        if t is not None:
            out[:, i] += t[i]
    return out


def apply_rigid(T: RigidTransform, p: np.ndarray) -> np.ndarray:
    """``T`` applied to points ``p`` (N, 3): (N, 3) float64."""
    return affine(T.R, T.t, p)


def rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products of the rows of ``a`` and ``b`` (N, 3): (N,)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear look-up of ``img`` at pixel coordinates (x, y), pixel centres at integers.

    Coordinates are clamped to the image, so a look-up far outside returns the border
    pixels' value (callers pad with zeros where outside must be dark).
    """
    h, w = img.shape
    xc = np.clip(x, 0.0, w - 1.0)
    yc = np.clip(y, 0.0, h - 1.0)
    x0 = np.minimum(xc.astype(np.int64), w - 2)
    y0 = np.minimum(yc.astype(np.int64), h - 2)
    fx = xc - x0
    fy = yc - y0
    flat = img.ravel()
    i = y0 * w + x0
    top = flat[i] + fx * (flat[i + 1] - flat[i])
    bottom = flat[i + w] + fx * (flat[i + w + 1] - flat[i + w])
    return top + fy * (bottom - top)
