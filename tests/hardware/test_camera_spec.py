"""``--cameras`` specs of real cameras, parsed and opened: the options reach the
back-ends (against the fakes of OpenCV's V4L2 back-end and of a GenTL producer,
tests/hardware/fake_v4l2.py and fake_gentl.py)."""

from __future__ import annotations

import json
import logging

import cv2
import pytest
from fake_gentl import FakeCameraDevice, FakeGenTLProducer
from fake_v4l2 import FakeV4L2Capture

from probescan.cli.main import main
from probescan.devices.open import CroppedCamera, open_cameras
from probescan.devices.spec import parse_cameras
from probescan.errors import InputError
from probescan.hardware import camera_genicam, camera_opencv
from probescan.hardware.camera import StereoCapture
from probescan.hardware.camera_opencv import SELECT_TIMEOUT_ENV, fourcc_text
from probescan.hardware.virtual_clock import VirtualClock


@pytest.fixture
def cti(tmp_path):
    path = tmp_path / "ProducerU3V.cti"
    path.write_bytes(b"")
    return path


@pytest.fixture
def v4l2(monkeypatch):
    """The fake V4L2 captures ``cv2.VideoCapture`` makes, by device."""
    monkeypatch.delenv(SELECT_TIMEOUT_ENV, raising=False)
    made = {}

    def factory(device, api):
        made[device] = FakeV4L2Capture(device, api, clock=VirtualClock())
        return made[device]

    monkeypatch.setattr(camera_opencv.cv2, "VideoCapture", factory)
    return made


def test_opencv_spec_options_parsed():
    spec = parse_cameras("opencv:0,/dev/v4l/by-id/usb-Cam_B-video-index0,size=1600x1200,"
                         "fps=15,fourcc=MJPG,exposure_us=8000,tolerance_ms=4")  # fmt: skip
    assert spec.devices == (0, "/dev/v4l/by-id/usb-Cam_B-video-index0")
    assert (spec.size, spec.fps, spec.fourcc) == ((1600, 1200), 15.0, "MJPG")
    assert spec.exposure_us == 8000.0 and spec.tolerance_s == pytest.approx(0.004)
    plain = parse_cameras("opencv:0,2")
    assert plain.devices == (0, 2) and plain.size is None and plain.tolerance_s is None


def test_opencv_spec_sets_size_rate_format_and_exposure_on_both_cameras(tmp_path, v4l2):
    by_id = tmp_path / "usb-Cam_B-video-index0"  # a /dev/v4l/by-id link stands in
    by_id.write_bytes(b"")
    spec = parse_cameras(f"opencv:3,{by_id},size=1600x1200,fps=15,fourcc=MJPG,"
                         "exposure_us=8000")  # fmt: skip
    stereo = open_cameras(spec)
    stereo.open()
    try:
        assert [stereo.left.device, stereo.right.device] == [3, str(by_id)]
        for cap in v4l2.values():
            assert cap.api == cv2.CAP_V4L2
            assert fourcc_text(cap.get(cv2.CAP_PROP_FOURCC)) == "MJPG"
            assert (cap.get(cv2.CAP_PROP_FRAME_WIDTH), cap.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (
                1600, 1200)  # fmt: skip
            assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(15.0)
            assert cap.get(cv2.CAP_PROP_EXPOSURE) == pytest.approx(80.0)  # 100 us units
        # no tolerance given: half the frame interval the cameras run at
        assert stereo.tolerance_s == pytest.approx(0.5 / 15, rel=1e-6)
    finally:
        stereo.close()


def test_opencv_spec_tolerance_given_is_kept(v4l2):
    stereo = open_cameras(parse_cameras("opencv:0,1,tolerance_ms=4"))
    stereo.open()
    try:
        assert stereo.tolerance_s == pytest.approx(0.004)
    finally:
        stereo.close()


def _producer(clock, serials):
    return FakeGenTLProducer([FakeCameraDevice(s, clock) for s in serials])


@pytest.mark.parametrize("listed", [("21001", "21002"), ("21002", "21001")])
def test_genicam_spec_opens_by_serial_whatever_the_producer_order(cti, monkeypatch, listed):
    clock = VirtualClock()
    producer = _producer(clock, listed)
    monkeypatch.setattr(camera_genicam, "_harvester", producer.harvester)
    spec = parse_cameras(f"genicam:{cti},left=21002,right=21001,exposure_us=2000,"
                         "pixel_format=Mono12")  # fmt: skip
    stereo = open_cameras(spec)
    stereo.open()
    try:
        assert stereo.left._ia.device.serial == "21002"
        assert stereo.right._ia.device.serial == "21001"
        for d in producer.devices:
            assert (d.nodes["TriggerMode"].value, d.nodes["TriggerSource"].value) == (
                "On", "Software")  # fmt: skip
            assert d.nodes["PixelFormat"].value == "Mono12"
            assert d.nodes["ExposureTime"].value == 2000.0
        pair = stereo.pair_of_press(0.0)  # the host fires both
        assert (pair.left.seq, pair.right.seq) == (1, 1)
        assert (pair.left.camera, pair.right.camera) == ("left", "right")
    finally:
        stereo.close()


def test_genicam_spec_hardware_trigger_line(cti, monkeypatch):
    producer = _producer(VirtualClock(), ("A", "B"))
    monkeypatch.setattr(camera_genicam, "_harvester", producer.harvester)
    stereo = open_cameras(parse_cameras(f"genicam:{cti},left=A,right=B,trigger=line1"))
    stereo.open()
    try:
        for d in producer.devices:
            assert d.nodes["TriggerSource"].value == "Line1"
            assert d.nodes["TriggerActivation"].value == "RisingEdge"
        assert not stereo.software_triggered
    finally:
        stereo.close()


def test_genicam_spec_by_index_warns_that_the_order_is_unstable(cti, monkeypatch, caplog):
    producer = _producer(VirtualClock(), ("A", "B"))
    monkeypatch.setattr(camera_genicam, "_harvester", producer.harvester)
    stereo = open_cameras(parse_cameras(f"genicam:{cti}"))
    with caplog.at_level(logging.WARNING):
        stereo.open()
    stereo.close()
    assert caplog.text.count("the producer's order is not stable") == 2


@pytest.mark.parametrize(
    "text,problem",
    [
        ("opencv:0,1,size=1600", "option size=1600: not WIDTHxHEIGHT"),
        ("opencv:0,1,fps=-5", "option fps=-5: not a positive number"),
        ("opencv:0,1,fourcc=MJPEG", "option fourcc=MJPEG: not four characters"),
        ("opencv:0,1,exposure_us=150", "option exposure_us=150: V4L2 sets"),
        ("opencv:0,1,timestamps=camera", "option timestamps=camera"),
        ("opencv:0,1,gain=3", "opencv has no option 'gain'"),
        ("opencv:0,1,fps=15,fps=30", "option fps is given twice"),
        ("opencv:0,1,fps=15,2", "'2' is not an option KEY=VALUE"),
        ("opencv:0,1,2", "opencv needs two devices"),
        ("opencv:0,0", "two different devices"),
        ("opencv:size=640x480", "opencv needs two devices"),
        ("genicam:/opt/x.cti,left=1", "options left and right go together"),
        ("genicam:/opt/x.cti,left=1,right=1", "name the same camera"),
        ("genicam:/opt/x.cti,trigger=hardware", "option trigger=hardware: not software"),
        ("genicam:/opt/x.cti,pixel_format=RGB8", "option pixel_format=RGB8"),
        ("genicam:/opt/x.cti,serial=1", "genicam has no option 'serial'"),
        ("genicam:left=1,right=2", "genicam needs the GenTL producer"),
    ],
)
def test_bad_option_is_one_error_naming_it(text, problem):
    with pytest.raises(InputError, match="--cameras") as info:
        parse_cameras(text)
    assert problem in str(info.value)


def test_probe_prints_no_skew_for_a_triggered_pair(tmp_path, cti, monkeypatch, capsys):
    producer = _producer(VirtualClock(), ("A", "B"))
    monkeypatch.setattr(camera_genicam, "_harvester", producer.harvester)
    argv = ["probe", "--cameras", f"genicam:{cti},left=A,right=B", "--trigger", "sim",
            "--count", "2"]  # fmt: skip
    assert main([*argv, "--session", str(tmp_path / "s")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split(", frames")[0] for line in out] == [
        f"acquisition {k}: trigger {k} (sim), pair triggered by the press (frame {k})"
        for k in (1, 2)
    ]
    assert main([*argv, "--session", str(tmp_path / "j"), "--json"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(x["skew_s"], x["delay_s"]) for x in lines] == [(None, None)] * 2


def test_cropped_cameras_keep_their_frame_rate_and_software_trigger(cti, monkeypatch, v4l2):
    uvc = open_cameras(parse_cameras("opencv:0,1,size=1280x720,fps=15,fourcc=MJPG"))
    cropped = StereoCapture(*(CroppedCamera(c, (0, 0, 64, 48)) for c in (uvc.left, uvc.right)))
    cropped.open()
    try:  # the pairing tolerance still comes from the frame rate
        assert cropped.tolerance_s == pytest.approx(0.5 / 15, rel=1e-6)
    finally:
        cropped.close()
    producer = _producer(VirtualClock(), ("A", "B"))
    monkeypatch.setattr(camera_genicam, "_harvester", producer.harvester)
    fired = open_cameras(parse_cameras(f"genicam:{cti},left=A,right=B"))
    cropped = StereoCapture(*(CroppedCamera(c, (0, 0, 4, 2)) for c in (fired.left, fired.right)),
                            pair_by="sequence")  # fmt: skip
    cropped.open()
    try:  # the host still fires both at the press
        pair = cropped.pair_of_press(0.0)
        assert pair.left.image.shape == (2, 4) and (pair.left.seq, pair.right.seq) == (1, 1)
    finally:
        cropped.close()
