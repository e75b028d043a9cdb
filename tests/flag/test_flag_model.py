"""The flag model, its layout and its code words."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from probescan.errors import InputError
from probescan.flag.artwork import face_artwork, rasterize
from probescan.flag.codes import FACE_IDS, code_distance, decode_face_code, face_code
from probescan.flag.layout import FaceLayout
from probescan.flag.model import flag_from_dict, flag_to_dict, nominal_flag


def test_code_words_are_far_apart_and_decode_exactly():
    words = {k: face_code(k) for k in FACE_IDS}
    for a, b in itertools.combinations(FACE_IDS, 2):
        assert np.count_nonzero(words[a] != words[b]) >= 4
    for k, word in words.items():
        assert decode_face_code(word) == k
        for flips in itertools.combinations(range(8), 1):
            bad = word.copy()
            bad[list(flips)] ^= True
            assert decode_face_code(bad) is None
            assert code_distance(bad) == (k, 1)


def test_nominal_flag_geometry():
    flag = nominal_flag()
    layout = flag.layout
    assert layout.n_corners == 30
    for face in flag.faces:
        # Corners lie on the face plane, the 3.8 mm grid is kept, normals point outwards.
        p_face = face.p_face
        np.testing.assert_allclose(p_face[:, 2], 0.0, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(np.diff(p_face[:5], axis=0), axis=1), 3.8)
        centre = face.p_flag.mean(axis=0)
        assert np.dot(face.normal_flag, centre - [0, 0, -flag.height_mm / 2]) > 0
    # Lateral faces sit at the hexagon's inradius; neighbours are 60 degrees apart.
    inradius = flag.side_mm * np.sqrt(3) / 2
    for k in range(1, 7):
        face = flag.face(k)
        np.testing.assert_allclose(face.p_flag @ face.normal_flag, inradius, atol=1e-9)
        n_next = flag.face(k % 6 + 1).normal_flag
        assert np.isclose(np.degrees(np.arccos(face.normal_flag @ n_next)), 60.0)
    np.testing.assert_allclose(flag.face(7).p_flag[:, 2], 0.0, atol=1e-12)


def test_flag_round_trip_and_tamper_detection():
    flag = nominal_flag()
    d = flag_to_dict(flag)
    assert flag_from_dict(d).fingerprint == flag.fingerprint
    d["faces"][2]["p_flag"][0][0] += 0.01
    with pytest.raises(InputError, match="fingerprint"):
        flag_from_dict(d, source="flag.json")
    with pytest.raises(InputError, match="not a probescan flag"):
        flag_from_dict({"format": "x"}, source="flag.json")


def test_layout_that_does_not_fit_is_refused():
    with pytest.raises(ValueError, match="does not fit"):
        FaceLayout(squares_x=8)


@pytest.mark.parametrize("face_id", [1, 7])
def test_raster_puts_corners_where_the_layout_says(face_id):
    """Each inner corner is a saddle of the raster exactly at the layout's position."""
    layout = FaceLayout()
    ppm = 10.0
    image, origin = rasterize(face_artwork(layout, face_id), ppm)
    q = (layout.corners_mm() - origin) * ppm  # pixel coordinates, centre origin
    for x, y in q[::7]:
        # The four quadrant means around a corner alternate black/white/black/white.
        tl = image[int(y - 8) : int(y - 2), int(x - 8) : int(x - 2)].mean()
        br = image[int(y + 3) : int(y + 9), int(x + 3) : int(x + 9)].mean()
        tr = image[int(y - 8) : int(y - 2), int(x + 3) : int(x + 9)].mean()
        assert abs(tl - br) < 0.05 and abs(tr - tl) > 0.9
    # Sub-pixel: the column profile through a vertical edge crosses 0.5 at the layout's x.
    x_edge = (layout.board_origin_mm[0] + layout.square_mm - origin[0]) * ppm
    row = int(round((layout.board_origin_mm[1] + 0.5 * layout.square_mm - origin[1]) * ppm))
    profile = image[row, int(x_edge) - 3 : int(x_edge) + 4]
    cols = np.arange(int(x_edge) - 3, int(x_edge) + 4)
    crossing = (
        np.interp(0.5, profile, cols)
        if profile[0] < profile[-1]
        else np.interp(0.5, profile[::-1], cols[::-1])
    )
    assert abs(crossing - x_edge) < 0.02
