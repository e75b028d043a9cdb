"""Board capture on the virtual world: a pair per press, its coverage, the calibration
against the truth, and the faults (no camera, a dropped frame, a folder already used)."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.app.calibrate import calibrate_cameras
from probescan.app.capture import capture_board_pairs, open_board_devices
from probescan.camera.boards import ChessboardSpec
from probescan.devices.plan import new_world
from probescan.devices.virtual import world_runtime
from probescan.devices.world import Timing, write_world
from probescan.errors import HardwareError, InputError

BOARD = ChessboardSpec(cols=11, rows=8, square_mm=15.0)  # the virtual world's board


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    path = tmp_path_factory.mktemp("world") / "w.json"
    write_world(path, new_world("plane", binning=4, seed=5, board_views=9,
                                timing=Timing(press_interval_s=0.4)))  # fmt: skip
    return str(path)


def test_each_press_keeps_its_pose_and_the_calibration_meets_the_truth(world, tmp_path):
    stereo, trigger = open_board_devices(f"sim:{world}", f"sim:{world}", count=9)
    stereo.left.dropouts = frozenset({4})  # a frame that never comes: grabbed again
    seen = []
    pairs = capture_board_pairs(stereo, trigger, BOARD, 9, tmp_path / "v", on_pair=seen.append)
    assert len(pairs) == len(seen) == 9 and all(p.found_left and p.found_right for p in pairs)
    cover = [p.coverage_left for p in pairs]
    assert cover == sorted(cover) and cover[-1] > 0.3  # grows with each view
    import cv2

    runtime = world_runtime(world)
    for k in (0, 8):
        img = cv2.imread(str(pairs[k].left_path), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(img, runtime.press_view("board", k)[0])
    result = calibrate_cameras(str(tmp_path / "v" / "left_*.png"),
                               str(tmp_path / "v" / "right_*.png"), BOARD)  # fmt: skip
    truth = world_runtime(world).true_rig
    assert abs(result.rig.baseline_mm - truth.baseline_mm) < 0.1
    assert abs(result.rig.left.fx / truth.left.fx - 1) < 1e-3


def test_a_used_folder_is_refused_and_nothing_overwritten(world, tmp_path):
    (tmp_path / "left_00.png").write_bytes(b"mine")
    stereo, trigger = open_board_devices(f"sim:{world}", f"sim:{world}", count=1)
    with pytest.raises(InputError, match="already holds"):
        capture_board_pairs(stereo, trigger, BOARD, 1, tmp_path)
    assert (tmp_path / "left_00.png").read_bytes() == b"mine"


def test_no_camera_and_a_world_without_boards(tmp_path):
    stereo, trigger = open_board_devices("opencv:97,98", "sim", count=1)
    with pytest.raises(HardwareError, match="cannot open video device 97"):
        capture_board_pairs(stereo, trigger, BOARD, 1, tmp_path / "a")
    path = tmp_path / "w.json"
    write_world(path, new_world("plane", binning=4))
    stereo, trigger = open_board_devices(f"sim:{path}", f"sim:{path}", count=1)
    with pytest.raises(InputError, match="no board poses"):
        capture_board_pairs(stereo, trigger, BOARD, 1, tmp_path / "b")
