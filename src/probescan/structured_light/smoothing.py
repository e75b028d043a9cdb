"""Smoothing of decoded projector-coordinate maps: local quadratic fits, edges kept apart.

Sensor noise makes each pixel's (u, v) independent noise of a few hundredths of a
projector pixel, which the triangulation turns into depth noise of 0.02-0.03 mm on the
paper's rig (docs/reconstruction.md, "Smoothing"). Neighbouring pixels see neighbouring
surface points, so a local fit of the map averages the noise down. The fit is a
quadratic in each image direction (a separable Savitzky-Golay filter): the value it
returns at the window's centre is unbiased for any surface whose map is quadratic over
the window, so a curved surface is not flattened or shrunk (a plain box mean shrinks a
50 mm sphere by 0.01 mm in diameter on a 3 x 3 window, 0.03 mm on 5 x 5). A pixel keeps
a smoothed value only where its whole window is valid and no two neighbouring pixels in
it differ by ``max_step_px`` or more: near a depth edge, a shadow or a hole the values
of two surfaces would be mixed, and those pixels are dropped instead (a border of
``window_px // 2`` pixels around every valid region).
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np

from probescan.errors import InputError
from probescan.structured_light.decode import DecodedMaps


@functools.lru_cache(maxsize=8)
def savitzky_golay_kernel(window_px: int) -> np.ndarray:
    """Weights (window_px,) float64 of the centre value of a least-squares quadratic
    fit to ``window_px`` equally spaced samples (Savitzky-Golay, order 2).

    Their squares sum to the variance factor of independent noise: 0.486 for 5
    samples, 0.333 for 7, 0.255 for 9 (the 2-D separable filter: those squared).
    """
    if not (isinstance(window_px, int) and window_px >= 3 and window_px % 2 == 1):
        raise InputError("window_px", f"must be an odd integer >= 3, got {window_px!r}")
    x = np.arange(window_px, dtype=np.float64) - window_px // 2
    design = np.stack([np.ones_like(x), x, x * x], axis=1)
    weights = np.linalg.pinv(design)[0]
    weights.setflags(write=False)
    return weights


def smooth_maps(maps: DecodedMaps, *, window_px: int = 7, max_step_px: float = 4.0) -> DecodedMaps:
    """Local quadratic smoothing of the coded directions of one camera's maps.

    Parameters
    ----------
    maps : DecodedMaps
        One camera's decoded maps (not modified).
    window_px : int
        Odd window side in pixels; 1 returns ``maps`` unchanged. 7 (the reconstruction's
        default) divides independent noise by 3, over 7 x 7 pixels (1.3 mm at 700 mm on
        the paper's rig).
    max_step_px : float, projector pixels
        Two neighbouring pixels whose u or v differ by this much or more belong to
        different surfaces (as the two-direction matcher's ``max_step_px``); no window
        may hold such a pair.

    Returns
    -------
    DecodedMaps
        ``u`` and ``v`` smoothed (float32; computed in float64, so the filter adds no
        rounding beyond the maps' own float32 resolution) where the window is whole,
        NaN elsewhere; ``valid`` accordingly; the quality maps unchanged.

    Raises
    ------
    InputError
        ``window_px`` is not an odd integer >= 1.
    """
    if window_px == 1:
        return maps
    weights = savitzky_golay_kernel(window_px)
    coded = [name for name in ("u", "v") if np.isfinite(getattr(maps, name)[maps.valid]).any()]
    usable = maps.valid.copy()
    for name in coded:
        usable &= np.isfinite(getattr(maps, name))
    # a window may hold only usable pixels, and no jump between two of them
    r = window_px // 2
    whole = cv2.erode(
        usable.view(np.uint8),
        np.ones((window_px, window_px), np.uint8),
        borderType=cv2.BORDER_CONSTANT,
        borderValue=0,
    ).astype(bool)
    for axis in (1, 0):  # links to the right, then downwards
        jump = np.zeros(usable.shape, np.uint8)
        a = np.s_[:, :-1] if axis == 1 else np.s_[:-1, :]
        b = np.s_[:, 1:] if axis == 1 else np.s_[1:, :]
        pair = usable[a] & usable[b]
        for name in coded:
            values = getattr(maps, name)
            with np.errstate(invalid="ignore"):
                jump[a] |= pair & ~(np.abs(values[b] - values[a]) < max_step_px)
        # the link from pixel j to j + 1 lies in the windows of pixels j - r + 1 .. j + r
        # along the axis (and of r rows or columns either side across it)
        shape = (window_px, 2 * r) if axis == 1 else (2 * r, window_px)
        near = cv2.dilate(
            jump,
            np.ones(shape, np.uint8),
            anchor=(r, r),
            borderType=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        whole &= near == 0
    out = {}
    for name in ("u", "v"):
        values = getattr(maps, name)
        if name not in coded:
            out[name] = values
            continue
        filled = np.where(usable, values, np.float32(0.0)).astype(np.float64)
        smoothed = cv2.sepFilter2D(
            filled, cv2.CV_64F, weights, weights, borderType=cv2.BORDER_CONSTANT
        )
        out[name] = np.where(whole, smoothed, np.nan).astype(np.float32)
    return dataclasses.replace(maps, u=out["u"], v=out["v"], valid=whole)
