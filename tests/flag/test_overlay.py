"""Overlay images: green dots on accepted grids, red on rejected, ids beside them."""

from __future__ import annotations

import numpy as np
from flag_scenes import face_homography, scene

from probescan.flag.detect import detect_faces
from probescan.flag.model import nominal_flag
from probescan.flag.overlay import ACCEPTED_RGB, REJECTED_RGB, overlay
from probescan.flag.records import FaceDetection

FLAG = nominal_flag()


def _colour_mask(rgb, colour):
    return np.all(rgb == np.array(colour, np.uint8), axis=2)


def test_accepted_green_rejected_red_input_untouched():
    sc = scene([(3, face_homography((300, 250), rot_deg=20, tilt_deg=30))], size=(600, 500))
    image = np.round(sc.image * 255).astype(np.uint8)
    before = image.copy()
    (det,) = detect_faces(image, FLAG)
    assert det.accepted
    rejected = FaceDetection(
        5, det.q_px + [0.0, 0.0], det.grid_ij, 0.1, False, "test", 1.0, det.finder_px
    )
    green = overlay(image, [det])
    red = overlay(image, [rejected])
    np.testing.assert_array_equal(image, before)
    assert green.shape == (500, 600, 3) and green.dtype == np.uint8
    # A dot on every corner, in the accepted colour (or the rejected one).
    for q in det.q_px:
        x, y = np.round(q).astype(int)
        assert tuple(green[y, x]) == ACCEPTED_RGB
        assert tuple(red[y, x]) == REJECTED_RGB
    assert not _colour_mask(green, REJECTED_RGB).any()
    assert not _colour_mask(red, ACCEPTED_RGB).any()
    # The id is written beside the grid: coloured pixels past the X marker.
    anchor = det.finder_px[1] + 0.25 * (det.finder_px[1] - det.finder_px[0])
    x, y = np.round(anchor).astype(int)
    assert _colour_mask(green[y - 15 : y + 2, x : x + 20], ACCEPTED_RGB).sum() > 10


def test_no_detection_is_the_grey_image():
    image = np.random.default_rng(0).integers(0, 65535, (40, 60), dtype=np.uint16)
    rgb = overlay(image, [])
    assert rgb.shape == (40, 60, 3)
    assert np.array_equal(rgb[:, :, 0], rgb[:, :, 1]) and np.array_equal(rgb[:, :, 1], rgb[:, :, 2])
