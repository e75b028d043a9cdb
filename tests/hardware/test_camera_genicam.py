"""GenICam cameras against a fake GenTL producer that behaves as harvesters 1.4 and real
producers do (tests/hardware/fake_gentl.py): one load per process, an unstable device
order, vendor node names, incomplete buffers dropped, device frame ids; on the virtual
clock. And the probing loop with the host firing both cameras at each press."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from fake_gentl import FakeCameraDevice, FakeGenTLProducer, LogicalErrorException

from probescan.errors import HardwareError
from probescan.hardware.camera import CameraTimeoutError, StereoCapture
from probescan.hardware.camera_genicam import GenICamCamera
from probescan.hardware.trigger import VirtualTrigger
from probescan.hardware.virtual_clock import VirtualClock


@pytest.fixture
def cti(tmp_path):
    path = tmp_path / "ProducerU3V.cti"
    path.write_bytes(b"")
    return path


def _rig(cti, clock, *, left_kw=None, right_kw=None, **cam_kw):
    devices = [FakeCameraDevice("21001", clock, **(left_kw or {})),
               FakeCameraDevice("21002", clock, **(right_kw or {}))]  # fmt: skip
    producer = FakeGenTLProducer(devices)
    cams = [GenICamCamera(cti, serial=s, name=n, harvester_factory=producer.harvester, **cam_kw)
            for s, n in (("21001", "left"), ("21002", "right"))]  # fmt: skip
    return producer, cams


def test_both_cameras_share_one_harvester_and_are_found_by_serial(cti):
    clock = VirtualClock()
    producer, (left, right) = _rig(cti, clock)
    # a second Harvester on the same producer is refused, as real producers do
    other = producer.harvester()
    other.add_file(str(cti))
    with pytest.raises(Exception, match="RESOURCE_IN_USE"):
        producer.harvester().add_file(str(cti))
    other.reset()
    loads = producer.loads
    left.open()
    right.open()
    assert producer.loads == loads + 1  # one Harvester for both
    assert left._ia.device.serial == "21001" and right._ia.device.serial == "21002"
    left.close()
    assert producer.loaded_by is not None  # still used by the right camera
    right.close()
    assert producer.loaded_by is None


def test_an_index_is_not_stable_and_says_so(cti, caplog):
    clock = VirtualClock()
    producer = FakeGenTLProducer([FakeCameraDevice(s, clock) for s in ("A", "B")])
    picked = []
    for _ in range(2):  # the producer lists its cameras in another order each time
        cam = GenICamCamera(cti, index=0, harvester_factory=producer.harvester)
        with caplog.at_level(logging.WARNING):
            cam.open()
        picked.append(cam._ia.device.serial)
        cam.close()
    assert picked[0] != picked[1]
    assert "give serial=" in caplog.text
    with pytest.raises(HardwareError, match=r"no camera with serial C .*found: [AB], [AB]"):
        GenICamCamera(cti, serial="C", harvester_factory=producer.harvester).open()
    assert producer.loaded_by is None  # released after the failure


def test_software_trigger_pairs_the_frames_of_one_trigger_despite_a_dropped_buffer(cti):
    clock = VirtualClock()
    # the right camera's 2nd frame is incomplete: dropped by harvesters, never delivered
    producer, cams = _rig(cti, clock, trigger="software", exposure_us=2000,
                          right_kw={"incomplete": {2}})  # fmt: skip
    stereo = StereoCapture(*cams, pair_by="sequence", timeout_s=0.5)
    stereo.open()
    nodes = producer.devices[0].nodes
    assert (nodes["TriggerMode"].value, nodes["TriggerSource"].value) == ("On", "Software")
    assert nodes["ExposureAuto"].value == "Off" and nodes["ExposureTime"].value == 2000.0
    pairs = [stereo.pair_of_press(0.0) for _ in range(3)]
    # press 2: the right frame never came; both were fired again (left frame 2 dropped as
    # stale): every pair is one trigger's two exposures, at the same moment
    assert [(p.left.seq, p.right.seq) for p in pairs] == [(1, 1), (3, 3), (4, 4)]
    for p in pairs:
        assert p.left.timestamp_s == p.right.timestamp_s
    assert producer.devices[0].frames_taken == 4 and producer.devices[1].frames_taken == 4
    stereo.close()


def test_hardware_trigger_pairs_by_device_frame_id_across_a_dropped_buffer(cti):
    clock = VirtualClock()
    producer, cams = _rig(cti, clock, right_kw={"incomplete": {3}, "clock_offset_s": 1e4})
    stereo = StereoCapture(*cams, pair_by="sequence", timeout_s=0.5)
    stereo.open()
    for _ in range(5):
        producer.pulse("Line0")
        clock.sleep(0.7)
    pairs = [stereo.grab() for _ in range(4)]
    # a host counter would pair left 3 with right 4 and every later frame one off
    assert [(p.left.seq, p.right.seq) for p in pairs] == [(1, 1), (2, 2), (4, 4), (5, 5)]
    assert all(int(p.left.image[0, 0]) == int(p.right.image[0, 0]) for p in pairs)
    with pytest.raises(CameraTimeoutError):
        cams[0].grab(0.1)
    stereo.close()


def test_slipped_frame_numbers_are_caught_by_the_cameras_clocks(cti):
    clock = VirtualClock()
    producer, cams = _rig(cti, clock)
    stereo = StereoCapture(*cams, pair_by="sequence", timeout_s=0.5)
    stereo.open()
    producer.pulse()
    clock.sleep(1.0)
    producer.devices[1].expose()  # a noise pulse on the right camera's input only
    clock.sleep(0.3)
    producer.pulse()
    clock.sleep(0.5)
    producer.pulse()
    stereo.grab()
    with pytest.raises(HardwareError, match="frame numbers slipped"):
        for _ in range(2):
            stereo.grab()
    stereo.close()


def test_vendor_node_names_and_every_setting_checked(cti):
    clock = VirtualClock()
    producer, (cam, _) = _rig(cti, clock, exposure_us=800,
                              left_kw={"exposure_node": "ExposureTimeAbs"})  # fmt: skip
    cam.open()
    assert producer.devices[0].nodes["ExposureTimeAbs"].value == 800.0
    cam.close()
    producer, (cam, _) = _rig(cti, clock, exposure_us=800, left_kw={"exposure_node": None})
    with pytest.raises(HardwareError, match="no exposure node.*ExposureTime, ExposureTimeAbs"):
        cam.open()
    assert producer.loaded_by is None
    producer, (cam, _) = _rig(cti, clock, trigger_line="Line3")
    with pytest.raises(HardwareError, match=r"cannot set TriggerSource to 'Line3' \(it offers: "
                       r"Line0, Line1, Software\): LogicalErrorException"):  # fmt: skip
        cam.open()


def test_pixel_formats_12_bit_scaled_bayer_refused_or_converted(cti):
    clock = VirtualClock()
    producer, (cam, _) = _rig(cti, clock, pixel_format="Mono12", trigger="software")
    cam.open()
    assert producer.devices[0].nodes["PixelFormat"].value == "Mono12"
    cam.fire()
    frame = cam.grab(0.5)
    # 12-bit full scale (4095) becomes 65520, not 4095 read as a dim 16-bit level
    assert frame.image.dtype == np.uint16 and int(frame.image.max()) == 4095 << 4
    cam.close()
    bayer = {"formats": ("BayerRG8",)}
    producer, (cam, _) = _rig(cti, clock, left_kw=bayer)  # asks Mono8 of a colour camera
    with pytest.raises(HardwareError, match=r"cannot set PixelFormat to 'Mono8' \(it offers: "
                       "BayerRG8"):  # fmt: skip
        cam.open()
    producer, (cam, _) = _rig(cti, clock, left_kw=bayer, pixel_format="BayerRG8")
    with pytest.raises(HardwareError, match="colour sensor's raw format; set bayer='convert'"):
        cam.open()
    producer, (cam, _) = _rig(cti, clock, left_kw=bayer, pixel_format="BayerRG8",
                              bayer="convert", trigger="software")  # fmt: skip
    cam.open()
    cam.fire()
    grey = cam.grab(0.5)
    assert grey.image.shape == (4, 8) and grey.image.dtype == np.uint8
    assert int(grey.image[1, 1]) == 1  # a flat raw image stays flat in grey
    cam.close()


def test_every_library_error_is_a_hardware_error(cti):
    clock = VirtualClock()
    producer, (cam, _) = _rig(cti, clock)
    producer.fail_on["add_file"] = LogicalErrorException("bad producer")
    with pytest.raises(HardwareError, match="not a loadable GenTL producer.*bad producer"):
        cam.open()
    producer.fail_on = {"create": LogicalErrorException("device busy")}
    with pytest.raises(HardwareError, match="connect failed.*device busy"):
        cam.open()
    assert producer.loaded_by is None
    producer.fail_on = {}
    cam.open()
    cam._ia.fetch = lambda timeout: (_ for _ in ()).throw(LogicalErrorException("unplugged"))
    with pytest.raises(HardwareError, match="fetch failed.*unplugged") as info:
        cam.grab(0.1)
    assert not isinstance(info.value, CameraTimeoutError)
    cam.close()


# ------------------------------------------------------------------ in the probing loop
def test_probe_loop_fires_both_cameras_at_each_press(tmp_path, cti):
    from probescan.app.probe_session import probe_session
    from probescan.session.journal import verify_session

    clock = VirtualClock()
    producer, cams = _rig(cti, clock, trigger="software", right_kw={"incomplete": {3}})
    stereo = StereoCapture(*cams, pair_by="sequence", timeout_s=0.5)
    presses = [0.5, 1.0, 1.5, 2.0]
    trigger = VirtualTrigger(presses, clock=clock.now, sleep=clock.sleep)
    result = probe_session(tmp_path / "s", stereo, trigger, count=4, clock=clock.now,
                           capture_thread=False)  # fmt: skip
    assert [a.event.seq for a in result.acquisitions] == [1, 2, 3, 4]
    for a, press in zip(result.acquisitions, presses, strict=True):
        assert a.pair.left.timestamp_s == a.pair.right.timestamp_s  # one trigger's pair
        # stamps on the cameras' own clocks: no delay or skew against the host's is recorded
        assert a.delay_s == 0.0 and "skew_s" not in a.record.meta and not a.host_clock
        # exposed when the press arrived (re-fired after the dropped buffer: a timeout,
        # 0.5 s, later; each fire after a few 1 ms flushes of the queue)
        assert press <= a.pair.left.timestamp_s <= press + 0.5 + 0.01
    assert verify_session(tmp_path / "s").ok
