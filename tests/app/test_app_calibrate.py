"""The calibration workflow: board specs from user input, failures in one line, the real set."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from probescan.app.calibrate import board_spec, calibrate_cameras, describe_board
from probescan.camera.boards import CharucoSpec, ChessboardSpec
from probescan.errors import EstimationError, InputError
from probescan.io.rig import read_rig

CHESS = ChessboardSpec(9, 6, 1.0)


def test_board_spec_builds_either_board():
    assert board_spec("chessboard", cols=9, rows=6, square_mm=25) == ChessboardSpec(9, 6, 25)
    spec = board_spec(
        "charuco", cols=11, rows=8, square_mm=20, marker_mm=15, dictionary="DICT_4X4_250",
        legacy_pattern=True,
    )  # fmt: skip
    assert spec == CharucoSpec(11, 8, 20, 15, "DICT_4X4_250", True)
    assert describe_board(spec) == "11x8 ChArUco board (DICT_4X4_250)"
    assert describe_board(CHESS) == "9x6 chessboard"


@pytest.mark.parametrize(
    ("kwargs", "source", "problem"),
    [
        (dict(board="circles"), "board", "unknown board 'circles'"),
        (dict(marker_mm=5.0), "board", "for ChArUco boards only"),
        (dict(legacy_pattern=True), "board", "for ChArUco boards only"),
        (dict(cols=1), "board", "at least 2x2 inner corners"),
        (dict(square_mm=-1.0), "board", "square size must be positive"),
        (dict(board="charuco"), "marker_mm", "needs its marker size"),
        (dict(board="charuco", marker_mm=30.0), "board", "must be positive and below the square"),
        (dict(board="charuco", marker_mm=5.0, dictionary="DICT_3X3_9"), "dictionary", "not an"),
        (
            dict(board="charuco", marker_mm=5.0, dictionary="getPredefinedDictionary"),
            "dictionary",
            "",
        ),
    ],
)
def test_board_spec_errors_name_the_argument(kwargs, source, problem):
    args = dict(board="chessboard", cols=9, rows=6, square_mm=25.0) | kwargs
    with pytest.raises(InputError) as err:
        board_spec(args.pop("board"), **args)
    assert err.value.source == source and problem in err.value.problem


def write_blank(folder, prefix, n, size=(640, 512)):
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(1, n + 1):
        cv2.imwrite(str(folder / f"{prefix}{i:02d}.png"), np.full(size[::-1], 200, np.uint8))
    return str(folder / f"{prefix}*.png")


def test_a_board_in_no_image_is_one_short_error_naming_the_files(tmp_path):
    left, right = write_blank(tmp_path, "left", 4), write_blank(tmp_path, "right", 4)
    with pytest.raises(EstimationError) as err:
        calibrate_cameras(left, right, CHESS)
    assert str(err.value) == (
        f"{tmp_path / 'left01.png'}..left04.png and {tmp_path / 'right01.png'}..right04.png: "
        "no 9x6 chessboard found in any image"
    )


def test_a_charuco_board_in_no_image(tmp_path):
    left, right = write_blank(tmp_path, "left", 3), write_blank(tmp_path, "right", 3)
    spec = board_spec("charuco", cols=11, rows=8, square_mm=20, marker_mm=15)
    with pytest.raises(EstimationError, match=r"no 11x8 ChArUco board \(DICT_5X5_1000\) found"):
        calibrate_cameras(left, right, spec)


def copy_real(real_data_dir, tmp_path, side, n):
    src = real_data_dir / "stereo-chessboard-640x512"
    for i in range(1, n + 1):
        shutil.copy(src / f"{side}{i:02d}.jpg", tmp_path / f"{side}{i:02d}.jpg")
    return str(tmp_path / f"{side}*.jpg")


@pytest.mark.real_data
def test_a_board_seen_by_one_camera_only_names_the_other(real_data_dir, tmp_path):
    left = copy_real(real_data_dir, tmp_path, "left", 3)
    right = write_blank(tmp_path, "right", 3)
    with pytest.raises(EstimationError) as err:
        calibrate_cameras(left, right, CHESS)
    assert str(err.value) == (
        f"{tmp_path / 'right01.png'}..right03.png: no 9x6 chessboard found in any right image, "
        "although the other camera sees it"
    )


@pytest.mark.real_data
def test_too_few_pairs_names_the_files_and_the_pairs(real_data_dir, tmp_path):
    left = copy_real(real_data_dir, tmp_path, "left", 2)
    right = copy_real(real_data_dir, tmp_path, "right", 2)
    with pytest.raises(EstimationError) as err:
        calibrate_cameras(left, right, CHESS)
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'left01.jpg'}..left02.jpg and ")
    assert "only 2 usable stereo pairs of 2 (3 needed)" in message
    assert "\n" not in message


@pytest.mark.real_data
def test_real_set_end_to_end(real_cli_calibration):
    run = real_cli_calibration
    assert run.status == 0, run.stderr
    result = run.result
    assert result.n_pairs_used == 25 and result.rejected == ()
    assert result.rms_stereo_px <= 0.20
    assert result.left.rms_px <= 0.16 and result.right.rms_px <= 0.17
    # The README's reference: |T| = 3.86 squares (1 "mm" squares here).
    assert result.rig.baseline_mm == pytest.approx(3.86, abs=0.05)
    stored = read_rig(run.rig_path)
    np.testing.assert_array_equal(stored.rig.left.K, result.rig.left.K)
    np.testing.assert_array_equal(stored.rig.right.dist, result.rig.right.dist)
    np.testing.assert_array_equal(stored.rig.T_right_left.t, result.rig.T_right_left.t)
    assert stored.metadata["calibration"] == json.loads(run.stdout)
