"""The calibration board's out-of-plane shape, estimated from the views that calibrate with it.

A printed board is never flat: a 0.05 mm bow over a 150 mm board moves the corners out of
the plane the nominal model assumes, and a calibration that trusts the flat model bends
focal lengths and the baseline to absorb it (mrcal's lesson). The board's shape is modelled
as a smooth surface over the print, in the board frame (z into the board)::

    z(u, v) = c0 b0(u, v) + c1 b1(u, v) + c2 b2(u, v)

with u, v in [-1, 1] over the inner corners and b0, b1, b2 the bow along x (u^2), the bow
along y (v^2) and the twist (u v), each minus its least-squares plane over the corners
(a plane is a pose, which the views' poses already carry). One shape serves every view of
one calibration: the board is the same physical object in all of them.

The coefficients are found by Gauss-Newton steps on the reprojection residuals of all
views of both cameras with the cameras and board poses held, alternated with the cameras'
re-calibration on the shaped board (:func:`probescan.camera.calibration.calibrate_stereo`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from probescan.camera.boards import BoardSpec
from probescan.camera.model import Camera


@dataclass(frozen=True)
class BoardShape:
    """The board's deviation from flat.

    Attributes
    ----------
    coefficients_mm : ndarray of shape (3,), float64, mm
        Bow along x, bow along y, twist (module docstring).
    """

    coefficients_mm: np.ndarray

    def deviation_mm(self, spec: BoardSpec, corner_ids: np.ndarray | None = None) -> np.ndarray:
        """z of the given corners (all of the board's inner corners by default), shape (N,)."""
        basis = shape_basis(spec)
        if corner_ids is not None:
            basis = basis[np.asarray(corner_ids)]
        return basis @ self.coefficients_mm

    def object_points(self, spec: BoardSpec, corner_ids: np.ndarray) -> np.ndarray:
        """The shaped board's corners in the board frame, shape (N, 3), float64, mm."""
        p = spec.object_points()[np.asarray(corner_ids)].astype(np.float64)
        p[:, 2] += self.deviation_mm(spec, corner_ids)
        return p

    def peak_to_valley_mm(self, spec: BoardSpec) -> float:
        """Flatness deviation over the inner corners, mm."""
        z = self.deviation_mm(spec)
        return float(z.max() - z.min())


FLAT = BoardShape(np.zeros(3))


def shape_basis(spec: BoardSpec) -> np.ndarray:
    """The three shape functions at every inner corner, shape (n_corners, 3), dimensionless.

    Each column peaks at a few tenths to one; the least-squares plane through the corners
    is removed from each.
    """
    xy = spec.object_points()[:, :2].astype(np.float64)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    uv = 2 * (xy - lo) / np.maximum(hi - lo, 1e-12) - 1
    u, v = uv[:, 0], uv[:, 1]
    raw = np.stack([u * u, v * v, u * v], axis=1)
    plane = np.column_stack([np.ones_like(u), u, v])
    coef, *_ = np.linalg.lstsq(plane, raw, rcond=None)
    return raw - plane @ coef


@dataclass(frozen=True)
class ShapeView:
    """One view of the board by one calibrated camera.

    Attributes
    ----------
    camera : Camera
    rvec, tvec : ndarray of shape (3,)
        Board-to-camera pose (OpenCV's), tvec in mm.
    corner_ids : ndarray of shape (N,), int
    q_px : ndarray of shape (N, 2), float64, pixels
        The detected corners.
    """

    camera: Camera
    rvec: np.ndarray
    tvec: np.ndarray
    corner_ids: np.ndarray
    q_px: np.ndarray


def refine_board_shape(
    spec: BoardSpec, views: Sequence[ShapeView], shape: BoardShape = FLAT
) -> BoardShape:
    """One Gauss-Newton step of the board shape with cameras and poses held.

    Parameters
    ----------
    spec : ChessboardSpec or CharucoSpec
    views : sequence of ShapeView
        Every view of both cameras, with the poses fitted on the board of ``shape``.
    shape : BoardShape
        The current estimate.

    Returns
    -------
    BoardShape
        The updated estimate.
    """
    basis = shape_basis(spec)
    step_mm = 0.01  # for the z-derivative of the projection: the model is smooth at this scale
    rows, rhs = [], []
    for view in views:
        p = shape.object_points(spec, view.corner_ids)
        q0 = _project(view, p)
        p[:, 2] += step_mm
        dq_dz = (_project(view, p) - q0) / step_mm  # (N, 2)
        rows.append((dq_dz[:, :, None] * basis[view.corner_ids][:, None, :]).reshape(-1, 3))
        rhs.append((view.q_px - q0).reshape(-1))
    delta, *_ = np.linalg.lstsq(np.concatenate(rows), np.concatenate(rhs), rcond=None)
    return BoardShape(shape.coefficients_mm + delta)


def _project(view: ShapeView, p_board: np.ndarray) -> np.ndarray:
    q, _ = cv2.projectPoints(
        p_board, view.rvec, view.tvec, view.camera.K, view.camera.dist.astype(np.float64)
    )
    return q.reshape(-1, 2)
