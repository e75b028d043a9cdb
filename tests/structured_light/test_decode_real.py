"""Decoding the real captures: OpenCV's statue (Gray code) and SLMaster's bust (phase shift)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from probescan.app.images import load_gray
from probescan.structured_light.consistency import plausibility
from probescan.structured_light.decode import decode
from probescan.structured_light.presets import complementary_graycode, opencv_graycode

pytestmark = pytest.mark.real_data

STATUE = opencv_graycode(1280, 800)
SLMASTER = complementary_graycode(steps=12, gray_images=7, direction="vertical", width=1280)


@pytest.fixture(scope="module")
def statue(real_data_dir):
    folder = real_data_dir / "opencv-statue-front"
    return {
        cam: [load_gray(folder / f"pattern_cam{cam}_im{i}.jpg") for i in range(1, 45)]
        for cam in (1, 2)
    }


@pytest.fixture(scope="module")
def slmaster(real_data_dir):
    folder = real_data_dir / "slmaster-binocular"
    return {cam: [load_gray(folder / cam / f"{i:02d}.png") for i in range(19)] for cam in "LR"}


@pytest.mark.parametrize("cam", [1, 2])
def test_statue_codes_agree_with_opencv_getprojpixel(statue, cam):
    """Integer column/row codes equal OpenCV's on >= 99.5 % of the pixels both call valid."""
    images = statue[cam]
    maps = decode(images, STATUE)
    graycode = cv2.structured_light.GrayCodePattern.create(1280, 800)
    patterns = images[:42]  # getProjPixel reads the pattern images only
    rng = np.random.default_rng(cam)
    rows = rng.integers(0, 1280, 20_000)
    cols = rng.integers(0, 1920, 20_000)
    both = agree = opencv_valid = 0
    for row, col in zip(rows.tolist(), cols.tolist(), strict=True):
        error, (x, y) = graycode.getProjPixel(patterns, col, row)  # x = column first
        opencv_valid += not error
        if not error and maps.valid[row, col]:
            both += 1
            agree += x == maps.u[row, col] and y == maps.v[row, col]
    assert both > 0.9 * opencv_valid  # we decode (nearly) every pixel OpenCV decodes
    assert both > 5_000  # about 40 % of the image shows the lit statue
    assert agree / both >= 0.995


def test_statue_stripe_edges_lie_in_opencv_getprojpixel_pixel(statue):
    """Sub-pixel stripe edges: each coordinate inside the projector pixel OpenCV decodes."""
    images = statue[1]
    maps = decode(images, STATUE, stripe_edges=True)
    graycode = cv2.structured_light.GrayCodePattern.create(1280, 800)
    rng = np.random.default_rng(1)
    rows, cols = rng.integers(0, 1280, 20_000), rng.integers(0, 1920, 20_000)
    offsets, opencv_valid = [], 0
    for row, col in zip(rows.tolist(), cols.tolist(), strict=True):
        error, (x, y) = graycode.getProjPixel(images[:42], col, row)
        opencv_valid += not error
        if not error and maps.valid[row, col]:
            offsets.append((maps.u[row, col] - x, maps.v[row, col] - y))
    offsets = np.abs(np.array(offsets))
    assert len(offsets) > 0.95 * opencv_valid  # 98 % here
    assert np.mean(offsets.max(axis=1) <= 0.5 + 1e-3) >= 0.995  # every one here
    assert np.mean(offsets.max(axis=1) <= 1.0) >= 0.999
    assert (offsets != np.rint(offsets)).mean() > 0.9  # not integers


def test_statue_capture_is_plausible_and_its_frames_reversed_are_not(statue):
    figure = plausibility(decode(statue[1], STATUE))
    assert figure.verdict == "ok" and figure.fraction > 0.99
    assert plausibility(decode(statue[1][::-1], STATUE)).verdict == "refuse"  # 28 % here


def test_slmaster_capture_is_consistent_and_wrong_orders_are_not(slmaster):
    images = slmaster["L"]
    good = plausibility(decode(images, SLMASTER), images, SLMASTER)
    assert good.verdict == "ok" and good.phase_residual < 0.1  # 0.07 here
    for wrong in (images[::-1], images[12:] + images[:12]):
        figure = plausibility(decode(wrong, SLMASTER), wrong, SLMASTER)
        assert figure.verdict == "refuse" and figure.phase_residual > 1.0  # 1.45-1.47 here
    rng = np.random.default_rng(0)
    noise = [rng.integers(0, 256, images[0].shape, dtype=np.uint8) for _ in images]
    figure = plausibility(decode(noise, SLMASTER), noise, SLMASTER)
    assert figure.verdict == "refuse" and figure.fraction < 0.1


def test_statue_maps_are_consistent(statue):
    maps = decode(statue[1], STATUE)
    u, v = maps.u[maps.valid], maps.v[maps.valid]
    assert (u == np.rint(u)).all() and (v == np.rint(v)).all()
    assert u.min() >= 0 and u.max() <= 1279 and v.min() >= 0 and v.max() <= 799
    assert np.isnan(maps.u[~maps.valid]).all()
    # the statue's front fills a good part of the projector's image
    assert np.ptp(u) > 600 and np.ptp(v) > 400


def _row_noise_px(u, modulation, low, high):
    """Robust noise of u along rows from second differences, for low <= modulation < high."""
    second = u[:, 2:] - 2 * u[:, 1:-1] + u[:, :-2]
    mod = modulation[:, 1:-1]
    chosen = np.isfinite(second) & (np.abs(second) < 1.0) & (mod >= low) & (mod < high)
    r = second[chosen]
    mad = 1.4826 * np.median(np.abs(r - np.median(r)))
    return mad / np.sqrt(6.0), int(chosen.sum())  # var(second difference) = 6 var(u)


@pytest.mark.parametrize("cam", ["L", "R"])
def test_slmaster_phase_is_monotonic_and_plausible(slmaster, cam):
    maps = decode(slmaster[cam], SLMASTER)
    count = int(maps.valid.sum())
    assert 350_000 < count < 480_000  # the reference matched ~417,000 pixels of the bust
    assert np.isnan(maps.v).all()
    u = maps.u
    step = np.diff(u, axis=1)
    step = step[np.isfinite(step)]
    assert np.median(step) > 0.5  # projector columns grow along camera rows
    assert (step < 0).mean() < 0.01  # few reversals
    assert (np.abs(step) > 5).mean() < 0.005  # few fringe-order jumps
    # phase noise falls with the modulation; at full modulation it is < 0.03 px
    noise_low, n_low = _row_noise_px(u, maps.modulation, 15.0, 40.0)
    noise_high, n_high = _row_noise_px(u, maps.modulation, 40.0, 1e9)
    assert n_low > 1000 and n_high > 100_000
    assert noise_high < 0.03 and noise_high < noise_low
    # the N-step prediction sigma_I sqrt(2 / N) / B, with sigma_I of about one grey level
    median_b = float(np.median(maps.modulation[maps.valid & (maps.modulation >= 40)]))
    predicted = np.sqrt(2.0 / 12) / median_b * 20 / (2 * np.pi)
    assert 0.3 * predicted < noise_high < 3.0 * predicted
