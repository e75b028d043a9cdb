"""Camera back-ends and the stereo capture: UVC with a simple fake VideoCapture, replay on
real files, the virtual camera, pairing, the ring buffer, retries (the UVC and GenICam
drivers' own behaviour: test_camera_uvc.py, test_camera_genicam.py)."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from probescan.errors import HardwareError, InputError
from probescan.hardware.camera import (
    CameraTimeoutError,
    EndOfRecordingError,
    Frame,
    FrameSource,
    StereoCapture,
    grab_retry,
)
from probescan.hardware.camera_genicam import GenICamCamera
from probescan.hardware.camera_opencv import OpenCVCamera
from probescan.hardware.camera_replay import ReplayCamera
from probescan.hardware.camera_virtual import VirtualCamera, genlock
from probescan.hardware.virtual_clock import VirtualClock


class FakeCapture:
    """cv2.VideoCapture's interface: BGR frames, a scripted list of failed reads."""

    def __init__(self, index, *, opened=True, fail=(), size=(64, 48)):
        self.index, self.opened, self.fail = index, opened, set(fail)
        self.size = size
        self.props: dict[int, float] = {}
        self.reads = 0
        self.released = False

    def isOpened(self):
        return self.opened

    def set(self, prop, value):
        self.props[prop] = value
        return True

    def get(self, prop):
        return self.props.get(prop, 0.0)

    def read(self):
        k = self.reads
        self.reads += 1
        if k in self.fail:
            return False, None
        w, h = self.size
        bgr = np.zeros((h, w, 3), np.uint8)
        bgr[..., 0], bgr[..., 1], bgr[..., 2] = 10 * k, 20, 30  # B, G, R
        return True, bgr

    def release(self):
        self.released = True


def test_opencv_camera_reads_grey_frames_with_host_timestamps():
    made = []
    ticks = iter([1.0, 1.0, 1.5, 1.5, 2.0])  # before and after each read

    def factory(device, api):
        made.append(FakeCapture(device))
        return made[-1]

    cam = OpenCVCamera(3, name="left", width=64, height=48, fps=30, capture_factory=factory,
                       timestamps="host", clock=lambda: next(ticks))  # fmt: skip
    assert isinstance(cam, FrameSource)
    cam.open()
    cap = made[0]
    assert cap.index == 3
    assert cap.props[cv2.CAP_PROP_FRAME_WIDTH] == 64 and cap.props[cv2.CAP_PROP_FPS] == 30
    f0, f1 = cam.grab(0.5), cam.grab(0.5)
    assert f0.image.shape == (48, 64) and f0.image.dtype == np.uint8
    expected = round(0.114 * 10 + 0.587 * 20 + 0.299 * 30)  # OpenCV's BGR weights
    assert abs(int(f0.image[0, 0]) - expected) <= 1
    assert int(f1.image[0, 0]) > int(f0.image[0, 0])  # the second read, brighter blue
    assert (f0.seq, f1.seq) == (0, 1) and (f0.timestamp_s, f1.timestamp_s) == (1.0, 1.5)
    assert f0.camera == "left"
    cam.close()
    assert cap.released


def test_opencv_camera_unopened_device_is_a_clear_error():
    cam = OpenCVCamera(7, capture_factory=lambda d, api: FakeCapture(d, opened=False))
    with pytest.raises(HardwareError, match="cannot open video device 7"):
        cam.open()


def test_opencv_camera_wrong_size_is_an_error():
    cam = OpenCVCamera(0, width=640, height=480, capture_factory=lambda d, api: FakeCapture(d),
                       timestamps="host")  # fmt: skip
    cam.open()
    with pytest.raises(HardwareError, match="delivers 64x48 frames, 640x480"):
        cam.grab(1.0)


def test_timeouts_are_retried_then_a_clear_error():
    cap = FakeCapture(0, fail={1, 2})
    cam = OpenCVCamera(0, capture_factory=lambda d, api: cap, timestamps="host")
    cam.open()
    assert cam.grab(0.1).seq == 0  # streaming
    frame = grab_retry(cam, 0.1, retries=2)  # two failed reads, the third succeeds
    assert cap.reads == 4 and frame.seq == 1
    cap.fail = {4, 5, 6}
    with pytest.raises(HardwareError, match=r"no frame in 3 tries of 0.1 s") as info:
        grab_retry(cam, 0.1, retries=2)
    assert not isinstance(info.value, CameraTimeoutError)
    assert cap.reads == 7


def _write_recording(folder, n, sidecar=None):
    folder.mkdir()
    images = []
    for k in range(n):
        image = np.full((6, 8), 1000 * k + 7, np.uint16)  # 16-bit kept as is
        cv2.imwrite(str(folder / f"f{k}.png"), image)
        images.append(image)
    if sidecar is not None:
        (folder / "timestamps.csv").write_text(sidecar)
    return images


def test_replay_plays_natural_order_with_sidecar_timestamps(tmp_path):
    n = 12  # f10, f11 sort after f9
    rows = "".join(f"f{k}.png,{5 + 0.25 * k},{100 + k}\n" for k in range(n))
    images = _write_recording(tmp_path / "rec", n, "file,timestamp_s,seq\n" + rows)
    cam = ReplayCamera(tmp_path / "rec")
    cam.open()
    frames = [cam.grab(1.0) for _ in range(n)]
    for k, f in enumerate(frames):
        np.testing.assert_array_equal(f.image, images[k])
        assert f.image.dtype == np.uint16
        assert f.timestamp_s == pytest.approx(5 + 0.25 * k) and f.seq == 100 + k
    with pytest.raises(EndOfRecordingError, match="end of the recording"):
        cam.grab(1.0)


def test_replay_without_sidecar_and_looping(tmp_path):
    _write_recording(tmp_path / "rec", 3)
    cam = ReplayCamera(tmp_path / "rec", period_s=0.5, loop=True)
    cam.open()
    frames = [cam.grab(1.0) for _ in range(5)]
    assert [f.timestamp_s for f in frames] == [0.0, 0.5, 1.0, 1.5, 2.0]
    assert [f.seq for f in frames] == [0, 1, 2, 3, 4]
    np.testing.assert_array_equal(frames[3].image, frames[0].image)


@pytest.mark.parametrize(
    "sidecar,match",
    [
        ("file,timestamp_s\nf0.png,0\n", "no timestamp for 1 frame"),
        ("file,timestamp_s\nf0.png,1\nf1.png,0.5\n", "do not increase"),
        ("name,t\nf0.png,0\nf1.png,1\n", "header line"),
        ("file,timestamp_s\nf0.png,x\nf1.png,1\n", "line 2: not a number"),
    ],
)
def test_replay_bad_sidecar(tmp_path, sidecar, match):
    _write_recording(tmp_path / "rec", 2, sidecar)
    with pytest.raises(InputError, match=match):
        ReplayCamera(tmp_path / "rec").open()


def test_replay_of_a_real_recording(real_data_dir):
    folders = sorted(p.parent for p in real_data_dir.rglob("*.png"))
    if not folders:
        pytest.skip(f"no PNG frames under {real_data_dir}")
    folder = folders[0]
    cam = ReplayCamera(folder)
    cam.open()
    first = cam.grab(1.0)
    expected = cv2.imread(str(cam.files[0]), cv2.IMREAD_UNCHANGED)
    if expected.ndim == 3:
        expected = cv2.cvtColor(expected, cv2.COLOR_BGR2GRAY)
    np.testing.assert_array_equal(first.image, expected)
    assert len(cam.files) == len(list(folder.glob("*.png"))) + len(list(folder.glob("*.tif*")))


def test_genicam_missing_cti_names_the_file(tmp_path):
    cam = GenICamCamera(tmp_path / "nope.cti", harvester_factory=lambda: pytest.fail("no"))
    with pytest.raises(HardwareError, match=r"GenTL producer .*nope\.cti not found"):
        cam.open()


def _virtual(name, clock, period_s=0.1, offset=0, **kw):
    return VirtualCamera(lambda seq, t: np.full((2, 2), seq + offset, np.uint8), name=name,
                         period_s=period_s, clock=clock.now, sleep=clock.sleep, **kw)  # fmt: skip


def test_virtual_camera_deterministic_timestamps_and_missed_frames():
    clock = VirtualClock(10.0)
    cam = _virtual("v", clock)
    cam.open()
    frames = [cam.grab(1.0) for _ in range(3)]
    assert [f.timestamp_s for f in frames] == pytest.approx([10.0, 10.1, 10.2])
    assert [f.seq for f in frames] == [0, 1, 2] and int(frames[2].image[0, 0]) == 2
    clock.sleep(0.35)  # late: frames 3 and 4 are lost, 5 is in the buffer
    f = cam.grab(1.0)
    assert f.seq == 5 and f.timestamp_s == pytest.approx(10.5)
    assert clock.now() == pytest.approx(10.55)
    with pytest.raises(CameraTimeoutError):
        cam.grab(0.01)  # next frame 0.1 s away


def test_genlocked_virtual_cameras_pair_however_late_the_second_opens():
    clock = VirtualClock(5.0)
    left, right = genlock(_virtual("left", clock), _virtual("right", clock))
    stereo = StereoCapture(left, right, tolerance_s=0.002)
    right.open()
    clock.sleep(0.037)  # a loaded host between the two opens
    left.open()
    pair = stereo.grab()
    assert pair.left.timestamp_s == pair.right.timestamp_s == pytest.approx(5.0)
    assert pair.left.seq == pair.right.seq == 0
    # without the common trigger the same delay puts every pair 37 ms apart
    a, b = _virtual("left", clock), _virtual("right", clock)
    a.open()
    clock.sleep(0.037)
    b.open()
    assert abs(a.grab(1.0).timestamp_s - b.grab(1.0).timestamp_s) == pytest.approx(0.037)


def test_stereo_pairs_by_timestamp_dropping_the_older_frame():
    clock = VirtualClock()
    left = _virtual("left", clock, period_s=0.1)
    right = _virtual("right", clock, period_s=0.1)
    stereo = StereoCapture(left, right, tolerance_s=0.01)
    stereo.open()
    clock.sleep(0.05)
    # left's next frame is 0.1 (grabbed first), then right's is its own next frame 0.1
    pair = stereo.grab()
    assert pair.left.timestamp_s == pytest.approx(pair.right.timestamp_s)
    # a right camera whose frames are 50 ms out of phase never pairs
    clock2 = VirtualClock()
    l2 = _virtual("left", clock2)
    l2.open()
    clock2.sleep(0.05)
    r2 = _virtual("right", clock2)
    s2 = StereoCapture(l2, r2, tolerance_s=0.01, max_resync=4)
    s2.open()
    with pytest.raises(HardwareError, match="do not pair after 4 dropped frames"):
        s2.grab()


class _Scripted:
    """A source that returns scripted frames (seq, timestamp)."""

    def __init__(self, name, items):
        self.name, self.items = name, list(items)

    def open(self):
        pass

    def close(self):
        pass

    def grab(self, timeout_s):
        seq, t = self.items.pop(0)
        return Frame(np.zeros((1, 1), np.uint8), t, seq, self.name)


def test_stereo_pairs_by_sequence_after_a_dropped_frame():
    left = _Scripted("left", [(0, 0.0), (1, 0.1), (2, 0.2)])
    right = _Scripted("right", [(1, 0.1), (2, 0.2)])  # right missed trigger 0
    stereo = StereoCapture(left, right, pair_by="sequence")
    p = stereo.grab()
    assert (p.left.seq, p.right.seq) == (1, 1)
    assert stereo.grab().left.seq == 2


def test_pair_at_keeps_the_pair_of_the_press_moment():
    clock = VirtualClock()
    stereo = StereoCapture(_virtual("left", clock), _virtual("right", clock, offset=100),
                           buffer_size=5)  # fmt: skip
    stereo.open()
    for _ in range(6):  # frames at 0.0 .. 0.5 s; the buffer keeps 0.1 .. 0.5
        stereo.grab()
    pair = stereo.pair_at(0.32)  # the press at 0.32 s, reported late
    assert pair.left.seq == 3 and int(pair.right.image[0, 0]) == 103
    assert pair.skew_s == 0
    pair = stereo.pair_at(0.74)  # in the future: grabs on until it is passed
    assert pair.left.seq == 7 and stereo.buffered[-1].left.seq == 8
    with pytest.raises(HardwareError, match="older than the oldest kept stereo pair"):
        stereo.pair_at(0.1)


def test_threaded_capture_pairs_and_reports_camera_failure():
    # the thread runs on the wall clock: a virtual clock would let it race ahead
    period = 0.02

    def cam(name, dropouts=frozenset()):
        return VirtualCamera(lambda seq, t: np.zeros((2, 2), np.uint8), name=name,
                             period_s=period, dropouts=dropouts)  # fmt: skip

    stereo = StereoCapture(cam("left"), cam("right", set(range(12, 10_000))), timeout_s=0.05,
                           retries=2, buffer_size=200, tolerance_s=0.005)  # fmt: skip
    stereo.open()
    t0 = time.monotonic()
    stereo.start()
    try:
        target = t0 + 0.1
        pair = stereo.pair_at(target)
        # the nearest of the pairs on either side of the target (both kept when it was
        # chosen), however late the thread ran on a loaded machine
        kept = stereo.buffered
        before = [p for p in kept if p.time_s < target]
        after = [p for p in kept if p.time_s >= target]
        sides = ([before[-1]] if before else []) + [after[0]]
        assert pair is min(sides, key=lambda p: abs(p.time_s - target))
        assert abs(pair.skew_s) <= 0.005
        with pytest.raises(HardwareError, match=r"camera 'right': no frame in 3 tries"):
            stereo.pair_at(t0 + 60.0)
    finally:
        stereo.close()
