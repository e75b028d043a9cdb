"""Scans from the operator's page (TestClient) on a virtual world that scans in seconds."""

from __future__ import annotations

import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from conftest import points_off_the_plane
from probescan.app.operator import Operator, OperatorConfig
from probescan.app.operator_scan import MAX_VIEW_POINTS, Scans
from probescan.app.probe_session import CameraSpec, TriggerSpec, open_cameras
from probescan.devices.spec import ProjectorSpec
from probescan.devices.virtual import world_runtime
from probescan.web.app import create_app

OFFSETS_MM = (0.3, 0.0, -0.3)


def _operator(tmp_path, probe_files, world) -> Operator:
    rig_json, probe_json = probe_files
    config = OperatorConfig(tmp_path / "session", rig_json, probe_json,
                            CameraSpec("sim", world=str(world)), TriggerSpec("sim"),
                            projector=ProjectorSpec("sim", world=str(world)))  # fmt: skip
    # the live view on the board's views (cheap; no flag): the scan is what is tested
    op = Operator(config, stereo=open_cameras(CameraSpec("sim")))
    op.start()
    assert op.wait_live(0, 120.0) is not None, op.live_error
    return op


def _wait_done(client, scan_id: int, timeout_s: float = 240.0) -> dict:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        job = client.get(f"/api/scans/{scan_id}").json()
        if job["status"] != "running":
            return job
        time.sleep(0.2)
    raise AssertionError(f"scan {scan_id} still running after {timeout_s} s: {job}")


def test_a_scan_from_the_page_is_kept_in_the_session_with_its_cloud(tmp_path, probe_files,
                                                                   scan_world):  # fmt: skip
    op = _operator(tmp_path, probe_files, scan_world)
    runs = tmp_path / "session" / "scan_runs"
    try:
        with TestClient(create_app(op)) as c:
            first = c.post("/api/scans").json()
            assert first["id"] == 1 and first["status"] == "running"
            assert c.post("/api/scans").status_code == 409  # one at a time
            assert c.post("/api/press").status_code == 409  # the scan has the cameras
            assert c.post("/api/scans/1/cancel").status_code == 200
            assert _wait_done(c, 1)["status"] == "cancelled"
            assert c.post("/api/scans/1/cancel").status_code == 409  # not running
            # three points off the true plane, journalled as tips of a press (before the
            # scan: their deviations come with it)
            acq = c.post("/api/press").json()["acquisition_id"]
            for p in points_off_the_plane(scan_world, OFFSETS_MM):
                op.session.add_point(acq, p, meta={"status": "ok", "std_mm": 0.01,
                                                   "tip_radius_mm": 0.0})  # fmt: skip
            assert all(p["dev_scan_mm"] is None for p in c.get("/api/points").json())
            second = c.post("/api/scans").json()
            assert second["id"] == 2 and second["folder"].endswith("scan_runs/002")
            job = _wait_done(c, 2)
            assert job["status"] == "done", job
            assert job["n_frames"] > 20 and job["image_size"] == [400, 300]
            assert job["n_points"] > 10_000
            # the cancelled scan's folder is still there; the second wrote its own
            assert (runs / "001").is_dir() and not (runs / "001" / "cloud.ply").exists()
            assert {"cloud.ply", "scan.json", "sequence.json", "left", "right"} <= {
                f.name for f in (runs / "002").iterdir()}  # fmt: skip
            r = c.get("/api/scans/2/cloud")
            p = np.frombuffer(r.content, "<f4").reshape(-1, 3)
            assert len(p) == int(r.headers["X-Points"]) == min(MAX_VIEW_POINTS, job["n_points"])
            # on the true surface (the true rig: no calibration error)
            truth = world_runtime(str(scan_world))
            d = truth.distance_mm(truth.T_world_left.apply(p.astype(float)))
            assert np.median(np.abs(d)) < 0.05
            # each point's deviation from the scan: its distance off the true plane
            pts = [q for q in c.get("/api/points").json() if q["status"] == "ok"]
            dev = [q["dev_scan_mm"] for q in pts]
            assert dev == pytest.approx(OFFSETS_MM, abs=0.03), pts
            assert all(q["dev_scan_id"] == 2 for q in pts)
            assert c.get("/api/scans/1/cloud").status_code == 409  # cancelled: no cloud
            assert c.get("/api/scans/9").status_code == 404
            # the live view is back and presses too
            seq = op.wait_live(0, 5.0).seq
            assert op.wait_live(seq, 30.0) is not None
            assert c.post("/api/press").status_code == 200
    finally:
        op.close()
    # served again on the same session: the earlier scans listed, a new one is the third
    scans = Scans(tmp_path / "session", probe_files[0], CameraSpec("sim", world=str(scan_world)),
                  ProjectorSpec("sim", world=str(scan_world)))  # fmt: skip
    assert [(j["id"], j["status"]) for j in scans.list()] == [(1, "incomplete"), (2, "done")]
    assert len(scans.cloud(2)) == job["n_points"]
    assert scans.new_job().folder == runs / "003"
