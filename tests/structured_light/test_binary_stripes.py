"""A pure Gray code at about one camera pixel per projector pixel: outlier filters that keep
the cloud, sub-pixel stripe edges against the truth.

The virtual rig is the paper's binned 2x (800x600 cameras, 0.89 camera pixels per
projector pixel at 700 mm: the projector's one-pixel stripes barely resolved, with the
projector's blur, gamma 2.2 and the sensor's noise), showing OpenCV's Gray-code sequence
for its 1024x768 projector on a plane facing the rig.
"""

from __future__ import annotations

import numpy as np
import pytest

from probescan.sim.objects import default_object
from probescan.sim.rig import paper_rig
from probescan.sim.scan import render_scan
from probescan.structured_light.cloud import local_noise
from probescan.structured_light.decode import decode
from probescan.structured_light.frames import BlackFrame, GrayFrame, WhiteFrame
from probescan.structured_light.patterns import render_patterns
from probescan.structured_light.presets import opencv_graycode
from probescan.structured_light.reconstruct import reconstruct
from probescan.structured_light.sequence import PatternSequence


@pytest.fixture(scope="module")
def capture():
    rig = paper_rig(binning=2)
    config = rig.projector.config
    sequence = opencv_graycode(config.width_px, config.height_px)
    scan = render_scan(rig, [default_object("plane", rig)], sequence, seed=1)
    codes = [decode(images, sequence) for images in (scan.left, scan.right)]
    edges = [decode(images, sequence, stripe_edges=True) for images in (scan.left, scan.right)]
    return rig, scan, codes, edges


def _truth_error(maps, truth):
    ok = maps.valid & truth.lit & ~truth.mixed
    return np.concatenate([maps.u[ok] - truth.u_px[ok], maps.v[ok] - truth.v_px[ok]])


def test_the_grid_filter_empties_such_a_cloud_and_says_which_step(capture):
    """The failure: on a sparse projector grid the grid filter removes every point;
    the result says so, naming the step (the files' workflow refuses to write it)."""
    rig, _, codes, _ = capture
    with pytest.warns(UserWarning) as caught:  # and the filter_removed warnings
        result = reconstruct(*codes, rig.stereo, outlier_filter="grid")
    assert any("small_clusters step removed the last ones" in str(w.message) for w in caught)
    assert len(result.cloud) == 0
    assert "empty" in [w.code for w in result.warnings]
    assert sum(result.removed.values()) == result.n_matches > 100_000


def test_the_spacing_filter_keeps_the_codes(capture):
    rig, _, codes, _ = capture
    result = reconstruct(*codes, rig.stereo)
    assert result.mode == "codes" and result.outlier_filter == "spacing"
    assert len(result.cloud) > 0.99 * result.n_matches > 100_000
    assert result.warnings == ()
    assert list(result.removed) == ["triangulation", "reprojection", "isolated", "small_clusters"]


def test_stripe_edges_are_sub_pixel_against_the_truth(capture):
    _, scan, codes, edges = capture
    integer = _truth_error(codes[0], scan.truth_left)
    edge = _truth_error(edges[0], scan.truth_left)
    # integer stripe centres: uniform over a projector pixel, RMS about 0.29 px
    assert np.sqrt(np.mean(integer**2)) > 0.2
    assert np.sqrt(np.mean(edge**2)) < 0.1  # 0.05 projector px here
    assert np.percentile(np.abs(edge), 99.9) < 0.5  # no stripe off
    # pixels on stripe edges (one weak bit) are decoded too
    assert np.count_nonzero(edges[0].valid) > np.count_nonzero(codes[0].valid)


def test_stripe_edges_give_a_cloud_not_quantised(capture):
    rig, scan, codes, edges = capture
    by_codes = reconstruct(*codes, rig.stereo)
    result = reconstruct(*edges, rig.stereo)
    assert result.mode == "two-direction" and result.warnings == ()
    # against the truth: the left pixel's own surface point
    p_true = scan.truth_left.p_world.reshape(-1, 3)[result.cloud.grid_index]
    error = np.linalg.norm(rig.left.T_world_cam.apply(result.cloud.p) - p_true, axis=1)
    assert np.median(error) < 0.05  # 0.027 mm here
    assert error.max() < 0.3
    # local-plane noise: a quarter of the integer centroids' at most (0.014 against 0.21 mm)
    noise = [
        local_noise(r.cloud.p, k=24, radius_mm=3.0, degree=1, sample=20_000).median_mm
        for r in (by_codes, result)
    ]
    assert noise[1] < 0.25 * noise[0]
    assert result.median_epipolar_px <= by_codes.median_epipolar_px
    # the codes seen by both cameras that keep a point (97 % here)
    width = rig.projector.config.width_px

    def seen(maps):
        return set((maps.v[maps.valid].astype(np.int64) * width + maps.u[maps.valid]).tolist())

    both = seen(codes[0]) & seen(codes[1])
    index = result.cloud.grid_index
    u = np.rint(edges[0].u.ravel()[index]).astype(np.int64)
    v = np.rint(edges[0].v.ravel()[index]).astype(np.int64)
    kept = set((v * width + u).tolist()) & both
    assert len(kept) >= 0.93 * len(both)


def _thresholded_gray(width: int, height: int, stripe_px: float) -> PatternSequence:
    """Gray codes of both directions without inverse frames (thresholded at the midpoint of
    white and black)."""
    frames = []
    for direction, extent in (("columns", width), ("rows", height)):
        bits = max(1, (int(np.ceil(extent / stripe_px)) - 1).bit_length())
        frames += [GrayFrame(direction, bit, bits, stripe_px) for bit in range(bits)]
    return PatternSequence((width, height), (*frames, WhiteFrame(), BlackFrame()))


@pytest.mark.parametrize(
    "sequence",
    [opencv_graycode(64, 48), _thresholded_gray(64, 48, 1.0), _thresholded_gray(64, 48, 4.0)],
    ids=["pairs", "thresholded", "thresholded 4 px stripes"],
)
def test_stripe_edges_of_the_projector_images_themselves(sequence):
    """A camera that sees the projector's images pixel for pixel: every edge lies half way
    between two pixels, and each pixel between two edges gets its own column and row."""
    maps = decode(render_patterns(sequence), sequence, stripe_edges=True)
    rows, cols = np.mgrid[0:48, 0:64]
    # the first and last stripe of each line have an edge on one side only
    s = int(sequence.code("columns").stripe_px)
    inner = (cols >= s) & (cols < 64 - s) & (rows >= s) & (rows < 48 - s)
    assert maps.valid[inner].all()
    np.testing.assert_allclose(maps.u[maps.valid], cols[maps.valid], atol=1e-4)
    np.testing.assert_allclose(maps.v[maps.valid], rows[maps.valid], atol=1e-4)
