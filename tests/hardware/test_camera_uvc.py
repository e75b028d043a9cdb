"""UVC cameras against a fake that behaves as OpenCV's V4L2 back-end and uvcvideo do
(tests/hardware/fake_v4l2.py): a queue of four buffers with driver timestamps, a select
timeout, driver defaults, the USB bus's bandwidth; each on the virtual clock."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from fake_v4l2 import FakeV4L2Capture, UsbBus

from probescan.errors import HardwareError
from probescan.hardware.camera import CameraTimeoutError, StereoCapture, grab_retry
from probescan.hardware.camera_opencv import (
    SELECT_TIMEOUT_ENV,
    OpenCVCamera,
    StreamStartError,
)
from probescan.hardware.trigger import VirtualTrigger
from probescan.hardware.virtual_clock import VirtualClock


@pytest.fixture(autouse=True)
def _no_select_timeout_from_outside(monkeypatch):
    monkeypatch.delenv(SELECT_TIMEOUT_ENV, raising=False)


def _camera(clock, *, made=None, bus=None, name="cam", fake_kw=None, **kw):
    def factory(device, api):
        cap = FakeV4L2Capture(device, api, clock=clock, bus=bus, **(fake_kw or {}))
        if made is not None:
            made.append(cap)
        return cap

    return OpenCVCamera(0, name=name, capture_factory=factory, clock=clock.now, **kw)


def test_frames_queued_by_the_driver_keep_the_time_they_were_taken():
    clock = VirtualClock(100.0)
    made = []
    cam = _camera(clock, made=made, buffers=4)  # the driver's default queue
    cam.open()
    assert made[0].api == cv2.CAP_V4L2 and cam.period_s == pytest.approx(1 / 30)
    first = cam.grab(1.0)
    clock.sleep(1.0)  # the caller is busy: the four buffers fill, later frames are dropped
    late = [cam.grab(1.0) for _ in range(5)]
    period = 1 / 30
    # each frame is stamped at the end of its exposure (auto exposure: one frame interval
    # after its start), not when read: the four queued ones are 0.9 s old
    for f in [first, *late]:
        k = int(f.image[0, 0])
        assert f.timestamp_s == pytest.approx(100.0 + (k + 1) * period, abs=1e-6)
    assert [int(f.image[0, 0]) for f in late] == [2, 3, 4, 5, 32]  # 6-31 found no buffer
    assert clock.now() - late[0].timestamp_s > 0.85
    # stamped on arrival (the defect), the queued frames would all read as new
    host_clock = VirtualClock(100.0)
    host = _camera(host_clock, buffers=4, timestamps="host")
    host.open()
    host.grab(1.0)
    host_clock.sleep(1.0)
    stale = host.grab(1.0)
    assert int(stale.image[0, 0]) == 2 and stale.timestamp_s - 100.0 > 1.0  # 0.93 s wrong


def test_stereo_skew_and_pair_at_see_the_real_exposure_times():
    clock = VirtualClock()
    left = _camera(clock, name="left", buffers=4)
    right = _camera(clock, name="right", buffers=4)
    stereo = StereoCapture(left, right)
    stereo.open()
    assert stereo.tolerance_s == pytest.approx(0.5 / 30)  # half a frame interval
    left.grab(1.0)  # the left camera streams 12 ms before the right one
    clock.sleep(0.012)
    right.grab(1.0)
    pair = stereo.grab()
    assert pair.skew_s == pytest.approx(0.012, abs=1e-6)  # not zero
    clock.sleep(0.5)  # queues fill; the press was at this moment
    press = clock.now()
    kept = stereo.pair_at(press)
    assert abs(kept.time_s - press) <= 1 / 30  # the pair of the press, not of 0.5 s before
    stereo.close()


def test_a_driver_on_another_clock_is_refused():
    for offset in (1.7e9, -5000.0):  # the wall clock; a clock that started elsewhere
        cam = _camera(VirtualClock(50.0), fake_kw={"clock_offset_s": offset})
        cam.open()
        with pytest.raises(HardwareError, match="not on the host's monotonic clock"):
            cam.grab(1.0)
    ok = _camera(VirtualClock(50.0), fake_kw={"clock_offset_s": 1.7e9}, timestamps="host")
    ok.open()
    assert ok.grab(1.0).timestamp_s == pytest.approx(50.0 + 2 / 30)


def test_a_camera_that_stops_reports_in_seconds_not_thirty(monkeypatch):
    clock = VirtualClock()
    cam = _camera(clock, fake_kw={"stall_after": 4}, read_timeout_s=1.0)  # frames 1-3
    cam.open()
    assert cam.grab(1.0).seq == 0
    cam.grab(1.0), cam.grab(1.0)
    t = clock.now()
    with pytest.raises(HardwareError, match=r"no frame in 3 tries"):
        grab_retry(cam, 1.0, retries=2)
    assert clock.now() - t == pytest.approx(3.0)  # the select timeout set at open: 1 s
    # without it, OpenCV's default of 10 s a wait
    monkeypatch.setenv(SELECT_TIMEOUT_ENV, "10")
    slow_clock = VirtualClock()
    slow = _camera(slow_clock, fake_kw={"stall_after": 0})
    slow.open()
    with pytest.raises(CameraTimeoutError):
        slow.grab(1.0)
    assert slow_clock.now() == pytest.approx(10.0)


def test_every_setting_is_checked_and_read_back():
    clock = VirtualClock()
    made = []
    # the camera offers 1600x1200 at 15 frames/s only in MJPG: asked without the pixel
    # format, the driver snaps the rate to YUYV's 5 frames/s and says yes; the read-back
    # refuses it. A size it does not offer is snapped to the nearest: refused too.
    cam = _camera(clock, made=made, width=1600, height=1200, fps=15)
    with pytest.raises(HardwareError, match=r"runs at 5 frames/s, 15 were asked for at "
                       r"1600x1200 YUYV"):  # fmt: skip
        cam.open()
    assert made[-1].released
    cam = _camera(clock, made=made, width=1920, height=1080, fourcc="MJPG")
    with pytest.raises(HardwareError, match=r"gives 1600x1200 MJPG, 1920x1080 were asked"):
        cam.open()
    cam = _camera(clock, made=made, width=1600, height=1200, fps=15, fourcc="MJPG",
                  exposure=100)  # fmt: skip
    cam.open()
    props = [p for p, _ in made[-1].set_calls]
    assert props.index(cv2.CAP_PROP_FOURCC) < props.index(cv2.CAP_PROP_FRAME_WIDTH)
    assert cv2.CAP_PROP_READ_TIMEOUT_MSEC not in props  # V4L2 ignores it: not relied on
    assert (cam.pixel_format, cam.period_s) == ("MJPG", pytest.approx(1 / 15))
    frame = cam.grab(1.0)
    assert frame.image.shape == (1200, 1600)
    # exposure known (100 x 100 us): the end of exposure is 10 ms after the frame's start
    assert frame.timestamp_s == pytest.approx(made[-1].frame_start_s(1) + 0.010)
    # a control the camera lacks: refused by name
    bare = _camera(clock, made=made, exposure=50, fake_kw={"controls": ()})
    with pytest.raises(HardwareError, match="the driver refused manual exposure"):
        bare.open()
    with pytest.raises(ValueError, match="buffers must be 1 to 10"):
        OpenCVCamera(0, buffers=11)


def test_two_yuyv_cameras_on_one_usb2_bus_name_the_bandwidth():
    clock = VirtualClock()
    bus = UsbBus()
    left, right = _camera(clock, bus=bus, name="left"), _camera(clock, bus=bus, name="right")
    stereo = StereoCapture(left, right)
    stereo.open()
    with pytest.raises(StreamStartError, match="No space left on device.*MJPG"):
        stereo.grab()
    stereo.close()
    bus2 = UsbBus()
    mjpg = [_camera(clock, bus=bus2, name=n, fourcc="MJPG") for n in ("l", "r")]
    stereo = StereoCapture(*mjpg)
    stereo.open()
    pair = stereo.grab()
    assert abs(pair.skew_s) <= stereo.tolerance_s
    stereo.close()


def test_device_paths_by_id(tmp_path):
    clock = VirtualClock()
    with pytest.raises(HardwareError, match="/dev/v4l/by-id"):
        OpenCVCamera(str(tmp_path / "usb-cam-video-index0"), capture_factory=None).open()
    link = tmp_path / "usb-Vendor_Cam_1234-video-index0"
    link.write_bytes(b"")
    made = []
    cam = OpenCVCamera(str(link), capture_factory=lambda d, api: made.append(
        FakeV4L2Capture(d, api, clock=clock)) or made[-1], clock=clock.now)  # fmt: skip
    cam.open()
    assert made[0].device == str(link) and cam.name == f"opencv:{link}"
    cam.close()


@pytest.mark.parametrize("timestamps", ["driver", "host"])
def test_uvc_cameras_with_a_driver_queue_give_each_pattern_its_own_frames(timestamps):
    """UVC cameras whose driver queues four buffers (tests/hardware/fake_v4l2.py): with the
    driver's timestamps every frame kept was exposed under its pattern; stamped on
    arrival (the defect), queued frames of the previous pattern pass as new."""
    from probescan.app.acquire import capture_sequence
    from probescan.hardware.projector import VirtualProjector

    clock = VirtualClock()
    latency_s, exposure_s = 0.05, 0.010  # exposure: V4L2's 100 (x 100 us)
    proj = VirtualProjector((4, 1), clock=clock.now, latency_s=latency_s)

    def render(k, start_s):
        parts = proj.on_during(start_s, start_s + exposure_s)
        return np.full((480, 640), round(sum(w * img.mean() for img, w in parts)), np.uint8)

    bus = UsbBus(1e12)

    def cam(name):
        def factory(device, api):
            return FakeV4L2Capture(device, api, clock=clock, bus=bus, render=render)

        return OpenCVCamera(0, name=name, buffers=4, exposure=100, timestamps=timestamps,
                            capture_factory=factory, clock=clock.now)  # fmt: skip

    values = [10, 200, 30, 250, 60, 180]
    with StereoCapture(cam("left"), cam("right")) as stereo:
        stereo.grab()  # streaming
        pairs = []
        for v in values:  # a pattern, then the caller busy for a while (decoding, saving)
            pairs += capture_sequence(proj, stereo, [np.full((1, 4), v, np.uint8)], latency_s,
                                      exposure_s, clock=clock.now, sleep=clock.sleep)  # fmt: skip
            clock.sleep(0.3)
    seen = [int(p.left.image[0, 0]) for p in pairs]
    if timestamps == "driver":
        assert seen == values
    else:
        assert sum(s != v for s, v in zip(seen, values, strict=True)) >= len(values) - 1


# ------------------------------------------------------------------ in the probing loop
def _uvc_rig(presses, stall_after=None):
    clock = VirtualClock()
    bus = UsbBus(1e12)

    def cam(name, stall=None):
        def factory(device, api):
            return FakeV4L2Capture(device, api, clock=clock, bus=bus, stall_after=stall)

        return OpenCVCamera(0, name=name, capture_factory=factory, clock=clock.now, buffers=4)

    stereo = StereoCapture(cam("left"), cam("right", stall_after), retries=2)
    stereo.open()
    stereo.grab()  # streaming from now on (on a virtual clock nothing streams by itself)
    trigger = VirtualTrigger(presses, clock=clock.now, sleep=clock.sleep)
    return clock, stereo, trigger


def test_uvc_probe_loop_keeps_the_pair_of_each_press(tmp_path):
    from probescan.app.probe_session import probe_session
    from probescan.session.journal import verify_session

    presses = [0.2, 0.4, 0.6]
    clock, stereo, trigger = _uvc_rig(presses)
    result = probe_session(tmp_path / "s", stereo, trigger, count=3, clock=clock.now,
                           capture_thread=False)  # fmt: skip
    assert [a.event.seq for a in result.acquisitions] == [1, 2, 3]
    for a in result.acquisitions:
        assert abs(a.delay_s) <= 1 / 30 and abs(a.pair.skew_s) <= 1 / 60
        assert a.record.time_s == a.event.time_s - a.event.latency_s
    assert verify_session(tmp_path / "s").ok


def test_camera_that_stops_fails_the_loop_clearly_keeping_what_was_stored(tmp_path):
    from probescan.app.probe_session import probe_session
    from probescan.session.journal import read_acquisitions, verify_session

    clock, stereo, trigger = _uvc_rig([0.15, 0.3, 2.0], stall_after=20)
    with pytest.raises(HardwareError, match=r"camera 'right': no frame in 3 tries"):
        probe_session(tmp_path / "s", stereo, trigger, count=3, clock=clock.now,
                      capture_thread=False)  # fmt: skip
    acqs = read_acquisitions(tmp_path / "s")
    assert [a.trigger_seq for a in acqs] == [1, 2] and verify_session(tmp_path / "s").ok


def test_grey_images_keep_their_dtype():
    clock = VirtualClock()
    cam = _camera(clock, fake_kw={"render": lambda k, t: np.full((480, 640), 77, np.uint8)})
    cam.open()
    frame = cam.grab(1.0)
    assert frame.image.dtype == np.uint8 and int(frame.image[0, 0]) == 77
