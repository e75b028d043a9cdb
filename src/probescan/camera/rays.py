"""Pixel rays: the ideal (undistorted) normalised coordinates of pixels, for many points.

The coordinates of every pixel centre are computed once per camera model and cached; a
sub-pixel point is interpolated between its four pixel centres (:func:`ideal_coordinates`).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from probescan._workers import in_chunks
from probescan.camera.model import Camera

# OpenCV's undistortion iterations: a fixed few first (converged for most lenses), then
# many with its own convergence test for the pixels still short of it
_UNDISTORT_FAST = (cv2.TERM_CRITERIA_COUNT, 10, 0.0)
_UNDISTORT_LONG = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)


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
    the lenses of the paper's rig (tests/camera/test_rays.py checks it
    against :meth:`Camera.unproject`).

    Parameters
    ----------
    camera : Camera
    q_px : ndarray of shape (N, 2), float64, pixels
        Distorted pixel positions inside the image (``0 <= x <= w - 1``, same for y).
    workers : int, optional
        Threads (:func:`probescan._workers.resolve_workers`).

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
