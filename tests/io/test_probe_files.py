"""probe.json, probe_points.csv and report.html: round trips, atomic writes, bad files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from probescan.errors import InputError
from probescan.flag.model import nominal_flag
from probescan.inspection.probed import ProbedPoint
from probescan.io.points_csv import read_probe_points, write_probe_points
from probescan.io.probe import read_probe_calibration, write_probe_calibration
from probescan.io.report import write_report
from probescan.probe.synthetic import perturbed_flag
from probescan.probe.tip_calibration import (
    FaceTipCalibration,
    PlaneReport,
    TipSpec,
    calibrate_probe,
)


def _calibration(flag, tip=None):
    plane = PlaneReport(3000, 800, 780, 0.021, np.array([0.0, -0.8, 0.6]))
    faces = [
        FaceTipCalibration(
            k, "three_planes", np.array([1.0, 2.0, 3.0 + k]), np.eye(3) * 1e-4,
            np.array([0.0, 0.0, -160.0]), np.diag([1e-4, 2e-4, 3e-4]), 0.021,
            (plane, plane, plane), 64.0, 2340,
        )
        for k in (1, 3)
    ]  # fmt: skip
    return calibrate_probe(faces, flag, tip=tip or TipSpec())


def test_probe_json_round_trip(tmp_path):
    flag = nominal_flag()
    cal = _calibration(flag, TipSpec("ball", 1.5))
    path = tmp_path / "probe.json"
    write_probe_calibration(path, cal)
    d = json.loads(path.read_text())
    assert d["format"] == "probescan.probe_calibration" and d["version"] == 1
    assert d["flag_fingerprint"] == flag.fingerprint and d["method"] == "three_planes"
    back = read_probe_calibration(path, flag=flag)
    assert back.face_ids == (1, 3) and back.tip == TipSpec("ball", 1.5)
    for a, b in zip(cal.faces, back.faces, strict=True):
        np.testing.assert_array_equal(a.p_tip_face, b.p_tip_face)
        np.testing.assert_array_equal(a.cov_flag, b.cov_flag)
        assert a.planes[0].n_inliers == b.planes[0].n_inliers
        assert (a.rms_mm, a.angle_deg, a.n_used) == (b.rms_mm, b.angle_deg, b.n_used)
    assert not list(tmp_path.glob(".*.tmp"))


def test_probe_json_of_another_flag_is_refused(tmp_path):
    flag = nominal_flag()
    path = tmp_path / "probe.json"
    write_probe_calibration(path, _calibration(flag))
    other = perturbed_flag(flag, np.random.default_rng(0))
    with pytest.raises(InputError, match="belongs to another flag") as exc:
        read_probe_calibration(path, flag=other)
    assert str(path) in str(exc.value) and flag.fingerprint in str(exc.value)


def test_bad_probe_files_name_the_problem(tmp_path):
    path = tmp_path / "probe.json"
    with pytest.raises(InputError, match="no such file"):
        read_probe_calibration(path)
    path.write_text("{not json")
    with pytest.raises(InputError, match="not JSON"):
        read_probe_calibration(path)
    path.write_text(json.dumps({"format": "probescan.flag", "version": 1}))
    with pytest.raises(InputError, match="not a probescan probe calibration"):
        read_probe_calibration(path)
    d = json.loads(json.dumps(_dict()))
    d["version"] = 2
    path.write_text(json.dumps(d))
    with pytest.raises(InputError, match="unsupported probe calibration version 2"):
        read_probe_calibration(path)
    d = _dict()
    d["faces"][0]["cov_face"] = [[1, 0], [0, 1]]
    path.write_text(json.dumps(d))
    with pytest.raises(InputError, match=r"malformed probe calibration: cov_face must be"):
        read_probe_calibration(path)
    d = _dict()
    d["tip"] = {"kind": "ball", "radius_mm": 0}
    path.write_text(json.dumps(d))
    with pytest.raises(InputError, match="positive radius"):
        read_probe_calibration(path)


def _dict():
    from probescan.io.probe import probe_calibration_to_dict

    return probe_calibration_to_dict(_calibration(nominal_flag()))


def _points():
    nan = float("nan")
    return [
        ProbedPoint(1, np.array([1.0, 2.0, 700.123456]), 0.021, (1, 2), 0.0123, nan, "ok"),
        ProbedPoint(
            2, np.array([-5.0, 0.5, 690.0]), 0.034, (4,), nan, -0.02,
            "no scan: 2 points within 3 mm",
        ),
    ]  # fmt: skip


def test_probe_points_round_trip(tmp_path):
    path = tmp_path / "probe_points.csv"
    write_probe_points(path, _points())
    lines = path.read_text().splitlines()
    assert lines[0] == "id,x_mm,y_mm,z_mm,std_mm,faces,distance_scan_mm,distance_mesh_mm,status"
    assert lines[1] == "1,1.0000,2.0000,700.1235,0.0210,1 2,0.0123,,ok"
    back = read_probe_points(path)
    assert [p.point_id for p in back] == [1, 2]
    assert back[1].face_ids == (4,) and np.isnan(back[1].distance_scan_mm)
    assert back[1].status == "no scan: 2 points within 3 mm"
    np.testing.assert_allclose(back[0].p_world, [1.0, 2.0, 700.1235])


def test_a_failed_write_keeps_the_points_already_written(tmp_path, monkeypatch):
    path = tmp_path / "probe_points.csv"
    write_probe_points(path, _points()[:1])
    before = path.read_text()
    import probescan.io.files as files

    def full_disk(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "replace", full_disk)
    with pytest.raises(InputError, match="No space left on device"):
        write_probe_points(path, _points())
    monkeypatch.undo()
    assert path.read_text() == before
    assert not list(tmp_path.glob(".*.tmp"))
    path.write_text("id,x\n1,2\n")
    with pytest.raises(InputError, match="not a probe points file"):
        read_probe_points(path)


def test_report_is_written(tmp_path):
    path = tmp_path / "report.html"
    write_report(path, "<!DOCTYPE html><html></html>\n")
    assert path.read_text().startswith("<!DOCTYPE html>")
    with pytest.raises(InputError, match="no folder"):
        write_report(tmp_path / "missing" / "report.html", "x")
