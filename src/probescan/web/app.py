"""The operator's page: a FastAPI app over :class:`probescan.app.operator.Operator`.

REST (described at ``/openapi.json``):

======================================  ================================================
``GET /api/state``                      session, counts, the last press, live health
``GET /api/calibration``                the rig and probe files in use, with warnings
``POST /api/press``                     a press: accepted (the point, its std) or why not
``GET /api/points``                     every probed point, ``deleted`` flagged
``POST /api/points/{id}/delete``        journalled; the point stays in the session
``POST /api/points/{id}/restore``       journalled
``POST /api/undo``                      the inverse of the latest delete or restore
``GET /api/edits``                      the journalled deletes and restores
``GET /api/plan``                       with a plan: each feature's points, live fit, form
``POST /api/check/sphere``              a reference sphere's diameter and form, checked
``GET /api/export.csv``, ``.ply``       the points not deleted
``GET /api/live/{camera}.jpg``          the newest live image of ``left`` or ``right``
``POST /api/scans``                     start a scan (with ``--projector``)
``GET /api/scans``, ``/api/scans/{id}``  the session's scans, their progress
``POST /api/scans/{id}/cancel``         stop a running scan at its next step
``GET /api/scans/{id}/cloud``           a done scan's cloud, decimated: float32 x y z
``WS /ws/live``                         one JSON message per live frame
======================================  ================================================

Bad requests get a 4xx with ``{"detail": ...}``: 404 no such route, point or camera, 405
wrong method, 409 a point already in the state asked, or nothing to undo, 422 a
malformed value, 401 a missing or wrong token, 403 a request from another origin's page,
400 a ``Host`` that is not the served address's, 503 a device failing. The page's files
are served from a fixed table read at start: no path sent by a client reaches the file
system. Served on an address other than the loopback, every request needs the token
(``Authorization: Bearer TOKEN``, or ``?token=TOKEN`` for the page and the WebSocket).
"""

from __future__ import annotations

import base64
import hmac
from collections.abc import Sequence
from importlib import resources
from typing import Annotated
from urllib.parse import urlsplit

from fastapi import FastAPI, HTTPException, Path, Request, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import HTMLResponse, JSONResponse, Response
from pydantic import BaseModel, Field
from starlette.middleware.trustedhost import TrustedHostMiddleware

from probescan.app.operator import LiveFrame, Operator
from probescan.app.operator_scan import Scans
from probescan.errors import HardwareError, InputError, ProbescanError

STATIC_FILES = {
    "operator.js": "text/javascript",
    "operator.css": "text/css",
}
"""The page's files (``probescan/web/static``) and their media types; ``operator.js`` is
the bundle built from ``web-frontend/`` (``make web``)."""

IDLE_S = 0.5
"""Without a new live frame for this long (a scan has the cameras), the WebSocket sends
the status alone (the scan's progress)."""

MISSING_BUNDLE = "document.body.prepend(\"the page's bundle is not built: run 'make web'\");"

PointId = Annotated[int, Path(ge=1, le=2**62, description="a point's id in the session")]
ScanId = Annotated[int, Path(ge=1, le=2**62, description="a scan's number in the session")]


class SphereCheck(BaseModel):
    """A reference sphere's nominal diameter and how many of the last points probed it."""

    diameter_mm: float = Field(gt=0, le=1e4, allow_inf_nan=False)
    n_points: int = Field(8, ge=5, le=1000)


class EditBody(BaseModel):
    """Why a point is deleted or restored (optional)."""

    note: str = Field("", max_length=500)


def create_app(
    operator: Operator, *, token: str | None = None, hosts: Sequence[str] | None = None
) -> FastAPI:
    """The operator's app over a started :class:`Operator`.

    Parameters
    ----------
    operator : Operator
    token : str, optional
        When given, every request must carry it (served beyond the loopback).
    hosts : sequence of str, optional
        The only ``Host`` headers answered (400 otherwise): the served address's names, so
        that a web site whose name is made to resolve to 127.0.0.1 gets nothing.

    A request sent by a page of another origin (its ``Origin`` header naming another
    host than its ``Host``) is refused (403): another site open in the operator's browser
    cannot press, delete or read the live view.
    """
    app = FastAPI(
        title="probescan operator",
        description="Live view, presses and the session's probed points.",
        version="1",
        docs_url=None,  # FastAPI's API browsers load their scripts from a CDN
        redoc_url=None,
    )
    if hosts is not None:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=list(hosts))
    static = _static_files()

    def same_origin(headers) -> bool:
        origin = headers.get("origin")
        return origin is None or urlsplit(origin).netloc == headers.get("host", "")

    def authorised(headers, query) -> bool:
        if token is None:
            return True
        given = query.get("token") or ""
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            given = auth[7:].strip()
        return hmac.compare_digest(given.encode(), token.encode())

    @app.middleware("http")
    async def check_token(request: Request, call_next):
        if not same_origin(request.headers):
            return JSONResponse({"detail": "a request from a page of another origin"},
                                status_code=403)  # fmt: skip
        if not authorised(request.headers, request.query_params):
            return JSONResponse({"detail": "a token is needed (Authorization: Bearer TOKEN "
                                 "or ?token=TOKEN)"}, status_code=401)  # fmt: skip
        return await call_next(request)

    @app.exception_handler(ProbescanError)
    async def probescan_error(request: Request, exc: ProbescanError):
        status = 503 if isinstance(exc, HardwareError) else 409
        if isinstance(exc, InputError) and ("no such point" in str(exc)
                                            or "no such scan" in str(exc)):  # fmt: skip
            status = 404
        return JSONResponse({"detail": str(exc)}, status_code=status)

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def index() -> HTMLResponse:
        return HTMLResponse(static["index.html"][0])

    @app.get("/static/{name}", include_in_schema=False)
    def static_file(name: str) -> Response:
        if name not in STATIC_FILES:
            raise HTTPException(404, f"no file {name!r} here")
        data, media = static[name]
        return Response(data, media_type=media)

    @app.get("/api/state")
    def state() -> dict:
        """The session, the counts of points, the last press, the live view's health, the
        press's std limit and the rig calibration's std (shared by every point)."""
        return operator.state()

    @app.get("/api/calibration")
    def calibration() -> dict:
        """The rig and probe files in use: paths, hashes, dates, figures, warnings."""
        return operator.calibration()

    @app.post("/api/press")
    def press() -> dict:
        """A press: the pair of this moment measured, stored and journalled; ``status``
        ok (the point with its predicted stds: total, the press's own, the rig's part),
        rejected (the tip, and the limit that
        failed) or failed (no tip, and why): take it again."""
        return operator.press(source="page")

    @app.get("/api/points")
    def points() -> list[dict]:
        """Every probed point of the session, in order, ``deleted`` flagged, each with its
        predicted stds: ``std_mm`` (total), ``std_press_mm`` (the press's own, what the
        limit holds), ``std_rig_mm`` (the rig calibration's part, shared by every point)."""
        return operator.points()

    @app.post("/api/points/{point_id}/delete")
    def delete(point_id: PointId, body: EditBody | None = None) -> dict:
        """Mark a point deleted: journalled, the point stays in the session."""
        return operator.delete(point_id, (body or EditBody()).note)

    @app.post("/api/points/{point_id}/restore")
    def restore(point_id: PointId, body: EditBody | None = None) -> dict:
        """Restore a deleted point (journalled)."""
        return operator.restore(point_id, (body or EditBody()).note)

    @app.post("/api/undo")
    def undo() -> dict:
        """Undo the latest delete or restore (journalled as its inverse)."""
        return operator.undo()

    @app.get("/api/edits")
    def edits() -> list[dict]:
        """The journalled deletes and restores, oldest first."""
        return operator.edits()

    @app.get("/api/plan")
    def plan() -> dict:
        """With a plan: each feature's points so far and needed, its live fit and form
        error, the feature being probed (``current``). 404 when served without a plan."""
        progress = operator.plan_progress()
        if progress is None:
            raise HTTPException(404, "served without a plan (probescan serve --plan plan.yaml)")
        return progress

    @app.post("/api/check/sphere")
    def sphere_check(body: SphereCheck) -> dict:
        """The calibration's quick check: the last ``n_points`` accepted points fitted as
        the reference sphere, its diameter against ``diameter_mm`` (error, predicted std,
        form). 409 with fewer points than asked or no fit."""
        return operator.sphere_check(body.diameter_mm, body.n_points)

    @app.get("/api/export.csv", response_class=Response)
    def export_csv() -> Response:
        """The points not deleted as CSV (with ``std_mm``, ``std_press_mm``, ``std_rig_mm``)."""
        data = operator.export_csv()
        return Response(data, media_type="text/csv", headers=_attachment("points.csv"))

    @app.get("/api/export.ply", response_class=Response)
    def export_ply() -> Response:
        """The points not deleted as PLY (ASCII: x y z std_mm std_press_mm)."""
        data = operator.export_ply()
        return Response(data, media_type="application/octet-stream",
                        headers=_attachment("points.ply"))  # fmt: skip

    @app.get("/api/live/{camera}.jpg", response_class=Response)
    def live_image(camera: str) -> Response:
        """The newest live image of ``left`` or ``right``, faces drawn."""
        if camera not in ("left", "right"):
            raise HTTPException(404, f"no camera {camera!r}: left or right")
        data = operator.live_image(camera)
        if data is None:
            raise HTTPException(503, operator.live_error or "no live frame yet")
        return Response(data, media_type="image/jpeg")

    def scans_of() -> Scans:
        if operator.scans is None:
            raise HTTPException(404, "served without a projector (probescan serve "
                                "--projector SPEC)")  # fmt: skip
        return operator.scans

    @app.post("/api/scans")
    def start_scan() -> dict:
        """Start a scan (the scan of ``probescan scan``, into the session's
        ``scan_runs/NNN``); the live view and presses pause while it has the cameras.
        409 while one is running; 404 served without a projector."""
        scans_of()
        return operator.start_scan()

    @app.get("/api/scans")
    def scans() -> list[dict]:
        """The session's scans, oldest first: status, step and progress, points."""
        return scans_of().list()

    @app.get("/api/scans/{scan_id}")
    def scan(scan_id: ScanId) -> dict:
        """One scan: ``status`` (running, done, failed, cancelled, incomplete), ``step``,
        ``done`` of ``total``, ``error``, ``n_points``."""
        return scans_of().get(scan_id)

    @app.post("/api/scans/{scan_id}/cancel")
    def cancel_scan(scan_id: ScanId) -> dict:
        """Stop a running scan at its next step (the images it wrote stay)."""
        return scans_of().cancel(scan_id)

    @app.get("/api/scans/{scan_id}/cloud", response_class=Response)
    def scan_cloud(scan_id: ScanId) -> Response:
        """A done scan's cloud for the 3-D view: an evenly spaced sample of its points
        (``MAX_VIEW_POINTS`` at most), as little-endian float32 x y z (mm, the rig's
        world); the header ``X-Points`` counts them. 409 not done."""
        p = scans_of().view_cloud(scan_id)
        return Response(p.tobytes(), media_type="application/octet-stream",
                        headers={"X-Points": str(len(p))})  # fmt: skip

    @app.websocket("/ws/live")
    async def live(ws: WebSocket) -> None:
        if not (same_origin(ws.headers) and authorised(ws.headers, ws.query_params)):
            await ws.close(code=1008)
            return
        await ws.accept()
        seq = 0
        try:
            while True:
                frame = await run_in_threadpool(operator.wait_live, seq, IDLE_S)
                if frame is None:
                    await ws.send_json({"type": "idle", **_status(operator)})
                    continue
                seq = frame.seq
                await ws.send_json(_message(frame, operator))
        except (WebSocketDisconnect, RuntimeError):
            return

    return app


def _attachment(name: str) -> dict[str, str]:
    return {"Content-Disposition": f'attachment; filename="{name}"'}


def _status(operator: Operator) -> dict:
    return {"version": operator.version, "live_error": operator.live_error,
            "rate_hz": operator.live_rate_hz(), "scan": operator.scan_status()}  # fmt: skip


def _message(frame: LiveFrame, operator: Operator) -> dict:
    return {
        "type": "live",
        "seq": frame.seq,
        "time_s": frame.time_s,
        "faces": frame.faces,
        "pose": frame.pose,
        "compute_s": frame.compute_s,
        "left": base64.b64encode(frame.jpeg["left"]).decode("ascii"),
        "right": base64.b64encode(frame.jpeg["right"]).decode("ascii"),
        **_status(operator),
    }


def _static_files() -> dict[str, tuple[bytes, str]]:
    """The page's files, read once (the bundle may be missing: a note in its place)."""
    folder = resources.files("probescan.web") / "static"
    out = {"index.html": ((folder / "index.html").read_bytes(), "text/html")}
    for name, media in STATIC_FILES.items():
        f = folder / name
        out[name] = (f.read_bytes() if f.is_file() else MISSING_BUNDLE.encode(), media)
    return out
