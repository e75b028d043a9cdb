"""Stereo calibration on the real 640x512 chessboard set against OpenCV 5.1's figures.

The folder's README gives OpenCV's reference on all 25 pairs (findChessboardCorners,
cornerSubPix 11x11, calibrateCamera, stereoCalibrate): mono RMS 0.149 px (left) and
0.160 px (right), stereo 0.178 px with intrinsics fixed and 0.174 px jointly, |T| = 3.86
squares. We must use every pair and stay within 5 % of the mono figures.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from probescan.camera.boards import ChessboardSpec
from probescan.camera.calibration import calibrate_stereo

pytestmark = pytest.mark.real_data

REF_RMS_LEFT_PX = 0.149
REF_RMS_RIGHT_PX = 0.160
REF_BASELINE_SQUARES = 3.86


@pytest.fixture(scope="module")
def result(real_data_dir):
    folder = real_data_dir / "stereo-chessboard-640x512"
    if not folder.is_dir():
        pytest.skip(f"{folder} is absent")
    left = [
        cv2.imread(str(folder / f"left{i:02d}.jpg"), cv2.IMREAD_GRAYSCALE) for i in range(1, 26)
    ]
    right = [
        cv2.imread(str(folder / f"right{i:02d}.jpg"), cv2.IMREAD_GRAYSCALE) for i in range(1, 26)
    ]
    assert all(im is not None for im in left + right)
    names = [f"left{i:02d}.jpg|right{i:02d}.jpg" for i in range(1, 26)]
    copies = [im.copy() for im in left + right]
    res = calibrate_stereo(left, right, ChessboardSpec(9, 6, 1.0), names=names)
    for before, after in zip(copies, left + right, strict=True):
        np.testing.assert_array_equal(before, after)
    return res


def test_all_pairs_are_used(result):
    assert result.n_pairs_used == 25
    assert result.rejected == ()
    assert len(result.per_pair_rms_px) == 25
    assert all(v.used for v in result.left.views + result.right.views)


def test_rms_within_the_reference(result):
    assert result.left.rms_px <= 1.05 * REF_RMS_LEFT_PX
    assert result.right.rms_px <= 1.05 * REF_RMS_RIGHT_PX
    assert result.rms_stereo_px <= 0.20
    assert result.rms_stereo_fixed_px <= 0.20
    # The joint solution has more freedom; it is never worse than the fixed one.
    assert result.rms_stereo_joint_px <= result.rms_stereo_fixed_px + 1e-9


def test_board_shape_is_estimated_and_helps(result):
    """The hand-held paper board is not flat: its bow is found, and the fit improves on it.

    With a flat model the same set gives 0.114 / 0.114 px mono and 0.137 px stereo; the
    shaped board 0.104 / 0.106 and 0.128 px, with a bow of about 0.02 squares.
    """
    assert 0.005 < result.board_flatness_pv_mm < 0.05
    assert result.left.rms_px < 0.108 and result.right.rms_px < 0.110
    assert result.rms_stereo_px < 0.132


def test_rig_geometry(result):
    # Squares of 1 unit: the baseline is in squares.
    assert result.rig.baseline_mm == pytest.approx(REF_BASELINE_SQUARES, rel=0.02)
    # Side by side: the baseline runs along the cameras' x axes.
    t = result.rig.T_right_left.t
    assert abs(t[0]) > 5 * max(abs(t[1]), abs(t[2]))
    assert np.degrees(result.rig.T_right_left.angle_rad) < 10


def test_report_is_json_ready(result):
    d = json.loads(json.dumps(result.to_dict()))
    for key in ("rms_left_px", "rms_right_px", "rms_stereo_px", "baseline_mm", "n_pairs_used"):
        assert key in d
    assert d["rejected_pairs"] == []
    assert set(d["left"]["intrinsics_std"]) == {
        "fx",
        "fy",
        "cx",
        "cy",
        "k1",
        "k2",
        "p1",
        "p2",
        "k3",
    }
    assert 0 < d["left"]["coverage_total"] <= 1
    assert len(d["right"]["views"]) == 25
