"""Stereo geometry on pixels: triangulation of correspondences, distance to epipolar lines.

The pixels are those the cameras see (distorted); each camera's model removes its lens
distortion first, then the pure geometry of :mod:`probescan.geometry.triangulation` works
on ideal normalised coordinates. Residuals are reported in pixels of the ideal pinhole
camera with the same K (the "undistorted pixels").
"""

from __future__ import annotations

import numpy as np

from probescan.camera.model import StereoRig
from probescan.camera.rays import ideal_coordinates
from probescan.errors import InputError
from probescan.geometry.triangulation import Triangulation, triangulate


def _normalised_pair(
    rig: StereoRig,
    q_left_px: np.ndarray,
    q_right_px: np.ndarray,
    *,
    cached: bool = False,
    workers: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    ql = np.asarray(q_left_px, dtype=np.float64)
    qr = np.asarray(q_right_px, dtype=np.float64)
    for name, q in (("q_left_px", ql), ("q_right_px", qr)):
        if q.ndim != 2 or q.shape[1] != 2:
            raise InputError(name, f"expected pixels of shape (N, 2), got {q.shape}")
    if ql.shape != qr.shape:
        raise InputError("q_right_px", f"has {qr.shape[0]} points, q_left_px has {ql.shape[0]}")
    if cached:
        return (
            ideal_coordinates(rig.left, ql, workers=workers),
            ideal_coordinates(rig.right, qr, workers=workers),
        )
    return rig.left.unproject(ql)[:, :2], rig.right.unproject(qr)[:, :2]


def triangulate_pixels(
    rig: StereoRig,
    q_left_px: np.ndarray,
    q_right_px: np.ndarray,
    *,
    method: str = "refined",
    workers: int | None = None,
) -> Triangulation:
    """3-D points from corresponding pixels of the two cameras.

    Parameters
    ----------
    rig : StereoRig
    q_left_px, q_right_px : ndarray of shape (N, 2), float64, pixels
        The same points as seen (distorted) by the left and right cameras.
    method : {"refined", "optimal", "midpoint"}
        :data:`probescan.geometry.triangulation.METHODS`. ``refined`` undistorts each pixel
        by the camera model (:meth:`~probescan.camera.model.Camera.unproject`); ``optimal``,
        for many points (a scan), through the cached per-pixel grids of
        :func:`~probescan.camera.rays.ideal_coordinates` (pixels outside the image are then
        invalid); both reach the minimum of the reprojection error.
    workers : int, optional
        Threads of ``optimal`` (:func:`probescan._workers.resolve_workers`).

    Returns
    -------
    Triangulation
        ``p`` (N, 3) in mm in the left camera's frame (``cam_left``, the scanner's
        ``world``); ``reprojection_px`` (N, 2) its residual lengths in the left and right
        undistorted pixels; ``valid`` False where a pixel cannot be undistorted, the rays
        are parallel or the point is behind a camera.
    """
    x_left, x_right = _normalised_pair(
        rig, q_left_px, q_right_px, cached=method == "optimal", workers=workers
    )
    T = rig.T_right_left
    return triangulate(
        x_left, x_right, T.R, T.t, K_left=rig.left.K, K_right=rig.right.K, method=method,
        workers=workers,
    )  # fmt: skip


def epipolar_distance_px(
    rig: StereoRig, q_left_px: np.ndarray, q_right_px: np.ndarray
) -> np.ndarray:
    """Distance of each right pixel to the epipolar line of its left pixel.

    Parameters
    ----------
    rig : StereoRig
    q_left_px, q_right_px : ndarray of shape (N, 2), float64, pixels
        Putative correspondences as seen (distorted) by the two cameras.

    Returns
    -------
    ndarray of shape (N,), float64, pixels
        Unsigned distance, in undistorted pixels of the right camera, of the right point to
        the line ``F q_left``; NaN where a pixel cannot be undistorted. With a good
        calibration and true correspondences it is of the order of the detection noise.
    """
    x_left, x_right = _normalised_pair(rig, q_left_px, q_right_px)
    T = rig.T_right_left
    tx = np.array([[0.0, -T.t[2], T.t[1]], [T.t[2], 0.0, -T.t[0]], [-T.t[1], T.t[0], 0.0]])
    E = tx @ T.R
    n = x_left.shape[0]
    lines = np.concatenate([x_left, np.ones((n, 1))], axis=1) @ E.T  # right normalised plane
    lines_px = lines @ np.linalg.inv(rig.right.K)  # l_px = K^-T l, one row per point
    q_right_ideal = np.concatenate([x_right, np.ones((n, 1))], axis=1) @ rig.right.K.T
    return np.abs((lines_px * q_right_ideal).sum(1)) / np.hypot(lines_px[:, 0], lines_px[:, 1])
