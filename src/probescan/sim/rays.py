"""The rays of a virtual camera's pixels: every pixel centre unprojected once through the
camera's own distortion model, with the derivative that places sub-pixel samples, cached
per camera model and shared by threads."""

from __future__ import annotations

import collections
import threading

import numpy as np

from probescan.camera.model import Camera
from probescan.sim.rig import SimCamera

_MAP_CHUNK_PIXELS = 1 << 19
_UNPROJECT_TOL_PX = 1e-9
_UNPROJECT_MAX_ITER = 40


def _unproject_fast(camera: Camera, q_px: np.ndarray) -> np.ndarray:
    """:meth:`Camera.unproject`, iterating the camera's own distortion model only until it
    is converged to 1e-9 px (Camera.unproject always runs 40 iterations)."""
    xd = camera.pixels_to_normalized(q_px)
    x = xd.copy()
    scale = max(camera.fx, camera.fy)
    for _ in range(_UNPROJECT_MAX_ITER):
        err = camera.distort_normalized(x) - xd
        x -= err
        if np.abs(err).max() * scale < _UNPROJECT_TOL_PX:
            break
    residual_px = np.linalg.norm(camera.distort_normalized(x) - xd, axis=-1) * scale
    x[residual_px > 1e-3] = np.nan
    return np.concatenate([x, np.ones((len(x), 1))], axis=1)


def _compute_ray_maps(camera: Camera):
    w, h = camera.image_size
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    q = np.stack([xs.ravel(), ys.ravel()], axis=1)
    centre = np.empty((len(q), 2))
    n = _MAP_CHUNK_PIXELS
    for s in range(0, len(q), n):
        centre[s : s + n] = _unproject_fast(camera, q[s : s + n])[:, :2]
    # d(ideal)/d(pixel) = inverse(d(distorted)/d(ideal)) @ d(distorted)/d(pixel), the first
    # by central differences of the camera's own distortion model
    eps = 1e-6
    J_dist = np.empty((len(q), 2, 2))
    for k in range(2):
        step = np.zeros(2)
        step[k] = eps
        J_dist[:, :, k] = (
            camera.distort_normalized(centre + step) - camera.distort_normalized(centre - step)
        ) / (2 * eps)
    d_pix = np.linalg.inv(camera.K[:2, :2])
    J = np.linalg.solve(J_dist, np.broadcast_to(d_pix, J_dist.shape))
    cos4 = (1.0 / (1.0 + np.sum(centre**2, axis=1)) ** 2).reshape(h, w)
    for a in (centre, J, cos4):
        a.setflags(write=False)
    return centre, J, cos4


_RAY_MAP_CACHE_BYTES = 1 << 30
"""The ray maps kept, in bytes (64 MB a 1600x1200 camera; a region of interest's camera a
few MB): the full cameras of a session and every window camera of a tip calibration."""


class _KeptArrays:
    """Least recently used arrays (tuples of them) computed by ``compute(item)`` under
    ``key(item)``, bounded by their size in bytes, shared by threads (an item's arrays are
    computed once even when two threads ask for them at once)."""

    def __init__(self, max_bytes: int, compute, key):
        self.max_bytes = max_bytes
        self.compute = compute
        self.key = key
        self.kept: collections.OrderedDict = collections.OrderedDict()
        self.lock = threading.Lock()
        self.pending: dict = {}

    def get(self, item):
        key = self.key(item)
        with self.lock:
            if key in self.kept:
                self.kept.move_to_end(key)
                return self.kept[key]
            event = self.pending.get(key)
            owner = event is None
            if owner:
                event = self.pending[key] = threading.Event()
        if not owner:
            event.wait()
            return self.get(item)
        try:
            arrays = self.compute(item)
            with self.lock:
                self.kept[key] = arrays
                while (
                    len(self.kept) > 1
                    and sum(a.nbytes for m in self.kept.values() for a in m) > self.max_bytes
                ):
                    self.kept.popitem(last=False)
            return arrays
        finally:
            with self.lock:
                del self.pending[key]
            event.set()


def _camera_key(camera: Camera) -> tuple:
    return (camera.K.tobytes(), camera.dist.tobytes(), tuple(camera.image_size))


_RAY_MAPS = _KeptArrays(_RAY_MAP_CACHE_BYTES, _compute_ray_maps, _camera_key)


def camera_ray_maps(camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pixel's ray and its derivative, cached per camera model.

    A sub-pixel sample at pixel ``p`` plus offset ``delta`` (|delta| <= 0.5 px) has the
    ray ``(centre[p] + J[p] @ delta, 1)``; the neglected second-order term of the
    distortion is below 1e-4 px for any lens of modest distortion (tests check it
    against :meth:`Camera.project`).

    Returns
    -------
    centre : ndarray of shape (H * W, 2), read-only
        Ideal normalised coordinates of each pixel centre's ray (row-major pixels), as
        :meth:`Camera.unproject` gives them; NaN where the distortion is not invertible.
    J : ndarray of shape (H * W, 2, 2), read-only
        Derivative of those coordinates with respect to the pixel position (x, y).
    cos4 : ndarray of shape (H, W), read-only
        cos^4 of each pixel centre's angle to the optical axis (natural vignetting).
    """
    return _RAY_MAPS.get(camera)


def sample_rays(camera: Camera, pixels: np.ndarray, offsets_px: np.ndarray) -> np.ndarray:
    """Rays of sub-pixel samples.

    Parameters
    ----------
    camera : Camera
    pixels : ndarray of shape (P,), int
        Row-major pixel indices ``row * W + col``.
    offsets_px : ndarray of shape (P, S, 2), pixels
        Sample positions relative to each pixel centre, (x, y).

    Returns
    -------
    ndarray of shape (P * S, 3)
        Rays as points on z = 1 of the camera frame, the S samples of a pixel together.
    """
    centre, J, _ = camera_ray_maps(camera)
    c = centre[pixels][:, None, :]
    Jp = J[pixels]
    dx, dy = offsets_px[..., 0], offsets_px[..., 1]
    v = np.ones(offsets_px.shape[:2] + (3,))
    v[..., 0] = c[..., 0] + Jp[:, None, 0, 0] * dx + Jp[:, None, 0, 1] * dy
    v[..., 1] = c[..., 1] + Jp[:, None, 1, 0] * dx + Jp[:, None, 1, 1] * dy
    return v.reshape(-1, 3)


def world_rays(cam: SimCamera, pixels: np.ndarray, offsets_px: np.ndarray) -> np.ndarray:
    """:func:`sample_rays` rotated into the world frame, (P * S, 3): the rotation is applied
    once per pixel to the affine ray map, not once per sample."""
    centre, J, _ = camera_ray_maps(cam.camera)
    R = cam.T_world_cam.R
    c = centre[pixels]
    Jp = J[pixels]
    dx, dy = offsets_px[..., 0], offsets_px[..., 1]
    d = np.empty(offsets_px.shape[:2] + (3,))
    for i in range(3):
        a = c[:, 0] * R[i, 0] + c[:, 1] * R[i, 1] + R[i, 2]  # the pixel centre's ray
        b0 = R[i, 0] * Jp[:, 0, 0] + R[i, 1] * Jp[:, 1, 0]  # its derivative in x
        b1 = R[i, 0] * Jp[:, 0, 1] + R[i, 1] * Jp[:, 1, 1]  # and in y
        d[..., i] = a[:, None] + b0[:, None] * dx + b1[:, None] * dy
    return d.reshape(-1, 3)


def _compute_centre_rays(cam: SimCamera) -> tuple[np.ndarray]:
    centre, _, _ = camera_ray_maps(cam.camera)
    R = cam.T_world_cam.R
    d = np.empty((len(centre), 3), np.float32)
    for i in range(3):
        d[:, i] = centre[:, 0] * R[i, 0] + centre[:, 1] * R[i, 1] + R[i, 2]
    d.setflags(write=False)
    return (d,)


_CENTRE_RAYS_BYTES = 1 << 27
"""The world rays kept, in bytes (23 MB a 1600x1200 camera): a stereo rig's several times."""

_CENTRE_RAYS = _KeptArrays(
    _CENTRE_RAYS_BYTES,
    _compute_centre_rays,
    lambda cam: (*_camera_key(cam.camera), cam.T_world_cam.R.tobytes()),
)


def world_centre_rays(cam: SimCamera) -> np.ndarray:
    """Every pixel centre's ray in the world frame, (H * W, 3) float32, read-only (NaN where
    the distortion is not invertible): the rays of a camera that stands still, computed once
    for the masks of what a moving object changes in its view, frame after frame, and kept
    (:data:`_CENTRE_RAYS_BYTES`)."""
    return _CENTRE_RAYS.get(cam)[0]
