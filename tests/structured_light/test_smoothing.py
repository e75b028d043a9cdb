"""Smoothing of decoded maps: unbiased on curved maps, noise down, no mixing across edges."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.errors import InputError
from probescan.structured_light.decode import DecodedMaps
from probescan.structured_light.smoothing import savitzky_golay_kernel, smooth_maps

H, W = 120, 160


def _maps(u: np.ndarray, v: np.ndarray, valid: np.ndarray | None = None) -> DecodedMaps:
    valid = np.isfinite(u) & np.isfinite(v) if valid is None else valid
    u = np.where(valid, u, np.nan).astype(np.float32)
    v = np.where(valid, v, np.nan).astype(np.float32)
    level = np.full((H, W), 50.0, np.float32)
    return DecodedMaps(u, v, valid, level, level, level, level, np.zeros((H, W), bool))


def _quadratic():
    """Maps like a curved surface's, values up to ~1000 projector px (float32 resolution
    6e-5 px there)."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    u = 600.0 + 0.56 * x + 0.02 * y + 4e-4 * x * x - 3e-4 * x * y + 2e-4 * y * y
    v = 380.0 - 0.03 * x + 0.55 * y - 2e-4 * x * x + 5e-4 * y * y
    return u, v


def test_kernel_is_the_least_squares_quadratic_centre():
    for n, variance in ((5, 0.4857), (7, 1 / 3), (9, 0.2554)):
        k = savitzky_golay_kernel(n)
        x = np.arange(n) - n // 2
        assert k.sum() == pytest.approx(1.0) and (k * x).sum() == pytest.approx(0.0, abs=1e-12)
        assert (k * x * x).sum() == pytest.approx(0.0, abs=1e-12)  # quadratics pass unchanged
        assert (k * k).sum() == pytest.approx(variance, abs=1e-4)
    for bad in (4, 1, 0, 7.0):
        with pytest.raises(InputError, match="odd integer"):
            savitzky_golay_kernel(bad)


def test_quadratic_maps_pass_unchanged_and_noise_falls_threefold():
    u, v = _quadratic()
    exact = smooth_maps(_maps(u, v), window_px=7)
    inner = np.s_[3:-3, 3:-3]
    assert exact.valid[inner].all() and not exact.valid[:3].any() and not exact.valid[:, -3:].any()
    # computed in float64: only the float32 storage of input and output remains
    assert np.abs(exact.u[inner] - u[inner]).max() < 2e-4
    assert np.abs(exact.v[inner] - v[inner]).max() < 2e-4
    rng = np.random.default_rng(0)
    noise = 0.03
    noisy = _maps(u + rng.normal(0, noise, u.shape), v + rng.normal(0, noise, v.shape))
    smoothed = smooth_maps(noisy, window_px=7)
    for got, truth in ((smoothed.u, u), (smoothed.v, v)):
        ratio = np.std((got - truth)[inner]) / noise
        assert 0.3 < ratio < 0.37  # 1/3 for independent noise
    # the quality maps are the decoder's
    assert smoothed.modulation is noisy.modulation
    assert smooth_maps(noisy, window_px=1) is noisy


def test_depth_edges_and_holes_are_not_smoothed_across():
    u, v = _quadratic()
    jump = np.zeros((H, W))
    jump[:, 80:] = 25.0  # a depth edge: u jumps by 25 projector px
    hole = np.isfinite(u)
    hole[60, 40] = False  # one undecoded pixel
    maps = _maps(u + jump, v, valid=hole)
    out = smooth_maps(maps, window_px=7)
    # no window reaches across the edge or holds the hole
    assert not out.valid[:, 77:83].any() and out.valid[10:-10, 70:77].all()
    assert not out.valid[57:64, 37:44].any() and out.valid[50:70, 30:37].all()
    ok = out.valid
    assert np.abs(out.u - (u + jump))[ok].max() < 2e-4
    # a smaller jump than max_step_px is a surface: smoothed through
    gentle = smooth_maps(_maps(u + 0.1 * jump, v), window_px=7, max_step_px=4.0)
    assert gentle.valid[10:-10, 70:90].all()


def test_one_coded_direction_is_smoothed_alone():
    u, _ = _quadratic()
    only_u = _maps(u, np.full((H, W), np.nan), valid=np.ones((H, W), bool))
    out = smooth_maps(only_u, window_px=5)
    assert np.isnan(out.v).all() and out.valid[2:-2, 2:-2].all()
    assert np.abs(out.u - u)[out.valid].max() < 2e-4
