"""The pinhole camera with OpenCV's lens distortion, and the stereo rig.

Conventions (docs/conventions.md): camera frame x right, y down, z forward; pixel
coordinates (x, y) = (column, row) with the origin at the centre of the top-left pixel;
distortion coefficients in OpenCV's order ``k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4]]]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from probescan.geometry.transform import RigidTransform

DISTORTION_LENGTHS = (0, 4, 5, 8, 12)
_UNDISTORT_ITERATIONS = 40


@dataclass(frozen=True, eq=False)
class Camera:
    """Intrinsics, distortion and image size of one camera.

    Parameters
    ----------
    K : ndarray of shape (3, 3), float64, pixels
        Camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` (s is 0 for OpenCV).
    dist : ndarray of shape (D,), float64
        Distortion coefficients, D in (0, 4, 5, 8, 12), OpenCV's order.
    image_size : tuple of int
        (width, height) in pixels.
    """

    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=np.float64).reshape(3, 3)
        dist = np.array(self.dist, dtype=np.float64).reshape(-1)
        if dist.size not in DISTORTION_LENGTHS:
            raise ValueError(
                f"distortion has {dist.size} coefficients; expected one of {DISTORTION_LENGTHS}"
            )
        if not (K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0):
            raise ValueError(f"not a camera matrix: {K.tolist()}")
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(dist))):
            raise ValueError("camera matrix or distortion is not finite")
        w, h = (int(v) for v in self.image_size)
        if w <= 0 or h <= 0:
            raise ValueError(f"image size must be positive, got {self.image_size}")
        K.setflags(write=False)
        dist.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "image_size", (w, h))

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def _dist8(self) -> np.ndarray:
        d = np.zeros(12)
        d[: self.dist.size] = self.dist
        return d

    # normalised image plane <-> distorted normalised plane ----------------------
    def distort_normalized(self, x: np.ndarray) -> np.ndarray:
        """Apply the lens distortion to ideal normalised coordinates.

        Parameters
        ----------
        x : ndarray of shape (N, 2)
            Ideal coordinates on the z = 1 plane of the camera frame.

        Returns
        -------
        ndarray of shape (N, 2)
            Distorted coordinates on the same plane.
        """
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = self._dist8()
        x = np.asarray(x, dtype=np.float64)
        u, v = x[..., 0], x[..., 1]
        r2 = u * u + v * v
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        xd = u * radial + 2 * p1 * u * v + p2 * (r2 + 2 * u * u) + s1 * r2 + s2 * r2 * r2
        yd = v * radial + p1 * (r2 + 2 * v * v) + 2 * p2 * u * v + s3 * r2 + s4 * r2 * r2
        return np.stack([xd, yd], axis=-1)

    def undistort_normalized(self, xd: np.ndarray) -> np.ndarray:
        """Invert :meth:`distort_normalized` by fixed-point iteration.

        Converges to well below 1e-6 px for any lens OpenCV can calibrate within its
        field of view; points whose residual stays above 1e-3 px (beyond the lens's
        valid domain) come back as NaN rather than as a wrong number.
        """
        xd = np.asarray(xd, dtype=np.float64)
        if not np.any(self.dist):
            return xd.copy()
        x = xd.copy()
        # Far outside the lens's domain the iteration diverges: let it, then mark NaN.
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(_UNDISTORT_ITERATIONS):
                x = x - (self.distort_normalized(x) - xd)
            err_px = np.linalg.norm(self.distort_normalized(x) - xd, axis=-1) * max(
                self.fx, self.fy
            )
        x[~(err_px <= 1e-3)] = np.nan
        return x

    # pixels --------------------------------------------------------------------
    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Project 3-D points in the camera frame to pixels.

        Parameters
        ----------
        p_cam : ndarray of shape (N, 3), mm
            Points in this camera's frame; points at or behind z = 0 give NaN.

        Returns
        -------
        q_px : ndarray of shape (N, 2), pixels
        """
        p = np.asarray(p_cam, dtype=np.float64)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x = p[..., :2] / z[..., None]
        x[z <= 0] = np.nan
        return self.normalized_to_pixels(self.distort_normalized(x))

    def normalized_to_pixels(self, xd: np.ndarray) -> np.ndarray:
        """Distorted normalised coordinates (N, 2) to pixels (N, 2)."""
        K = self.K
        u = K[0, 0] * xd[..., 0] + K[0, 1] * xd[..., 1] + K[0, 2]
        v = K[1, 1] * xd[..., 1] + K[1, 2]
        return np.stack([u, v], axis=-1)

    def pixels_to_normalized(self, q_px: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) to distorted normalised coordinates (N, 2) (no undistortion)."""
        q = np.asarray(q_px, dtype=np.float64)
        y = (q[..., 1] - self.cy) / self.fy
        x = (q[..., 0] - self.cx - self.K[0, 1] * y) / self.fx
        return np.stack([x, y], axis=-1)

    def unproject(self, q_px: np.ndarray) -> np.ndarray:
        """The ray of each pixel, as its point on the z = 1 plane of the camera frame.

        Parameters
        ----------
        q_px : ndarray of shape (N, 2), pixels

        Returns
        -------
        v : ndarray of shape (N, 3)
            ``(x, y, 1)`` ideal (undistorted) normalised coordinates; NaN where the
            distortion cannot be inverted.
        """
        x = self.undistort_normalized(self.pixels_to_normalized(q_px))
        return np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1)

    def undistort_points(self, q_px: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) to the pixels an ideal pinhole with the same K would see."""
        v = self.unproject(q_px)
        return v[..., :2] @ self.K[:2, :2].T + self.K[:2, 2]

    def undistort_image(self, image: np.ndarray) -> np.ndarray:
        """Resample an image (H, W) or (H, W, C) as the ideal pinhole with the same K sees it."""
        w, h = self.image_size
        if image.shape[:2] != (h, w):
            raise ValueError(f"image is {image.shape[1]}x{image.shape[0]}, camera is {w}x{h}")
        map_x, map_y = cv2.initUndistortRectifyMap(
            self.K, self.dist, None, self.K, (w, h), cv2.CV_32FC1
        )
        return cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR)

    def binned(self, factor: float) -> Camera:
        """The camera read out with ``factor`` x ``factor`` binning: the same lens, pixels
        ``factor`` times larger (pixel centres: x_binned = (x + 0.5) / factor - 0.5), the
        image size divided by ``factor`` (rounded)."""
        if factor == 1.0:
            return self
        K = self.K.copy()
        K[0, 0] /= factor
        K[1, 1] /= factor
        K[0, 1] /= factor
        K[:2, 2] = (K[:2, 2] + 0.5) / factor - 0.5
        w, h = self.image_size
        return Camera(K, self.dist.copy(), (round(w / factor), round(h / factor)))

    def cropped(self, window: tuple[int, int, int, int]) -> Camera:
        """The camera reading out only the pixels ``[y0:y1, x0:x1]`` of its sensor (a region
        of interest), ``window = (x0, y0, x1, y1)`` end exclusive: the same lens and
        distortion with the principal point moved."""
        x0, y0, x1, y1 = (int(v) for v in window)
        K = self.K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
        return Camera(K, self.dist.copy(), (x1 - x0, y1 - y0))

    def pixel_rays_grid(self) -> np.ndarray:
        """Rays of every pixel centre, shape (H, W, 3), as in :meth:`unproject`."""
        w, h = self.image_size
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        return self.unproject(np.stack([xs, ys], axis=-1).reshape(-1, 2)).reshape(h, w, 3)


@dataclass(frozen=True, eq=False)
class StereoRig:
    """Two cameras and the pose of the right camera relative to the left one.

    Parameters
    ----------
    left, right : Camera
    T_right_left : RigidTransform
        Maps points in the left camera's frame (``cam_left``) to the right's
        (``cam_right``); OpenCV's ``R, T`` of ``stereoCalibrate``. The world frame of the
        scanner is the left camera's frame.
    """

    left: Camera
    right: Camera
    T_right_left: RigidTransform

    def __post_init__(self) -> None:
        if (self.T_right_left.dst, self.T_right_left.src) != ("cam_right", "cam_left"):
            raise ValueError(f"expected T_cam_right_cam_left, got {self.T_right_left.name}")

    def binned(self, factor: float) -> StereoRig:
        """Both cameras binned (:meth:`Camera.binned`); the same relative pose."""
        return StereoRig(self.left.binned(factor), self.right.binned(factor), self.T_right_left)

    def cropped(
        self, windows: tuple[tuple[int, int, int, int], tuple[int, int, int, int]]
    ) -> StereoRig:
        """Each camera reading out its window (:meth:`Camera.cropped`), left then right."""
        return StereoRig(
            self.left.cropped(windows[0]), self.right.cropped(windows[1]), self.T_right_left
        )

    @property
    def baseline_mm(self) -> float:
        """Distance between the two projection centres, mm."""
        return float(np.linalg.norm(self.T_right_left.t))
