"""Dim and steep faces: a lateral face lit only by ambient light beside the brightly lit
top face, faces at 65-70 degrees, and the noise estimate on images with flat areas."""

from __future__ import annotations

import numpy as np
import pytest
from flag_scenes import prism_top_and_side

from probescan.flag.detect import detect_faces
from probescan.flag.finder import noise_sigma
from probescan.flag.model import nominal_flag

FLAG = nominal_flag()
LAYOUT = FLAG.layout


def _corner_errors(det, truth):
    idx = det.grid_ij[:, 1] * LAYOUT.grid_shape[0] + det.grid_ij[:, 0]
    return np.linalg.norm(det.q_px - truth[det.face_id][idx], axis=1)


def _found(scene):
    dets = detect_faces(scene.image, FLAG)
    for det in dets:  # never a wrong id or index
        assert det.face_id in scene.truth
        assert _corner_errors(det, scene.truth).max() < 0.5
    return {d.face_id: d for d in dets if d.accepted}


@pytest.mark.parametrize("levels", [(15.0, 55.0), (10.0, 50.0)])
def test_dim_side_face_beside_the_bright_top_face(levels):
    # 40 grey levels of contrast at 53 degrees, touching a face of 215 levels: the
    # small window's mean over the side face's markers is the bright face's.
    sc = prism_top_and_side(53.0, side_levels=levels)
    found = _found(sc)
    assert set(found) == {2, 7}
    side = found[2]
    assert len(side.q_px) == LAYOUT.n_corners
    assert np.sqrt(np.mean(_corner_errors(side, sc.truth) ** 2)) < 0.1


@pytest.mark.parametrize("tilt_deg", [65.0, 70.0])
def test_steep_side_face(tilt_deg):
    # modules of 1.7 and 1.4 px along the foreshortened axis
    sc = prism_top_and_side(tilt_deg, side_levels=(20.0, 235.0), gap_px=80.0)
    found = _found(sc)
    assert set(found) == {2, 7}
    assert len(found[2].q_px) >= 0.8 * LAYOUT.n_corners
    assert np.sqrt(np.mean(_corner_errors(found[2], sc.truth) ** 2)) < 0.15


@pytest.mark.parametrize("flat_share", [0.0, 0.6, 0.9])
def test_noise_estimate_with_flat_areas(flat_share):
    rng = np.random.default_rng(3)
    image = np.clip(rng.normal(120.0, 3.0, (600, 800)), 0, 255)
    image[:, : int(flat_share * 800)] = 0.0  # black, clipped: no noise seen there
    image = np.rint(image).astype(np.uint8)
    assert noise_sigma(image) == pytest.approx(3.0, rel=0.15)
    uniform = image.astype(np.float32)
    uniform[:, : int(flat_share * 800)] = 77.0  # exactly uniform (a synthetic ground)
    assert noise_sigma(uniform) == pytest.approx(3.0, rel=0.15)


def test_noise_estimate_of_a_clean_image_is_the_rounding():
    image = np.full((400, 400), 128, np.uint8)
    assert noise_sigma(image) == pytest.approx(1 / np.sqrt(12))
    # a clean black-and-white print: the only steps are its edges
    stripes = np.where((np.arange(400) // 7) % 2 == 0, 0, 255).astype(np.uint8)
    assert noise_sigma(np.tile(stripes, (400, 1))) == pytest.approx(1 / np.sqrt(12))
