"""Board capture on the virtual world: a pair per press, its coverage, the calibration
against the truth, the presses of another trigger than the virtual operator's, cameras
fired by the host at each press, and the faults (no camera, a dropped frame, a folder
already used)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from probescan.app.calibrate import calibrate_cameras
from probescan.app.capture import capture_board_pairs, open_board_devices, pairs_at_presses
from probescan.camera.boards import ChessboardSpec
from probescan.camera.detection import detect_board
from probescan.devices.open import open_cameras
from probescan.devices.plan import new_world
from probescan.devices.spec import CameraSpec
from probescan.devices.virtual import world_runtime
from probescan.devices.world import Timing, write_world
from probescan.errors import HardwareError, InputError
from probescan.hardware.camera import CameraTimeoutError, Frame, StereoCapture
from probescan.hardware.trigger import VirtualTrigger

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


CORNER_TOLERANCE_PX = 1.0
"""A detected corner against the true corner's projection at 400x300: ten times the
detector's error on the virtual images, far below the corners' moves between poses."""


def _corner_error_px(image: np.ndarray, world: str, k: int) -> float:
    """The largest distance of the true corners of board pose ``k``, projected into the
    true left camera, to the nearest corner found in ``image``, px."""
    runtime = world_runtime(world)
    p_left = runtime.T_world_left.inverse().apply(runtime.board_corners(k))
    q_true = runtime.true_rig.left.project(p_left)
    q_found = detect_board(image, BOARD).q_px
    return float(np.linalg.norm(q_found[:, None] - q_true[None], axis=2).min(axis=0).max())


def test_a_keyboards_presses_take_the_boards_poses_in_turn(world, tmp_path):
    stereo = open_cameras(CameraSpec("sim", world=world), scene="board")
    trigger = VirtualTrigger([0.0, 0.0, 0.0], source="keyboard")
    pairs = capture_board_pairs(stereo, trigger, BOARD, 3, tmp_path / "k")
    images = [cv2.imread(str(p.left_path), cv2.IMREAD_UNCHANGED) for p in pairs]
    errors = [[_corner_error_px(im, world, k) for k in range(3)] for im in images]
    for k, row in enumerate(errors):  # press k shows pose k, and no other
        assert row[k] < CORNER_TOLERANCE_PX, errors
        assert min(row[:k] + row[k + 1 :]) > 10 * CORNER_TOLERANCE_PX, errors


class _HostFiredCamera:
    """A software-triggered camera: one frame per :meth:`fire`, none otherwise."""

    software_trigger = True

    def __init__(self, name: str):
        self.name, self.fired, self._queue = name, 0, []

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass

    def fire(self) -> None:
        self.fired += 1
        image = np.full((4, 4), self.fired, np.uint8)
        self._queue.append(Frame(image, float(self.fired), self.fired, self.name))

    def drop_stale(self) -> int:
        n = len(self._queue)
        self._queue.clear()
        return n

    def grab(self, timeout_s: float) -> Frame:
        if not self._queue:
            raise CameraTimeoutError(f"camera {self.name!r}: no frame within {timeout_s:g} s")
        return self._queue.pop(0)


def test_software_triggered_cameras_are_fired_once_at_each_press():
    cams = _HostFiredCamera("left"), _HostFiredCamera("right")
    stereo = StereoCapture(*cams, pair_by="sequence", timeout_s=0.01)
    pairs = list(pairs_at_presses(stereo, VirtualTrigger([0.0, 0.0, 0.0]), 3))
    assert [(p.left.seq, p.right.seq) for p in pairs] == [(1, 1), (2, 2), (3, 3)]
    assert [c.fired for c in cams] == [3, 3]
