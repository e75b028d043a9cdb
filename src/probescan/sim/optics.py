"""The optics' blur: Gaussian blurs whose sigma varies per pixel (a camera's diffraction,
aberrations and defocus from each pixel's depth; a projector lens's defocus), by blending a
stack of blurs at a few levels."""

from __future__ import annotations

import cv2
import numpy as np

from probescan.sim.rig import SimCamera

_BLUR_LEVEL_STEP_PX = 0.2
_BLUR_MAX_LEVELS = 10


def gaussian(img: np.ndarray, sigma: float) -> np.ndarray:
    """``img`` (H, W) float32 blurred by a Gaussian of ``sigma`` px (borders replicated)."""
    if sigma < 1e-3:
        return img
    return cv2.GaussianBlur(
        img, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REPLICATE
    )


def blur_levels(sigma_min: float, sigma_max: float) -> np.ndarray:
    """The sigmas (px) of a blur stack spanning ``sigma_min``..``sigma_max``: steps of
    0.2 px, at most 10 levels."""
    n = int(
        np.clip(np.ceil((sigma_max - sigma_min) / _BLUR_LEVEL_STEP_PX) + 1, 1, _BLUR_MAX_LEVELS)
    )
    return np.linspace(sigma_min, sigma_max, n) if n > 1 else np.array([sigma_min])


def interp_levels(levels: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the level below ``sigma`` and the weight of the level above it."""
    if len(levels) == 1:
        return np.zeros(sigma.shape, np.int64), np.zeros(sigma.shape)
    pos = np.clip((sigma - levels[0]) / (levels[1] - levels[0]), 0, len(levels) - 1)
    i0 = np.minimum(np.floor(pos).astype(np.int64), len(levels) - 2)
    return i0, pos - i0


def blur_varying(img: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Gaussian blur whose sigma varies per output pixel, by blending a stack of blurs."""
    levels = blur_levels(float(sigma.min()), float(sigma.max()))
    stack = [gaussian(img, s) for s in levels]
    if len(stack) == 1:
        return stack[0]
    i0, f = interp_levels(levels, sigma)
    out = np.zeros_like(img)
    for k in range(len(levels) - 1):
        m = i0 == k
        out[m] = (1 - f[m]) * stack[k][m] + f[m] * stack[k + 1][m]
    return out


def defocus_sigma(cam: SimCamera, depth_mm: np.ndarray) -> np.ndarray:
    """Blur sigma (px) of each pixel of ``cam``: its PSF with the thin-lens defocus of the
    pixel's depth (``depth_mm`` (H, W), NaN: in focus), (H, W) float32."""
    focus = cam.config.optics.focus_distance_mm
    coc = cam.coc_px(np.where(np.isnan(depth_mm), focus, depth_mm))
    sigma = np.hypot(cam.psf_sigma_px, coc / 4)
    return sigma.astype(np.float32)
