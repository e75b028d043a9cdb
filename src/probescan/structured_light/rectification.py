"""The rig's rectification: a common orientation of both cameras in which epipolar lines
are image rows, and decoded maps resampled into it."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from probescan.camera.model import StereoRig
from probescan.errors import EstimationError
from probescan.structured_light.matches import affine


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
