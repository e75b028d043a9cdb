"""Stereo matches on projector coordinates (equal (u, v) in the two cameras is one point):
the record every matcher returns, and what the matchers share.

The matchers (docs/reconstruction.md): :func:`~.two_direction.match_two_direction` (both
directions coded with sub-pixel values), :func:`~.codes.match_codes` (integer Gray codes)
and :func:`~.one_direction.match_one_direction` (one direction coded, along the rig's
rectified rows, :mod:`~.rectification`). Every matcher returns pixels of the original
(distorted, unrectified) images.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from probescan.errors import InputError
from probescan.structured_light.decode import DecodedMaps

MODES = ("two-direction", "codes", "one-direction")


@dataclass(frozen=True, eq=False)
class Matches:
    """Corresponding pixels of the two cameras, with what is known about each pair.

    Attributes
    ----------
    q_left_px, q_right_px : ndarray of shape (N, 2), float64, pixels
        The same surface point in the original (distorted) left and right images.
    grid_index : ndarray of shape (N,), int64
        Flat index of each match in ``grid_shape``: the left pixel (two-direction mode),
        the rectified left pixel (one-direction mode) or the projector pixel (codes mode).
        Neighbours on this grid are neighbours on the surface unless an edge lies between
        them, which the cloud's outlier filters use.
    grid_shape : tuple of int
        (rows, columns) of that grid.
    modulation_left, modulation_right : ndarray of shape (N,), float32, grey levels
        Fringe modulation at the match in each camera (nearest right pixel).
    intensity : ndarray of shape (N,), float32, grey levels
        The left camera's intensity (white frame or mean) at the match.
    mode : str
        ``"two-direction"``, ``"codes"`` or ``"one-direction"``.
    n_candidates : int
        Left entries the matcher tried: valid left pixels (rectified ones in one-direction
        mode) or left codes; ``len(matches) / n_candidates`` is the matched fraction.
    """

    q_left_px: np.ndarray
    q_right_px: np.ndarray
    grid_index: np.ndarray
    grid_shape: tuple[int, int]
    modulation_left: np.ndarray
    modulation_right: np.ndarray
    intensity: np.ndarray
    mode: str
    n_candidates: int = 0

    def __len__(self) -> int:
        return int(self.q_left_px.shape[0])

    def subset(self, keep: np.ndarray) -> Matches:
        """The matches selected by a boolean mask or an index array."""
        keep = np.asarray(keep)
        rows = np.flatnonzero(keep) if keep.dtype == bool else keep  # take: 4x faster
        return Matches(
            np.take(self.q_left_px, rows, axis=0),
            np.take(self.q_right_px, rows, axis=0),
            self.grid_index[keep],
            self.grid_shape,
            self.modulation_left[keep],
            self.modulation_right[keep],
            self.intensity[keep],
            self.mode,
            self.n_candidates,
        )


def affine(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``x @ A.T + b`` for points ``x`` (N, c) and ``M = [A | b]`` (d, c + 1), or
    ``x @ M.T`` for ``M`` (d, c); c and d in 1..4.

    OpenCV's ``transform`` does it in one vectorised pass; numpy's ``@`` hands such thin
    products to BLAS, whose threads cost far more than the arithmetic (and stall on a busy
    machine).
    """
    x = np.asarray(x, dtype=np.float64)
    n, c = x.shape
    M = np.asarray(M, dtype=np.float64)
    out = cv2.transform(x.reshape(n, 1, c), M)
    return out.reshape(n, M.shape[0])


def _valid_queries(left: DecodedMaps) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u, v = left.u.ravel(), left.v.ravel()
    idx = np.flatnonzero(left.valid.ravel() & np.isfinite(u) & np.isfinite(v))
    return idx, u[idx], v[idx]  # float32, as decoded


def _check_same_kind(left: DecodedMaps, right: DecodedMaps) -> None:
    for name, maps in (("left", left), ("right", right)):
        if maps.u.ndim != 2 or maps.u.shape != maps.v.shape or maps.u.shape != maps.valid.shape:
            raise InputError(f"{name} maps", f"u, v and valid differ in shape ({maps.u.shape})")


def _empty_matches(left: DecodedMaps, mode: str, n_candidates: int = 0) -> Matches:
    z2 = np.zeros((0, 2))
    z1 = np.zeros(0, np.float32)
    return Matches(
        z2, z2.copy(), np.zeros(0, np.int64), left.u.shape, z1, z1, z1, mode, n_candidates
    )


def _matches(
    left: DecodedMaps,
    right: DecodedMaps,
    q_left: np.ndarray,
    q_right: np.ndarray,
    grid_index: np.ndarray,
    grid_shape: tuple[int, int],
    mode: str,
    n_candidates: int,
    left_pixel: np.ndarray | None = None,
) -> Matches:
    """Matches with the quality maps read at the nearest pixel of each side (the left
    pixels' flat indices ``left_pixel`` where they are whole pixels)."""
    if left_pixel is None:
        left_pixel = _nearest(left.u.shape, q_left)
    right_pixel = _nearest(right.u.shape, q_right)

    def read(image: np.ndarray, pixel: np.ndarray) -> np.ndarray:
        return image.ravel().take(pixel).astype(np.float32, copy=False)

    return Matches(
        q_left,
        q_right,
        grid_index.astype(np.int64, copy=False),
        tuple(int(n) for n in grid_shape),
        read(left.modulation, left_pixel),
        read(right.modulation, right_pixel),
        read(left.intensity, left_pixel),
        mode,
        n_candidates,
    )


def _nearest(shape: tuple[int, int], q: np.ndarray) -> np.ndarray:
    """Flat index of the pixel nearest to each point (N, 2) inside the image."""
    h, w = shape
    cols = np.minimum((q[:, 0] + 0.5).astype(np.int64), w - 1)  # q >= 0: floor(q + 0.5)
    rows = np.minimum((q[:, 1] + 0.5).astype(np.int64), h - 1)
    return rows * w + cols
