"""Reconstruction of the real captures: SLMaster's bust (one direction) and OpenCV's statue.

Figures and their reference are in docs/reconstruction.md. The SLMaster README's
reference pipeline reports about 417,000 matched pixels: as many as there are decoded
pixels in its rectified left image (417,220 here), occluded ones included. The right
camera does not see about 6 % of them, and probescan does not invent those points, so
the count asserted here is that of the points both cameras see.
"""

from __future__ import annotations

import numpy as np
import pytest

from probescan.app.images import load_gray
from probescan.errors import EstimationError
from probescan.io.opencv_yaml import import_opencv
from probescan.structured_light.cloud import local_noise
from probescan.structured_light.decode import decode
from probescan.structured_light.presets import complementary_graycode, opencv_graycode
from probescan.structured_light.reconstruct import CalibrationWarning, reconstruct

pytestmark = pytest.mark.real_data

SLMASTER = complementary_graycode(steps=12, gray_images=7, direction="vertical", width=1280)


@pytest.fixture(scope="module")
def bust(real_data_dir):
    folder = real_data_dir / "slmaster-binocular"
    rig = import_opencv([folder / "caliInfo.yml"]).rig
    maps = [
        decode([load_gray(folder / cam / f"{i:02d}.png") for i in range(19)], SLMASTER)
        for cam in "LR"
    ]
    return rig, reconstruct(*maps, rig)


def test_slmaster_bust_points(bust):
    _, result = bust
    assert result.mode == "one-direction"
    assert result.warnings == ()
    z = result.cloud.p[:, 2]
    in_range = np.count_nonzero((z > 500) & (z < 620))
    # 382,381 points here (393,569 over all depths: the shoulders reach 670 mm; 376,203
    # before pixels on one Gray stripe edge were kept)
    assert in_range >= 378_000
    assert len(result.cloud) >= 0.99 * result.n_matches  # few outliers to remove
    # epipolar lines are rows by construction: this checks the way back to the images
    assert result.median_epipolar_px < 1e-6
    assert 0.5 < np.median(result.cloud.quality) <= 1.0


def test_slmaster_bust_noise(bust):
    """Noise <= 0.015 mm by the measure of docs/reconstruction.md and by the README's."""
    _, result = bust
    noise = local_noise(result.cloud.p, k=24, radius_mm=2.0, degree=2, sample=100_000)
    assert noise.median_mm <= 0.0095  # 0.0087 mm here (required: <= 0.015)
    assert noise.index.size > 90_000
    # the README's estimate: robust second differences of Z along the rectified rows
    rows, cols = result.cloud.grid_shape
    z = np.full(rows * cols, np.nan)
    z[result.cloud.grid_index] = result.cloud.p[:, 2]
    z = z.reshape(rows, cols)
    second = (z[:, 2:] - 2 * z[:, 1:-1] + z[:, :-2]).ravel()
    second = second[np.isfinite(second) & (np.abs(second) < 1.0)]
    robust = 1.4826 * np.median(np.abs(second - np.median(second))) / np.sqrt(6.0)
    assert robust <= 0.0125  # 0.0114 mm here; the README's reference: about 0.013 mm


def test_statue_calibration_is_reported_as_not_fitting(real_data_dir):
    folder = real_data_dir / "opencv-statue-front"
    rig = import_opencv([folder / "calibrationParameters.yml"]).rig
    sequence = opencv_graycode(1280, 800)
    maps = [
        decode([load_gray(folder / f"pattern_cam{c}_im{i}.jpg") for i in range(1, 45)], sequence)
        for c in (1, 2)
    ]
    with pytest.warns(CalibrationWarning, match="the calibration does not fit the images"):
        result = reconstruct(*maps, rig)
    assert result.mode == "codes"
    # its README: decoded correspondences sit about 7.5-8 px off their epipolar lines
    assert 6.0 < result.median_epipolar_px < 10.0
    (warning,) = result.warnings
    assert warning.code == "calibration_mismatch"
    assert f"median {result.median_epipolar_px:.2f} px" in warning.message
    assert result.n_matches > 300_000  # the statue is matched all the same


def test_slmaster_bust_with_the_cameras_swapped_is_refused(bust, real_data_dir):
    rig, _ = bust
    folder = real_data_dir / "slmaster-binocular"
    maps = [
        decode([load_gray(folder / cam / f"{i:02d}.png") for i in range(19)], SLMASTER)
        for cam in "RL"
    ]
    # texture correlation of the matches: 0.20 as given, 0.56 swapped
    with pytest.raises(EstimationError, match=r"left and right look swapped: .* correlation"):
        reconstruct(*maps, rig)
    with pytest.raises(EstimationError, match="one camera's images given for both"):
        reconstruct(maps[0], maps[0], rig)


def test_statue_stripe_edges_against_integer_codes(real_data_dir):
    """Binary-only capture: sub-pixel stripe edges against integer code centroids on the
    same images (the statue's own calibration, whose epipolar error both inherit)."""
    folder = real_data_dir / "opencv-statue-front"
    rig = import_opencv([folder / "calibrationParameters.yml"]).rig
    sequence = opencv_graycode(1280, 800)
    images = [
        [load_gray(folder / f"pattern_cam{c}_im{i}.jpg") for i in range(1, 45)] for c in (1, 2)
    ]
    codes = [decode(im, sequence) for im in images]
    edges = [decode(im, sequence, stripe_edges=True) for im in images]
    with pytest.warns(CalibrationWarning):
        by_codes = reconstruct(*codes, rig)
    with pytest.warns(CalibrationWarning):
        by_edges = reconstruct(*edges, rig)
    assert by_codes.mode == "codes" and by_edges.mode == "two-direction"
    noise = [
        local_noise(r.cloud.p, k=24, degree=1, sample=50_000).median_mm
        for r in (by_codes, by_edges)
    ]
    assert noise[1] <= 0.5 * noise[0]  # 0.032 against 0.387 here
    assert by_edges.median_epipolar_px <= by_codes.median_epipolar_px  # 7.56 against 8.17

    def seen(maps):
        return maps.v[maps.valid].astype(np.int64) * 1280 + maps.u[maps.valid].astype(np.int64)

    both = np.intersect1d(seen(codes[0]), seen(codes[1]))
    index = by_edges.cloud.grid_index
    kept = np.rint(edges[0].v.ravel()[index]).astype(np.int64) * 1280 + np.rint(
        edges[0].u.ravel()[index]
    ).astype(np.int64)
    assert np.isin(both, kept).mean() >= 0.89  # 91 % here
