"""Paced capture on the virtual rig: the structured-light scene rendered through the
virtual projector and cameras, decoded and checked against the truth; and what bad
pacing does."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.app.acquire import capture_sequence
from probescan.app.scan import default_sequence
from probescan.errors import HardwareError
from probescan.hardware.camera import StereoCapture
from probescan.hardware.camera_virtual import VirtualCamera, pattern_lit_render
from probescan.hardware.projector import VirtualProjector
from probescan.hardware.virtual_clock import VirtualClock
from probescan.sim.objects import default_object
from probescan.sim.rig import paper_rig
from probescan.sim.scan import render_scan
from probescan.structured_light.decode import decode
from probescan.structured_light.patterns import render_patterns

LATENCY_S, EXPOSURE_S, PERIOD_S = 0.05, 0.01, 1 / 60


def _index_rig(latency_s):
    """Cameras whose image is the projector's mean light during the exposure (cheap)."""
    clock = VirtualClock()
    proj = VirtualProjector((4, 1), clock=clock.now, latency_s=latency_s)

    def render(seq, t):
        parts = proj.on_during(t - EXPOSURE_S, t)
        return np.full((1, 1), sum(w * img.mean() for img, w in parts) if parts else -1.0)

    cams = [VirtualCamera(render, name=n, period_s=PERIOD_S, clock=clock.now, sleep=clock.sleep)
            for n in ("left", "right")]  # fmt: skip
    stereo = StereoCapture(*cams, tolerance_s=1e-6)
    stereo.open()
    return clock, proj, stereo


def test_each_frame_is_exposed_under_its_own_pattern_only():
    clock, proj, stereo = _index_rig(LATENCY_S)
    patterns = [np.full((1, 4), v, np.uint8) for v in (10, 200, 30, 250)]
    pairs = capture_sequence(proj, stereo, patterns, LATENCY_S, EXPOSURE_S,
                             clock=clock.now, sleep=clock.sleep)  # fmt: skip
    assert [int(round(p.left.image[0, 0])) for p in pairs] == [10, 200, 30, 250]
    assert [int(round(p.right.image[0, 0])) for p in pairs] == [10, 200, 30, 250]
    for (t_show, _), pair in zip(proj.shown, pairs, strict=True):
        assert pair.left.timestamp_s - EXPOSURE_S >= t_show + LATENCY_S


def test_ignoring_the_latency_captures_the_previous_pattern():
    clock, proj, stereo = _index_rig(LATENCY_S)
    values = [10, 200, 30, 250, 60, 180, 90]
    patterns = [np.full((1, 4), v, np.uint8) for v in values]
    pairs = capture_sequence(proj, stereo, patterns, 0.0, EXPOSURE_S,
                             clock=clock.now, sleep=clock.sleep)  # fmt: skip
    seen = [int(round(p.left.image[0, 0])) for p in pairs]
    assert not any(s == v for s, v in zip(seen, values, strict=True))  # never its own pattern
    assert seen[0] == -1 and set(seen[-3:]) <= set(values[:-3])  # dark, then lagging behind


def test_cameras_on_another_clock_are_a_clear_error():
    clock, proj, stereo = _index_rig(0.0)
    with pytest.raises(HardwareError, match="all older than the pattern"):
        capture_sequence(proj, stereo, [np.zeros((1, 4), np.uint8)], 0.0, 0.0,
                         clock=lambda: 1e6, sleep=clock.sleep)  # fmt: skip


def test_virtual_rig_scan_through_projector_and_cameras_decodes_the_plane():
    sim_rig = paper_rig(binning=8)  # 200x150 cameras: cheap
    obj = default_object("plane", sim_rig)
    sequence = default_sequence(sim_rig)
    patterns = render_patterns(sequence)
    views = render_scan(sim_rig, [obj], sequence, seed=3)  # each camera's view of each pattern
    dark = [len(sequence.frames) - 1] * 2  # the black frame: projector dark
    assert type(sequence.frames[-1]).__name__ == "BlackFrame"
    clock = VirtualClock()
    c = sim_rig.projector.config
    proj = VirtualProjector((c.width_px, c.height_px), clock=clock.now, latency_s=LATENCY_S)
    cams = [
        VirtualCamera(
            pattern_lit_render(
                patterns, images, proj, exposure_s=EXPOSURE_S, dark=images[dark[0]]
            ),  # fmt: skip
            name=name,
            period_s=PERIOD_S,
            clock=clock.now,
            sleep=clock.sleep,
        )
        for name, images in (("left", views.left), ("right", views.right))
    ]
    # shown in a shuffled order: each frame must be the one of the pattern then on
    order = np.random.default_rng(0).permutation(len(patterns))
    with StereoCapture(*cams, tolerance_s=1e-6) as stereo:
        pairs = capture_sequence(proj, stereo, [patterns[k] for k in order], LATENCY_S,
                                 EXPOSURE_S, clock=clock.now, sleep=clock.sleep)  # fmt: skip
    assert len(pairs) == len(sequence.frames)
    by_pattern = [pairs[int(np.flatnonzero(order == k)[0])] for k in range(len(patterns))]
    for k, pair in enumerate(by_pattern):
        np.testing.assert_array_equal(pair.left.image, views.left[k])
    for side in ("left", "right"):
        m = decode([getattr(p, side).image for p in by_pattern], sequence)
        truth = getattr(views, f"truth_{side}")
        ok = m.valid & truth.lit & ~truth.mixed
        assert ok.sum() > 0.9 * (truth.lit & ~truth.mixed).sum()  # the lit plate decodes
        assert np.median(np.abs(m.u[ok] - truth.u_px[ok])) < 0.1  # projector pixels
        assert np.median(np.abs(m.v[ok] - truth.v_px[ok])) < 0.1
    # without the latency, the same capture decodes to nothing like the plate
    proj.shown.clear()
    with StereoCapture(*cams, tolerance_s=1e-6) as stereo:
        late = capture_sequence(proj, stereo, patterns, 0.0, EXPOSURE_S,
                                clock=clock.now, sleep=clock.sleep)  # fmt: skip
    bad = decode([p.left.image for p in late], sequence)
    truth = views.truth_left
    ok = bad.valid & truth.lit
    assert ok.sum() < 0.5 * truth.lit.sum() or np.median(np.abs(bad.u[ok] - truth.u_px[ok])) > 10
