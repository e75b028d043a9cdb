"""The operator page's REST API and WebSocket on the virtual devices (FastAPI's TestClient)."""

from __future__ import annotations

import csv
import io
import json
import os
import re
import sqlite3
from urllib.parse import quote

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from probescan.app.operator import MAX_TIP_STD_MM, Operator, OperatorConfig, calibration_info
from probescan.app.probe_session import CameraSpec, TriggerSpec, sim_probe_views
from probescan.web.app import create_app


def _operator(tmp_path, probe_files, **kw) -> Operator:
    rig_json, probe_json = probe_files
    config = OperatorConfig(tmp_path / "session", rig_json, probe_json, CameraSpec("sim"),
                            TriggerSpec("sim"), **kw)  # fmt: skip
    op = Operator(config)
    op.start()
    # the first live frame (before it, the live image is a 503: nothing to show yet)
    assert op.wait_live(0, 120.0) is not None, op.live_error
    return op


@pytest.fixture
def client(tmp_path, probe_files):
    op = _operator(tmp_path, probe_files)
    try:
        with TestClient(create_app(op)) as c:
            yield c
    finally:
        op.close()


@pytest.fixture(scope="module")
def refusing_client(tmp_path_factory, probe_files):
    """One server for the table of bad requests: each is refused, none changes its state."""
    op = _operator(tmp_path_factory.mktemp("refusing"), probe_files)
    try:
        with TestClient(create_app(op)) as c:
            yield c
    finally:
        op.close()


def _nearest_truth(p_mm) -> float:
    return min(float(np.linalg.norm(np.asarray(p_mm) - v[2])) for v in sim_probe_views())


def test_a_press_is_accepted_with_its_predicted_uncertainty(client, tmp_path):
    r = client.post("/api/press")
    assert r.status_code == 200
    out = r.json()
    assert out["status"] == "ok" and out["reason"] == "" and out["point_id"] == 1
    # the true tip of the pose the cameras showed is within the predicted uncertainty
    assert _nearest_truth(out["p_mm"]) < 4 * out["std_mm"] + 0.01
    assert 0 < out["std_mm"] < 0.1 and np.allclose(np.trace(out["cov_mm2"]), out["std_mm"] ** 2)
    # its two parts: the press's own, under the limit, and the rig calibration's (the test
    # rig's covariance: larger, as on a calibrated rig), adding in squares to the total
    limit = MAX_TIP_STD_MM
    assert 0 < out["std_press_mm"] < limit < out["std_mm"] and out["std_rig_mm"] > limit
    assert out["std_press_mm"] ** 2 + out["std_rig_mm"] ** 2 == pytest.approx(out["std_mm"] ** 2)
    (p,) = client.get("/api/points").json()
    assert p["id"] == 1 and p["status"] == "ok" and not p["deleted"]
    assert p["p_mm"] == pytest.approx(out["p_mm"], abs=1e-9)
    for k in ("std_mm", "std_press_mm", "std_rig_mm"):
        assert p[k] == pytest.approx(out[k], abs=1e-12), k
    state = client.get("/api/state").json()
    assert state["n_points"] == 1 and state["last_press"]["point_id"] == 1
    # the session's one figure for the rig's part, and the limit the press's part is held to
    assert state["rig_std_mm"] == pytest.approx(out["std_rig_mm"], abs=1e-12)
    assert state["max_tip_std_mm"] == limit
    assert client.get("/api/calibration").json()["rig"]["has_covariance"]
    # journalled as probescan probe does: the frames, the outcome, the calibrations
    conn = sqlite3.connect(f"file:{tmp_path / 'session' / 'journal.sqlite'}?mode=ro", uri=True)
    meta = conn.execute("SELECT meta FROM acquisition WHERE id = 1").fetchone()[0]
    n_frames = conn.execute("SELECT COUNT(*) FROM frame WHERE acquisition_id = 1").fetchone()[0]
    n_cals = conn.execute("SELECT COUNT(*) FROM acquisition_calibration").fetchone()[0]
    point_meta = conn.execute("SELECT meta FROM point WHERE id = 1").fetchone()[0]
    conn.close()
    assert '"measurement_status": "ok"' in meta and n_frames == 2 and n_cals == 2
    point_meta = json.loads(point_meta)
    assert point_meta["std_press_mm"] == pytest.approx(out["std_press_mm"], abs=1e-12)
    # with its sensitivities to the errors it shares (the faces' tip calibrations, the rig)
    sources = {re.sub(r"#\d+", "", k) for k in point_meta["shared_errors"]}
    assert {"rig", *(f"tip:face{f}" for f in out["faces"])} <= sources


def test_a_press_beyond_the_limits_is_rejected_with_its_reason(tmp_path, probe_files):
    op = _operator(tmp_path, probe_files, max_tip_std_mm=1e-6)
    try:
        with TestClient(create_app(op)) as c:
            out = c.post("/api/press").json()
            assert out["status"] == "rejected"
            assert "std" in out["reason"] and "0.1 mm" not in out["reason"]
            (p,) = c.get("/api/points").json()  # journalled all the same, as rejected
            assert p["status"] == "rejected" and p["reason"] == out["reason"]
            assert c.get("/api/state").json()["last_press"]["status"] == "rejected"
    finally:
        op.close()


def test_delete_restore_and_undo_are_journalled_and_nothing_is_lost(client, tmp_path):
    for _ in range(2):
        assert client.post("/api/press").json()["status"] == "ok"
    assert client.post("/api/points/1/delete", json={"note": "slipped"}).status_code == 200
    pts = {p["id"]: p for p in client.get("/api/points").json()}
    assert pts[1]["deleted"] and not pts[2]["deleted"]
    rows = list(csv.DictReader(io.StringIO(client.get("/api/export.csv").text)))
    assert [r["point_id"] for r in rows] == ["2"]
    assert client.post("/api/points/1/delete").status_code == 409  # deleted already
    assert client.post("/api/points/2/restore").status_code == 409  # not deleted
    assert client.post("/api/undo").json()["action"] == "restore"
    assert not any(p["deleted"] for p in client.get("/api/points").json())
    assert client.post("/api/undo").json()["action"] == "delete"  # undo of the undo
    assert client.post("/api/points/1/restore").json()["action"] == "restore"
    edits = client.get("/api/edits").json()
    assert [(e["point_id"], e["action"]) for e in edits] == [
        (1, "delete"), (1, "restore"), (1, "delete"), (1, "restore")]  # fmt: skip
    assert edits[0]["note"] == "slipped"
    conn = sqlite3.connect(f"file:{tmp_path / 'session' / 'journal.sqlite'}?mode=ro", uri=True)
    assert conn.execute("SELECT COUNT(*) FROM point").fetchone()[0] == 2  # rows never removed
    assert conn.execute("SELECT COUNT(*) FROM point_edit").fetchone()[0] == 4
    conn.close()


def test_exports_hold_the_points_not_deleted(client):
    presses = [client.post("/api/press").json() for _ in range(3)]
    client.post("/api/points/2/delete")
    text = client.get("/api/export.csv").text
    # the columns users' scripts read stay where they were; the stds' parts come after
    assert text.splitlines()[0].split(",") == [
        "point_id", "acquisition_id", "time_utc", "x_mm", "y_mm", "z_mm", "std_mm", "status",
        "reason", "faces", "std_press_mm", "std_rig_mm"]  # fmt: skip
    rows = list(csv.DictReader(io.StringIO(text)))
    kept = [p for p in presses if p["point_id"] != 2]
    assert [int(r["point_id"]) for r in rows] == [p["point_id"] for p in kept]
    for r, p in zip(rows, kept, strict=True):
        assert [float(r[k]) for k in ("x_mm", "y_mm", "z_mm")] == pytest.approx(p["p_mm"], abs=1e-5)
        for k in ("std_mm", "std_press_mm", "std_rig_mm"):
            assert float(r[k]) == pytest.approx(p[k], abs=1e-5), k
        assert float(r["std_press_mm"]) < MAX_TIP_STD_MM < float(r["std_mm"])
    ply = client.get("/api/export.ply")
    assert ply.status_code == 200
    head, _, body = ply.text.partition("end_header\n")
    assert "element vertex 2" in head and head.endswith("std_mm\nproperty double std_press_mm\n")
    values = np.array([[float(v) for v in line.split()] for line in body.splitlines()])
    assert values[:, :3] == pytest.approx(np.array([p["p_mm"] for p in kept]), abs=1e-5)
    assert values[:, 4] == pytest.approx([p["std_press_mm"] for p in kept], abs=1e-5)


@pytest.mark.parametrize(
    "method,path,body,status",
    [
        ("post", "/api/points/abc/delete", None, 422),
        ("post", "/api/points/0/delete", None, 422),
        ("post", "/api/points/-3/restore", None, 422),
        ("post", f"/api/points/{2**70}/delete", None, 422),
        ("post", "/api/points/7/delete", None, 404),  # no such point
        ("post", "/api/points/1/delete", {"note": "x" * 501}, 422),
        ("post", "/api/points/1/delete", {"note": 3}, 422),
        ("post", "/api/undo", None, 409),  # nothing to undo
        ("get", "/api/press", None, 405),
        ("delete", "/api/points", None, 405),
        ("get", "/api/nothing", None, 404),
        ("get", "/static/..%2F..%2F..%2Fetc%2Fpasswd", None, 404),
        ("get", "/static/index.html", None, 404),  # only the page's listed files
        ("get", "/api/live/middle.jpg", None, 404),
        ("post", "/api/scans", None, 404),  # served without a projector
        ("get", "/api/scans/1/cloud", None, 404),
        ("get", "/api/scans/0", None, 422),
    ],
)
def test_bad_requests_get_a_clear_4xx(refusing_client, method, path, body, status):
    r = refusing_client.request(method.upper(), path, json=body)
    assert r.status_code == status, r.text
    assert "detail" in r.json()


def test_another_origin_and_another_host_are_refused(client, tmp_path, probe_files):
    evil = {"Origin": "http://evil.example"}
    assert client.post("/api/press", headers=evil).status_code == 403
    assert client.get("/api/points", headers=evil).status_code == 403
    with pytest.raises(Exception):  # noqa: B017 (closed by the server: 1008)
        with client.websocket_connect("/ws/live", headers=evil) as ws:
            ws.receive_json()
    assert client.get("/api/points", headers={"Origin": "http://testserver"}).status_code == 200
    assert client.get("/api/points").json() == []  # the refused press pressed nothing
    op = _operator(tmp_path / "h", probe_files)
    try:
        with TestClient(create_app(op, hosts=["127.0.0.1"]), base_url="http://127.0.0.1") as c:
            assert c.get("/api/state").status_code == 200
            assert c.get("/api/state", headers={"Host": "rebound.example"}).status_code == 400
    finally:
        op.close()


def test_a_body_that_is_not_json_is_a_422(client):
    r = client.post("/api/points/1/delete", content=b"{not json",
                    headers={"content-type": "application/json"})  # fmt: skip
    assert r.status_code == 422


_JSONISH = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=30),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=5), c, max_size=3),
    max_leaves=8,
)
_ROUTES = ["/api/state", "/api/calibration", "/api/press", "/api/points",
           "/api/points/{point_id}/delete", "/api/points/{point_id}/restore", "/api/undo",
           "/api/edits", "/api/plan", "/api/export.csv", "/api/export.ply",
           "/api/live/{camera}.jpg", "/api/check/sphere", "/static/{name}", "/openapi.json",
           "/api/scans", "/api/scans/{scan_id}", "/api/scans/{scan_id}/cancel",
           "/api/scans/{scan_id}/cloud", "/"]  # fmt: skip


@settings(max_examples=100, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])  # fmt: skip
@given(
    route=st.sampled_from(_ROUTES),
    segment=st.one_of(st.text(min_size=1, max_size=40), st.integers().map(str),
                      st.sampled_from(["1", "left", "operator.js", "..", "%00"])),
    method=st.sampled_from(["GET", "POST", "PUT", "DELETE", "PATCH"]),
    query=st.dictionaries(st.text(min_size=1, max_size=8), st.text(max_size=20), max_size=3),
    body=st.one_of(st.none(), _JSONISH, st.binary(max_size=64)),
)  # fmt: skip
def test_any_request_is_answered_without_a_server_error(client, route, segment, method,
                                                        query, body):  # fmt: skip
    """Every route, with any segment where it takes one, any method, query and body (JSON,
    NaN and Infinity included as Python writes them, or bytes): never a 5xx."""
    path = re.sub(r"\{[a-z_]+\}", quote(segment, safe=""), route)
    content = body if isinstance(body, bytes) else b"" if body is None else json.dumps(body)
    r = client.request(method, path, params=query, content=content,
                       headers={"content-type": "application/json"})  # fmt: skip
    assert r.status_code < 500, (method, path, r.status_code, r.text)


def test_the_openapi_description_lists_the_api(client):
    spec = client.get("/openapi.json").json()
    for path in ("/api/press", "/api/points", "/api/points/{point_id}/delete",
                 "/api/undo", "/api/export.csv", "/api/calibration"):  # fmt: skip
        assert path in spec["paths"], path


def test_the_live_websocket_shows_both_cameras_with_the_faces(client):
    with client.websocket_connect("/ws/live") as ws:
        msg = {"type": "idle"}
        while msg["type"] != "live" or msg["pose"]["status"] == "waiting":
            msg = ws.receive_json()
    import base64

    for side in ("left", "right"):
        img = cv2.imdecode(np.frombuffer(base64.b64decode(msg[side]), np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (600, 800, 3)  # 1600x1200 shrunk to the display width
    seen = {(f["camera"], f["face_id"]) for f in msg["faces"] if f["accepted"]}
    assert {c for c, _ in seen} == {"left", "right"}
    assert msg["pose"]["status"] == "ok" and set(msg["pose"]["faces"]) <= {f for _, f in seen}
    # the image endpoint serves the same live view
    r = client.get("/api/live/left.jpg")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"


def test_the_calibration_in_use_and_its_warning(tmp_path, probe_files):
    rig_json, probe_json = probe_files
    c = _calibration(tmp_path, probe_files)
    assert c["warnings"] == [] and c["rig"]["baseline_mm"] == pytest.approx(300, abs=1)
    assert c["probe"]["faces"] == [1, 2, 3, 4, 5, 6, 7]
    old = tmp_path / "old-probe.json"
    old.write_bytes(probe_json.read_bytes())
    t = os.stat(rig_json).st_mtime - 86400
    os.utime(old, (t, t))
    c = _calibration(tmp_path / "b", (rig_json, old))
    (w,) = c["warnings"]
    assert "predates the rig's" in w


def test_a_rig_without_its_calibration_covariance_is_said_to_leave_the_rigs_part_out(
    tmp_path, probe_files
):
    from probescan.io.rig import save_rig
    from probescan.sim.rig import paper_rig

    rig_json, probe_json = probe_files
    assert calibration_info(rig_json, probe_json)["rig"]["has_covariance"]
    bare = tmp_path / "rig.json"
    save_rig(bare, paper_rig().stereo)
    assert not calibration_info(bare, probe_json)["rig"]["has_covariance"]


def _calibration(tmp_path, files) -> dict:
    op = _operator(tmp_path, files)
    try:
        with TestClient(create_app(op)) as c:
            return c.get("/api/calibration").json()
    finally:
        op.close()


def test_with_a_token_every_request_needs_it(tmp_path, probe_files):
    op = _operator(tmp_path, probe_files)
    try:
        with TestClient(create_app(op, token="s3cret")) as c:
            assert c.get("/api/state").status_code == 401
            assert c.get("/api/state?token=wrong").status_code == 401
            assert c.get("/", headers={"Authorization": "Bearer nope"}).status_code == 401
            assert c.get("/api/state?token=s3cret").status_code == 200
            auth = {"Authorization": "Bearer s3cret"}
            assert c.get("/api/state", headers=auth).status_code == 200
            with pytest.raises(Exception):  # noqa: B017 (the server closes it: 1008)
                with c.websocket_connect("/ws/live") as ws:
                    ws.receive_json()
            with c.websocket_connect("/ws/live?token=s3cret") as ws:
                assert ws.receive_json()["type"] in ("live", "idle")
    finally:
        op.close()


def test_the_page_and_its_files_are_served(client):
    page = client.get("/")
    assert page.status_code == 200 and 'id="press"' in page.text
    assert client.get("/static/operator.css").headers["content-type"].startswith("text/css")
    assert client.get("/static/operator.js").status_code == 200


def test_with_a_plan_the_feature_being_probed_and_its_live_fit(tmp_path, probe_files):
    plan = tmp_path / "plan.yaml"
    plan.write_text("features:\n"
                    "  - {name: A, kind: plane, points: [1, 2, 3, 4], tip_radius_mm: 0}\n"
                    "  - {name: B, kind: sphere, points: [5, 6, 7, 8, 9], tip_radius_mm: 0}\n")
    op = _operator(tmp_path, probe_files, plan_yaml=plan)
    try:
        with TestClient(create_app(op)) as c:
            start = c.get("/api/plan").json()
            assert start["current"] == "A" and start["features"][0]["n_needed"] == 4
            acq = c.post("/api/press").json()["acquisition_id"]
            a = c.get("/api/plan").json()["features"][0]
            assert a["n_points"] == 1 and a["fit"] is None and "4 points" in a["fit_error"]
            # exact points on the plane z = 700 mm and on a 10 mm sphere, journalled as tips
            plane = [(0, 0, 700), (30, 0, 700), (0, 30, 700), (20, 25, 700)]
            centre = np.array([5.0, -3.0, 650.0])
            dirs = np.array([(1, 0, 0), (0, 1, 0), (0, 0, -1), (-0.6, -0.8, 0), (0, -0.6, 0.8)])
            for p in plane + [tuple(centre + 10 * d) for d in dirs]:
                op.session.add_point(acq, p, meta={"status": "ok", "std_mm": 0.01})
            # the press's point deleted: the plane's four exact points are dealt to A
            c.post("/api/points/1/delete")
            progress = c.get("/api/plan").json()
            a, b = progress["features"]
            assert a["point_ids"] == [2, 3, 4, 5] and b["point_ids"] == [6, 7, 8, 9, 10]
            assert a["fit"]["form_mm"] == pytest.approx(0, abs=1e-9)
            assert b["fit"]["radius_mm"] == pytest.approx(10, abs=1e-9)
            assert b["fit"]["form_mm"] == pytest.approx(0, abs=1e-9)
            # what the 3-D view draws them from: the plane's normal, the sphere's centre
            ga, gb = a["fit"]["geometry"], b["fit"]["geometry"]
            assert abs(ga["normal"][2]) == pytest.approx(1, abs=1e-9)
            assert gb["centre"] == pytest.approx(centre, abs=1e-9)
            assert gb["radius_mm"] == pytest.approx(10, abs=1e-9)
            assert b["fit"]["residuals_mm"] == pytest.approx([0] * 5, abs=1e-9)
            assert np.array(a["fit"]["contact_mm"]) == pytest.approx(np.array(plane), abs=1e-9)
            assert progress["current"] is None  # complete
            c.post("/api/undo")  # point 1 back: A's first again, off its plane
            a, b = c.get("/api/plan").json()["features"]
            assert a["point_ids"] == [1, 2, 3, 4] and b["point_ids"] == [5, 6, 7, 8, 9]
            assert a["fit"]["form_mm"] > 1.0
    finally:
        op.close()


def test_without_a_plan_the_plan_is_a_404(client):
    assert client.get("/api/plan").status_code == 404


def test_the_sphere_check_compares_a_reference_sphere_with_its_diameter(tmp_path, probe_files):
    op = _operator(tmp_path, probe_files)
    try:
        with TestClient(create_app(op)) as c:
            body = {"diameter_mm": 25.0, "n_points": 6}
            assert c.post("/api/check/sphere", json=body).status_code == 409  # no points
            acq = c.post("/api/press").json()["acquisition_id"]
            # six tips on a 12.5 mm radius sphere (a sharp tip: the contact points)
            centre = np.array([10.0, 20.0, 600.0])
            dirs = np.array([(1, 0, 0), (0, 1, 0), (0, 0, -1), (-1, 0, 0), (0, -1, 0),
                             (0.6, 0, -0.8)])  # fmt: skip
            cov = np.eye(3) * 1e-4
            for d in dirs:
                op.session.add_point(acq, centre + 12.5 * d, cov_mm2=cov,
                                     meta={"status": "ok", "std_mm": 0.017})  # fmt: skip
            out = c.post("/api/check/sphere", json=body).json()
            assert out["point_ids"] == [2, 3, 4, 5, 6, 7]
            assert out["diameter_mm"] == pytest.approx(25.0, abs=1e-9)
            assert abs(out["error_mm"]) < 1e-9 and out["form_mm"] == pytest.approx(0, abs=1e-9)
            assert 0 < out["diameter_std_mm"] < 0.1 and out["within_3_std"]
            off = c.post("/api/check/sphere", json={"diameter_mm": 26.0, "n_points": 6}).json()
            assert off["error_mm"] == pytest.approx(-1.0, abs=1e-9) and not off["within_3_std"]
            for bad in ({"diameter_mm": -1}, {"diameter_mm": 25, "n_points": 2}, {}):
                assert c.post("/api/check/sphere", json=bad).status_code == 422
    finally:
        op.close()
