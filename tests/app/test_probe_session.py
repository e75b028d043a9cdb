"""The probing loop and the probe/session commands: end to end on the virtual rig, a slow
measurer and Ctrl-C on the virtual clock, a disk that fills up (UVC cameras in the loop:
tests/hardware/test_camera_uvc.py)."""

from __future__ import annotations

import csv
import errno
import json
import time

import numpy as np
import pytest

from probescan.app.probe_session import (
    SIM_PERIOD_S,
    TipOutcome,
    parse_cameras,
    parse_trigger,
    probe_session,
    sim_board_views,
)
from probescan.cli.main import main
from probescan.errors import InputError
from probescan.hardware.camera import StereoCapture
from probescan.hardware.camera_virtual import VirtualCamera
from probescan.hardware.trigger import VirtualTrigger
from probescan.hardware.virtual_clock import VirtualClock
from probescan.session import files as session_files
from probescan.session.journal import read_acquisitions, verify_session


def test_probe_sim_end_to_end_then_show_and_export(tmp_path, capsys):
    session = tmp_path / "session"
    argv = ["probe", "--session", str(session), "--cameras", "sim", "--trigger", "sim",
            "--count", "2", "--json"]  # fmt: skip
    assert main(argv) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [x["acquisition"] for x in lines] == [1, 2] and [x["trigger_seq"] for x in lines] == [
        1,
        2,
    ]
    assert all(not x["measured"] and "frames only" in x["note"] for x in lines)
    # the pair of the press's moment: checked on a virtual clock (test_a_slow_measurer...);
    # here, on the wall clock, only what does not depend on the machine's load
    for x in lines:
        assert abs(x["skew_s"]) <= 0.002 and isinstance(x["delay_s"], float)
    acqs = read_acquisitions(session)
    assert [a.trigger_seq for a in acqs] == [1, 2] and verify_session(session).ok
    views = sim_board_views()
    import cv2

    for a in acqs:
        left = cv2.imread(str(session / a.frames[0].path), cv2.IMREAD_UNCHANGED)
        assert any(np.array_equal(left, v[0]) for v in views)  # a rendered board view
    # a second run adds to the same session
    assert main(argv[:-1]) == 0
    out = capsys.readouterr()
    assert out.out.count("acquisition ") == 2 and "acquisition 3:" in out.out
    assert "not measured" in out.out and "frames only" in out.err
    assert main(["session", "show", str(session), "--json", "--verify"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["acquisitions"] == {"probe": 4} and summary["n_frames"] == 8
    assert summary["verify"]["ok"] and summary["verify"]["n_files"] == 8
    assert main(["session", "show", str(session)]) == 0
    assert "4 (4 probe)" in capsys.readouterr().out
    out_csv = tmp_path / "points.csv"
    assert main(["session", "export", str(session), "--csv", str(out_csv)]) == 0
    with open(out_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["acquisition_id"] for r in rows] == ["1", "2", "3", "4"]


def test_disk_full_stops_probing_with_a_clear_error(tmp_path, monkeypatch, capsys):
    real = session_files._write_all
    writes = {"n": 0}

    def fill_up(fd, data):
        writes["n"] += 1
        if writes["n"] > 2:  # the second acquisition's first frame
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, data)

    monkeypatch.setattr(session_files, "_write_all", fill_up)
    argv = ["probe", "--session", str(tmp_path / "s"), "--cameras", "sim", "--trigger", "sim",
            "--count", "3"]  # fmt: skip
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert "acquisition 1:" in captured.out and "acquisition 2" not in captured.out
    assert "the disk is full; acquiring stopped, the 1 acquisition(s) committed" in captured.err
    monkeypatch.undo()
    assert len(read_acquisitions(tmp_path / "s")) == 1 and verify_session(tmp_path / "s").ok


@pytest.mark.parametrize(
    "text,expected",
    [
        ("sim", ("sim", None, None)),
        ("opencv:0,2", ("opencv", (0, 2), None)),
        ("genicam:/opt/x.cti", ("genicam", None, "/opt/x.cti")),
    ],  # fmt: skip
)
def test_camera_specs(text, expected):
    spec = parse_cameras(text)
    assert (spec.kind, spec.devices, spec.cti_file) == expected


@pytest.mark.parametrize("text", ["opencv:1,1", "opencv:0", "uvc:0,1", "genicam:", "sim:"])
def test_bad_camera_specs(text):
    with pytest.raises(InputError, match="--cameras"):
        parse_cameras(text)


def test_trigger_specs():
    assert parse_trigger("serial:/dev/ttyACM0").port == "/dev/ttyACM0"
    assert parse_trigger("keyboard").kind == "keyboard"
    with pytest.raises(InputError, match="--trigger"):
        parse_trigger("serial")


def test_cli_errors(tmp_path, capsys):
    base = ["probe", "--session", str(tmp_path / "s"), "--trigger", "sim"]
    assert main([*base, "--cameras", "webcam"]) == 1
    assert "--cameras: 'webcam' is not one of" in capsys.readouterr().err
    assert main([*base, "--cameras", "sim", "--count", "0"]) == 2
    assert main([*base, "--cameras", f"genicam:{tmp_path / 'none.cti'}", "--count", "1"]) == 1
    assert "GenTL producer" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()  # no empty session left by a camera that failed
    assert main(["session", "show", str(tmp_path / "nothing")]) == 1
    assert "no such session folder" in capsys.readouterr().err


def test_session_show_verify_fails_on_an_altered_frame(tmp_path, capsys):
    session = tmp_path / "s"
    assert main(["probe", "--session", str(session), "--cameras", "sim", "--trigger", "sim",
                 "--count", "1"]) == 0  # fmt: skip
    (frame,) = [f for f in read_acquisitions(session)[0].frames if f.camera == "right"]
    (session / frame.path).write_bytes(b"not the frame")
    capsys.readouterr()
    assert main(["session", "show", str(session), "--verify"]) == 1
    assert f"0 missing, 1 altered of 2: {frame.path}" in capsys.readouterr().out


def test_triggered_cameras_pair_by_frame_number_in_the_loop(tmp_path):
    def cam(name):
        return VirtualCamera(lambda seq, t: np.full((4, 4), seq % 256, np.uint8), name=name,
                             period_s=0.02)  # fmt: skip

    stereo = StereoCapture(cam("left"), cam("right"), pair_by="sequence", timeout_s=0.5)
    result = probe_session(tmp_path / "s", stereo, VirtualTrigger([0.1, 0.2]), count=2)
    for a in result.acquisitions:
        left, right = a.record.frames
        assert left.camera_seq == right.camera_seq and a.pair.left.seq == a.pair.right.seq
    assert verify_session(tmp_path / "s").ok


# ------------------------------------------------------------------ capture and measurement
class _SlowMeasurer:
    """A measurer that returns only once the virtual clock is ``until_s``: every press
    after the first arrives while it is busy, longer than the ring buffer holds."""

    files = ()

    def __init__(self, clock, until_s, interrupt=False):
        self.clock, self.until_s, self.interrupt = clock, until_s, interrupt
        self.returned_at = []

    def detector(self):
        return None

    def measure(self, left, right, detector):
        if self.interrupt:
            raise KeyboardInterrupt
        for _ in range(600_000):  # the pinning thread moves the clock; this only waits
            if self.clock.now() >= self.until_s:
                break
            time.sleep(1e-4)
        else:
            raise AssertionError("the virtual clock stopped before the measurer was released")
        self.returned_at.append(self.clock.now())
        return TipOutcome("failed", "no face in both cameras")


def _virtual_clock_rig(presses, period_s=SIM_PERIOD_S, buffer_size=8):
    """Cameras whose frames show their number, and a trigger, on one virtual clock."""
    clock = VirtualClock()

    def cam(name):
        return VirtualCamera(lambda seq, t: np.full((4, 4), seq % 256, np.uint8), name=name,
                             period_s=period_s, clock=clock.now, sleep=clock.sleep)  # fmt: skip

    stereo = StereoCapture(cam("left"), cam("right"), tolerance_s=1e-6, buffer_size=buffer_size)
    trigger = VirtualTrigger(presses, clock=clock.now, sleep=clock.sleep)
    return clock, stereo, trigger


def test_a_slow_measurer_loses_no_press_and_each_keeps_the_pair_of_its_moment(tmp_path):
    presses = [0.4 * (k + 1) for k in range(6)]
    buffer_s = 8 * SIM_PERIOD_S  # what the ring buffer holds: 0.53 s
    clock, stereo, trigger = _virtual_clock_rig(presses)
    measurer = _SlowMeasurer(clock, until_s=presses[-1] + 2 * buffer_s)
    result = probe_session(tmp_path / "s", stereo, trigger, measurer=measurer,
                           idle_timeout_s=3.0, clock=clock.now, capture_thread=False)  # fmt: skip
    # the first measurement ended long after the last press left the ring buffer
    assert measurer.returned_at[0] >= presses[-1] + 2 * buffer_s
    assert [a.event.seq for a in result.acquisitions] == [1, 2, 3, 4, 5, 6]
    for a, press in zip(result.acquisitions, presses, strict=True):
        nearest = round(press / SIM_PERIOD_S)  # the frame nearest the press
        assert a.pair.left.seq == a.pair.right.seq == nearest
        assert int(a.pair.left.image[0, 0]) == nearest % 256
        assert abs(a.delay_s) <= SIM_PERIOD_S / 2 + 1e-9
        assert a.record.meta["measurement_status"] == "failed"
    assert [a.trigger_seq for a in read_acquisitions(tmp_path / "s")] == [1, 2, 3, 4, 5, 6]
    assert verify_session(tmp_path / "s").ok


def test_ctrl_c_while_measuring_keeps_every_pinned_press(tmp_path):
    presses = [0.4 * (k + 1) for k in range(4)]
    clock, stereo, trigger = _virtual_clock_rig(presses)
    measurer = _SlowMeasurer(clock, until_s=0.0, interrupt=True)
    result = probe_session(tmp_path / "s", stereo, trigger, measurer=measurer, count=4,
                           clock=clock.now, capture_thread=False)  # fmt: skip
    acqs = read_acquisitions(tmp_path / "s")
    assert 1 <= len(acqs) <= 4 and [a.trigger_seq for a in acqs] == list(range(1, len(acqs) + 1))
    assert acqs[0].meta["measurement_status"] == "error"  # committed before the interrupt
    assert all(a.meta["measurement_reason"] == "interrupted" for a in acqs)
    assert len(result.acquisitions) == len(acqs) - 1  # the interrupted one is not returned
    for a in result.acquisitions:
        assert abs(a.delay_s) <= SIM_PERIOD_S / 2 + 1e-9
    assert verify_session(tmp_path / "s").ok


# ------------------------------------------------------------------ measuring in the loop
def _virtual_probe_files(tmp_path, flag=None):
    """rig.json of the true paper rig and probe.json of the virtual probe's true tip."""
    from probescan.flag.model import nominal_flag
    from probescan.io.probe import write_probe_calibration
    from probescan.io.rig import save_rig
    from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe
    from probescan.sim.probe_geometry import P_TIP_FLAG
    from probescan.sim.rig import paper_rig

    flag = flag or nominal_flag()
    faces = []
    for face in flag.faces:
        cov = np.eye(3) * 1e-8
        p_face = face.T_flag_face.inverse().apply(P_TIP_FLAG)
        faces.append(FaceTipCalibration(face.face_id, "three_planes", p_face, cov,
                                        np.array(P_TIP_FLAG), cov, 0.0, (), 60.0, 0))  # fmt: skip
    rig_json, probe_json = tmp_path / "rig.json", tmp_path / "probe.json"
    save_rig(rig_json, paper_rig().stereo)
    write_probe_calibration(probe_json, calibrate_probe(faces, flag))
    return rig_json, probe_json


def _truth_of(left):
    from probescan.app.probe_session import sim_probe_views

    (tip,) = [v[2] for v in sim_probe_views() if np.array_equal(v[0], left)]
    return tip


def test_probe_loop_measures_each_press_against_the_truth(tmp_path):
    from probescan.app.probe_session import load_measurer, sim_probe_views
    from probescan.session.journal import export_csv, read_points

    rig_json, probe_json = _virtual_probe_files(tmp_path)
    measurer = load_measurer(probe_json, rig_json)
    views = sim_probe_views()
    n = len(views)
    # the virtual cameras show each pose for 0.4 s, on a virtual clock (nothing here depends
    # on how fast the machine measures); a press half way through each pose
    clock = VirtualClock()
    hold = round(0.4 / SIM_PERIOD_S)

    def cam(side, name):
        return VirtualCamera(lambda seq, t: views[(seq // hold) % n][side], name=name,
                             period_s=SIM_PERIOD_S, clock=clock.now, sleep=clock.sleep)  # fmt: skip

    stereo = StereoCapture(cam(0, "left"), cam(1, "right"), tolerance_s=1e-6)
    trigger = VirtualTrigger([0.4 * (k + 0.5) for k in range(n)], source="sim", clock=clock.now,
                             sleep=clock.sleep)  # fmt: skip
    seen = []
    result = probe_session(tmp_path / "s", stereo, trigger, count=n, measurer=measurer,
                           on_acquisition=seen.append, clock=clock.now,
                           capture_thread=False)  # fmt: skip
    for k, a in enumerate(result.acquisitions):  # each press kept the pose of its moment
        assert np.array_equal(a.pair.left.image, views[k][0])
    assert len(result.acquisitions) == n and seen == list(result.acquisitions)
    points = {p.acquisition_id: p for p in read_points(tmp_path / "s")}
    n_ok = 0
    for a in result.acquisitions:
        o = a.outcome
        assert o is not None and o.status in ("ok", "rejected", "failed")
        assert a.record.meta["measurement_status"] == o.status
        assert len(a.record.calibration_ids) == 2  # probe.json and rig.json, copied in
        if o.measurement is None:
            assert o.reason and a.point_id is None and a.record.id not in points
            continue
        m = o.measurement
        truth = _truth_of(a.pair.left.image)
        err = np.linalg.norm(m.p_world - truth)
        # the predicted uncertainty covers the error (exact calibration: tracking alone)
        assert err < 4 * m.std_mm + 0.01, (err, m.std_mm)
        p = points[a.record.id]
        assert p.id == a.point_id and p.meta["status"] == o.status
        assert np.allclose(p.p_mm, m.p_world) and np.allclose(p.cov_mm2, m.cov)
        n_ok += o.status == "ok"
    assert n_ok >= 1
    out = tmp_path / "points.csv"
    export_csv(tmp_path / "s", out)
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == n
    for r, a in zip(rows, result.acquisitions, strict=True):
        assert r["status"] == a.outcome.status
        if a.outcome.measurement is not None:
            m = a.outcome.measurement
            assert float(r["std_mm"]) == pytest.approx(m.std_mm, abs=1e-6)
            assert float(r["x_mm"]) == pytest.approx(m.p_world[0], abs=1e-5)
            assert len(r["cov_mm2"].split(";")) == 9
        else:
            assert r["x_mm"] == "" and r["note"] == a.outcome.reason


def test_probe_cli_measures_with_probe_and_rig(tmp_path, capsys):
    rig_json, probe_json = _virtual_probe_files(tmp_path)
    argv = ["probe", "--session", str(tmp_path / "s"), "--cameras", "sim", "--trigger", "sim",
            "--count", "2", "--probe", str(probe_json), "--rig", str(rig_json)]  # fmt: skip
    assert main([*argv, "--json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(lines) == 2
    for x in lines:
        assert x["status"] in ("ok", "rejected", "failed")
        if x["status"] != "failed":
            assert len(x["p_world_mm"]) == 3 and x["std_mm"] > 0 and x["point_id"] >= 1
        assert x["measured"] == (x["status"] == "ok")
    assert main(argv) == 0
    out = capsys.readouterr()
    assert out.out.count("acquisition ") == 2
    assert ("tip (" in out.out or "take it again" in out.out) and "frames only" not in out.err
    assert "tip(s) measured" in out.err


def test_probe_cli_refuses_a_half_or_foreign_measuring_setup(tmp_path, capsys):
    import dataclasses

    from probescan.flag.model import nominal_flag

    rig_json, probe_json = _virtual_probe_files(tmp_path)
    base = ["probe", "--session", str(tmp_path / "s"), "--cameras", "sim", "--trigger", "sim",
            "--count", "1"]  # fmt: skip
    assert main([*base, "--probe", str(probe_json)]) != 0
    assert "--rig" in capsys.readouterr().err
    # a calibration made with another flag (one face 10 um off): refused, named
    other = tmp_path / "other"
    other.mkdir()
    nominal = nominal_flag()
    moved = dataclasses.replace(nominal.faces[0], p_flag=nominal.faces[0].p_flag + [0.01, 0, 0])
    flag = dataclasses.replace(nominal, faces=(moved, *nominal.faces[1:]), measured=True)
    _, foreign = _virtual_probe_files(other, flag)
    assert main([*base, "--probe", str(foreign), "--rig", str(rig_json)]) != 0
    assert "flag" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()
