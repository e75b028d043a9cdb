"""Decoding our own patterns seen by synthetic cameras, against the known projector coordinates."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from probescan.errors import InputError
from probescan.structured_light.decode import decode
from probescan.structured_light.frames import GrayFrame, PhaseFrame
from probescan.structured_light.patterns import frame_intensity, render_patterns
from probescan.structured_light.presets import (
    complementary_graycode,
    opencv_graycode,
    phase_shift_graycode,
)
from probescan.structured_light.sequence import PatternSequence

DEFAULT = phase_shift_graycode(256, 192, steps=8, period_px=16)


def _projector_grid(sequence):
    width, height = sequence.projector_size
    return np.meshgrid(np.arange(width, dtype=float), np.arange(height, dtype=float))


@pytest.mark.parametrize(
    "sequence",
    [
        opencv_graycode(200, 120),
        complementary_graycode(width=640, height=48),
        complementary_graycode(
            steps=4, gray_images=5, direction="horizontal", width=40, height=480
        ),
        phase_shift_graycode(256, 192),
        phase_shift_graycode(250, 190, steps=5, period_px=13.7),
        phase_shift_graycode(64, 48, steps=3, period_px=64),
    ],
    ids=["opencv", "slmaster", "slmaster-rows", "default", "odd-period", "one-period"],
)
def test_identity_camera_decodes_every_projector_pixel(sequence):
    """The projector's own images: u is the column, v the row, to < 1e-3 px (16 bit)."""
    x, y = _projector_grid(sequence)
    for dtype, tolerance in ((np.uint16, 1e-3), (np.uint8, "8-bit")):
        maps = decode(render_patterns(sequence, dtype=dtype), sequence, reject_saturated=False)
        assert maps.valid.all()
        for coord, truth, direction in ((maps.u, x, "columns"), (maps.v, y, "rows")):
            if direction in sequence.directions:
                code = sequence.code(direction)
                exact = not code.phase
                error = np.abs(coord - truth)
                if tolerance == "8-bit":  # quantisation noise, in proportion to the period
                    tolerance = 1e-3 * code.period_px
                assert error.max() == 0.0 if exact else error.max() < tolerance, direction
            else:
                assert np.isnan(coord).all()


def _inside(sequence, x, y, margin_px):
    """Points at least ``margin_px`` inside the projector's image (negative: outside)."""
    width, height = sequence.projector_size
    low, high_x, high_y = -0.5 + margin_px, width - 0.5 - margin_px, height - 0.5 - margin_px
    return (x >= low) & (x < high_x) & (y >= low) & (y < high_y)


def _camera(
    sequence,
    *,
    shape=(330, 440),
    scale=(0.6, 0.6),
    offset=(-1.7, -2.3),
    gamma=2.2,
    blur_px=1.0,
    ambient=15.0,
    gain=200.0,
    noise=2.0,
    seed=1,
    dark=None,
    dtype=np.uint8,
):
    """A camera seeing the projector through a magnifying affine map, with realistic light.

    Camera pixel (col, row) sees projector point ``offset + scale * (col, row)``; the
    projector has a display gamma; the lens blurs; ambient light, shot-like noise and
    quantisation follow. ``dark`` (slice) is a region the projector does not reach.
    """
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]].astype(float)
    x = offset[0] + scale[0] * cols
    y = offset[1] + scale[1] * rows
    rng = np.random.default_rng(seed)
    full = np.iinfo(dtype).max
    width, height = sequence.projector_size
    outside = (x < -0.5) | (x >= width - 0.5) | (y < -0.5) | (y >= height - 0.5)
    images = []
    for frame in sequence.frames:
        light = frame_intensity(frame, x, y) ** gamma
        light[outside] = 0.0  # beyond the projector's image
        if dark is not None:
            light[dark] = 0.0
        image = ambient + gain * light
        if blur_px:
            image = cv2.GaussianBlur(image, (0, 0), blur_px)
        image = image + rng.normal(0.0, noise, shape)
        images.append(np.clip(np.rint(image * (full / 255.0)), 0, full).astype(dtype))
    return images, x, y


def test_degraded_camera_phase_accuracy():
    """Gamma 2.2, blur, ambient light, noise sigma 2: sub-0.05 px RMS, no outliers."""
    images, x, y = _camera(DEFAULT)
    maps = decode(images, DEFAULT)
    inside = _inside(DEFAULT, x, y, 2.0)  # the blurred projector border biases the phase
    assert maps.valid[inside].mean() > 0.999
    du, dv = (maps.u - x)[maps.valid & inside], (maps.v - y)[maps.valid & inside]
    assert np.sqrt(np.mean(du**2)) < 0.05 and np.sqrt(np.mean(dv**2)) < 0.05
    assert np.abs(du).max() < 0.3 and np.abs(dv).max() < 0.3  # no fringe-order jump
    # the predicted phase noise: sigma_I sqrt(2 / N) / B radians
    predicted = 2.0 * np.sqrt(2.0 / 8) / np.median(maps.modulation[maps.valid]) * 16 / (2 * np.pi)
    assert 0.5 * predicted < np.std(du) < 2.0 * predicted


def _without_complementary_bit(sequence):
    """The same sequence with the extra bit dropped: Gray stripes of one full period."""
    frames, keep = [], []
    for i, frame in enumerate(sequence.frames):
        if isinstance(frame, GrayFrame):
            if frame.bit == frame.bits - 1:
                continue
            frame = GrayFrame(frame.direction, frame.bit, frame.bits - 1, 2 * frame.stripe_px)
        frames.append(frame)
        keep.append(i)
    return PatternSequence(sequence.projector_size, tuple(frames)), keep


def test_complementary_bit_removes_jumps_at_period_edges():
    """Blurred Gray edges misplace the fringe order at period edges, unless corrected."""
    images, x, y = _camera(DEFAULT, blur_px=2.0, noise=3.0, offset=(-1.3, -2.1), seed=4)
    plain, keep = _without_complementary_bit(DEFAULT)
    corrected = decode(images, DEFAULT)
    uncorrected = decode([images[i] for i in keep], plain)
    jumps = []
    inside = _inside(DEFAULT, x, y, 3.0)
    for maps in (corrected, uncorrected):
        both = maps.valid & inside
        jumps.append(np.sum(np.abs(maps.u - x)[both] > 4) + np.sum(np.abs(maps.v - y)[both] > 4))
    assert jumps[0] == 0
    assert jumps[1] > 200  # period-sized errors along the fringe edges
    # away from the edges both decodings agree: the jumps are the only difference
    # (on the projector: beyond its edge neither decoding means anything)
    same = corrected.valid & uncorrected.valid & inside & (np.abs(uncorrected.u - x) < 4)
    assert np.allclose(corrected.u[same], uncorrected.u[same])


def test_complementary_code_tolerates_one_weak_bit_only_where_it_does_not_matter():
    """A pixel on one Gray stripe edge has one weak bit; either decision of it gives the
    same fringe order. A weak bit anywhere else could move the order: refused."""
    # a linear, dim projector: blurred stripe edges cross the white/black midpoint
    images, x, y = _camera(DEFAULT, gamma=1.0, gain=60.0, blur_px=2.0, noise=2.0, seed=6)
    maps = decode(images, DEFAULT)
    inside = _inside(DEFAULT, x, y, 3.0)
    ok = maps.valid & inside
    # blurred stripe edges: many valid pixels have a bit below the contrast limit ...
    assert np.count_nonzero(ok & (maps.bit_contrast < 5)) > 0.02 * np.count_nonzero(ok)
    # ... and not one of them has a fringe-order error (16 px; phase noise < 0.5 px)
    assert ok.sum() == np.count_nonzero(inside)
    assert np.abs(maps.u - x)[ok].max() < 1.0 and np.abs(maps.v - y)[ok].max() < 1.0
    # a coarse column bit made useless (frame = threshold) in a patch: its decision is
    # arbitrary there. Either decision gives the same order only within a quarter
    # period (4 px) of that bit's own edges (u = 64 and 192 for bit 1 of 5): elsewhere
    # the pixels must be refused
    code = DEFAULT.code("columns")
    white, black = images[DEFAULT.index_of("white")], images[DEFAULT.index_of("black")]
    threshold = ((white.astype(np.int32) + black) >> 1).astype(np.uint8)
    damaged = list(images)
    patch = np.s_[100:220, 100:340]
    frame = damaged[code.gray[1]].copy()
    frame[patch] = threshold[patch]
    damaged[code.gray[1]] = frame
    hurt = decode(damaged, DEFAULT)
    kept = hurt.valid[patch] & inside[patch]
    near_edge = np.minimum(np.abs(x[patch] - 63.5), np.abs(x[patch] - 191.5)) < 4.5  # phase noise
    assert kept.any() and not (kept & ~near_edge).any()
    assert np.abs(hurt.u[patch] - x[patch])[kept].max() < 1.0


def test_degraded_camera_gray_code_is_integer_exact():
    """OpenCV's pure Gray code: the integer column/row containing the seen point."""
    sequence = opencv_graycode(256, 192)
    images, x, y = _camera(sequence, blur_px=0.7)
    maps = decode(images, sequence)
    column, row = np.floor(x + 0.5), np.floor(y + 0.5)
    inside = _inside(sequence, x, y, 0.0)
    assert maps.valid[inside].mean() > 0.99
    # just outside, blurred light from the border decodes as the border pixel
    assert not maps.valid[~_inside(sequence, x, y, -2.0)].any()
    seen = maps.valid & inside
    exact = (maps.u == column) & (maps.v == row)
    assert exact[seen].mean() > 0.999
    near_edge = (np.abs(x + 0.5 - np.rint(x + 0.5)) < 0.35) | (
        np.abs(y + 0.5 - np.rint(y + 0.5)) < 0.35
    )
    assert (exact | near_edge)[seen].all()  # any miss is a neighbour at a pixel edge
    assert np.abs(maps.u - column)[seen].max() <= 1 and np.abs(maps.v - row)[seen].max() <= 1


def test_shadow_and_dark_regions_are_invalid():
    dark = np.s_[100:200, 150:300]
    deep = np.s_[104:196, 154:296]  # blur spreads light 4 px into the dark region
    images, _, _ = _camera(DEFAULT, dark=dark)
    maps = decode(images, DEFAULT)
    assert not maps.valid[deep].any()
    assert np.isnan(maps.u[deep]).all() and np.isnan(maps.v[deep]).all()
    assert np.percentile(maps.shadow_contrast[deep], 99) < 10
    # SLMaster's sequence has no white/black: the modulation test finds the dark region
    sequence = complementary_graycode(steps=12, gray_images=5, width=320, height=200)
    images, _, _ = _camera(sequence, shape=(330, 440), dark=dark)
    maps = decode(images, sequence)
    assert not maps.valid[deep].any()
    assert maps.valid[:, :100].mean() > 0.95
    assert np.isnan(maps.shadow_contrast).all() and np.isnan(maps.v).all()


def test_quality_maps():
    sequence = opencv_graycode(64, 32)
    images = _camera(sequence, shape=(40, 80), scale=(0.8, 0.8), offset=(0.0, 0.0))[0]
    maps = decode(images, sequence)
    stack = np.array(images, dtype=float)
    expected = np.abs(stack[0:-2:2] - stack[1:-2:2]).min(axis=0)
    assert np.array_equal(maps.bit_contrast, expected)
    assert np.array_equal(maps.shadow_contrast, np.maximum(stack[-2] - stack[-1], 0))
    assert np.array_equal(maps.modulation, expected / 2)
    assert np.array_equal(maps.intensity, stack[-2])
    assert np.array_equal(maps.valid, (expected >= 5) & (stack[-2] - stack[-1] > 10))
    assert all(m.shape == (40, 80) for m in (maps.u, maps.v, maps.valid, maps.saturated))
    assert maps.u.dtype == np.float32 and maps.valid.dtype == bool


def test_saturation_is_reported_and_rejected_in_phase_frames():
    images, x, _ = _camera(DEFAULT, gain=300.0)  # bright fringes clip at 255
    maps = decode(images, DEFAULT)
    clipped = np.max([images[i] for i in DEFAULT.code("columns").phase], axis=0) == 255
    assert clipped.mean() > 0.1
    assert maps.saturated[clipped].all() and not maps.valid[clipped].any()
    kept = decode(images, DEFAULT, reject_saturated=False)
    assert kept.valid[clipped].mean() > 0.9


def _near_thresholds(maps, min_modulation):
    """Pixels within rounding distance of a validity threshold of :func:`decode`."""
    near = np.abs(maps.modulation - min_modulation) < 0.01 * min_modulation / 20.0
    for coord, direction in ((maps.u, "columns"), (maps.v, "rows")):
        edge = DEFAULT.code(direction).extent_px - 0.5
        near |= (np.abs(coord + 0.5) < 1e-3) | (np.abs(coord - edge) < 1e-3)
    return near


def test_thresholds_scale_to_16_bit():
    images8, _, _ = _camera(DEFAULT, noise=3.0, gain=60.0, dark=np.s_[:, 380:])
    images16 = [i.astype(np.uint16) * 257 for i in images8]
    maps8 = decode(images8, DEFAULT, min_modulation=20.0)
    maps16 = decode(images16, DEFAULT, min_modulation=20.0)
    assert 0.05 < (~maps8.valid).mean() < 0.95
    # float32 rounding may flip a pixel that sits on a threshold (the modulation within
    # 1e-4 grey levels of it, or a coordinate on the range's edge, -0.5 or extent - 0.5):
    # compare the masks away from the thresholds; everywhere else they agree exactly
    at_threshold = _near_thresholds(maps8, 20.0) | _near_thresholds(maps16, 20.0 * 257)
    assert at_threshold.mean() < 1e-3
    assert np.array_equal(maps8.valid[~at_threshold], maps16.valid[~at_threshold])
    both = maps8.valid & maps16.valid
    assert np.allclose(maps8.u[both], maps16.u[both], atol=1e-4)
    assert np.allclose(maps16.modulation, maps8.modulation * 257, rtol=1e-4, atol=0.05)


def test_inputs_are_not_modified():
    images, _, _ = _camera(DEFAULT, shape=(60, 80))
    before = [i.copy() for i in images]
    decode(images, DEFAULT)
    assert all(np.array_equal(a, b) for a, b in zip(images, before, strict=True))


def test_phase_shift_sign_and_origin_are_honoured():
    frames = tuple(
        PhaseFrame("columns", n, 5, 64.0, shift_sign=-1, origin_px=3.25) for n in range(5)
    )
    sequence = PatternSequence((64, 8), frames)
    maps = decode(render_patterns(sequence, dtype=np.uint16), sequence, reject_saturated=False)
    valid = maps.valid
    # the single period starts at 3.25: columns 0..3 wrap to the end and are out of range
    assert not valid[:, :3].any() and valid[:, 4:].all()
    assert np.abs(maps.u[:, 4:] - np.arange(4, 64)).max() < 1e-3


def test_bad_images_name_the_image():
    sequence = opencv_graycode(16, 8)
    images = render_patterns(sequence)
    names = [f"scan/im{i}.png" for i in range(len(images))]
    with pytest.raises(InputError, match="9 images for a sequence of 16 frames") as info:
        decode(images[:9], sequence)
    assert info.value.source == "images"
    bad = list(images)
    bad[3] = bad[3][:, :10]
    with pytest.raises(InputError, match=r"scan/im3.png: is 10x8, the first image is 16x8"):
        decode(bad, sequence, names=names)
    bad[3] = images[3].astype(np.uint16)
    with pytest.raises(InputError, match="im3.png: is uint16, the first image is uint8"):
        decode(bad, sequence, names=names)
    bad[3] = images[3].astype(np.float32)
    with pytest.raises(InputError, match="image 3: has float32 pixels"):
        decode(bad, sequence)
    bad[3] = np.dstack([images[3]] * 3)
    with pytest.raises(InputError, match="image 3: expected a 2-D grey image"):
        decode(bad, sequence)
