"""Finder markers: run-length scanning for 1:1:3:1:1, cross-checks, centres."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from flag_scenes import face_homography, scene

from probescan.flag.finder import as_grey_float, binarise, find_finders, row_hits
from probescan.flag.layout import FaceLayout

LAYOUT = FaceLayout()


def _nearest(found, truth):
    d = np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2)
    return d.min(axis=0), d.argmin(axis=0)


def test_row_hit_centre_uses_pixel_centre_origin():
    """A marker row 2 px per module starting at column 10: centre at column 16.5."""
    row = np.zeros(40, np.uint8)
    for start, length in ((10, 2), (14, 6), (22, 2)):
        row[start : start + length] = 1
    q, total = row_hits(row[None, :])
    np.testing.assert_allclose(q, [[16.5, 0.0]])
    np.testing.assert_allclose(total, [14.0])


@pytest.mark.parametrize(
    "rot_deg,tilt_deg,axis_deg", [(0, 0, 0), (30, 45, 0), (-70, 60, 90), (150, 55, 45)]
)
def test_finders_of_a_face_found_with_subpixel_centres(rot_deg, tilt_deg, axis_deg):
    H = face_homography((500, 400), rot_deg=rot_deg, tilt_deg=tilt_deg, tilt_axis_deg=axis_deg)
    sc = scene([(1, H)], size=(1000, 800), seed=3)
    finders = find_finders(as_grey_float(sc.image))
    dist, idx = _nearest(finders.q_px, sc.finders[1])
    assert dist.max() < 0.6
    # The module size is the marker's along the four lines, of the order of the layout's.
    module_px = 5.0 * LAYOUT.module_mm
    assert np.all(
        (finders.module_px[idx] > 0.4 * module_px) & (finders.module_px[idx] < 1.3 * module_px)
    )


def test_plain_images_and_chessboards_hold_no_finders():
    rng = np.random.default_rng(0)
    noise = rng.normal(0.5, 0.02, (600, 800)).astype(np.float32)
    assert len(find_finders(noise)) == 0
    jj, ii = np.mgrid[0:600, 0:800] // 25
    board = cv2.GaussianBlur(((ii + jj) % 2).astype(np.float32), (0, 0), 0.8)
    assert len(find_finders(board)) == 0


def test_qr_codes_finders_are_markers_too():
    """QR codes carry the same markers: the finder stage finds them (the grid and the bar
    reject them later)."""
    qr = cv2.QRCodeEncoder.create().encode("probescan")
    img = np.pad(cv2.resize(qr, None, fx=6, fy=6, interpolation=cv2.INTER_NEAREST), 40,
                 constant_values=255).astype(np.float32) / 255  # fmt: skip
    finders = find_finders(cv2.GaussianBlur(img, (0, 0), 0.8))
    assert len(finders) == 3


def test_every_binarisation_is_a_dark_mask():
    sc = scene([(2, face_homography((300, 300)))], size=(600, 600))
    masks = binarise(as_grey_float(sc.image))
    assert len(masks) == 3  # two local-mean windows and the dim-face mask
    for m in masks:
        assert m.dtype == np.uint8 and set(np.unique(m)) <= {0, 1}
        assert 0.01 < m.mean() < 0.5
