"""The operator's service behind the web page: live view, presses, the session's points.

One :class:`Operator` holds the devices and the session for as long as the page is served:

- the **live view**: one thread takes each new pair from the cameras and draws on both
  images, shrunk to the display width, the faces of the newest detection (green
  accepted, red rejected, face ids); each :class:`LiveFrame` is JPEG-encoded once for
  every viewer. A second thread has a process of its own detect the flag's faces in the
  newest pair at full resolution and fit the tip as a press would (the pose's quality:
  would a press now be accepted, and why not), as fast as it can: the images keep the
  cameras' rate and the faces drawn are at most one detection old (each frame says how
  old);
- a **press** (the page's button, or the trigger named on the command line): the pair of
  the press's moment, measured, stored and journalled as ``probescan probe`` does (the
  frames, the outcome in the acquisition's meta, the tip with its covariance as a point);
- the **points**: a table of the session's probed points, delete, restore and undo
  journalled (:mod:`probescan.session.edits`: nothing is ever lost), CSV and PLY export of
  the points not deleted;
- with a **plan**: which feature is being probed, its points so far and needed, its live
  fit and form error; the next feature once it is complete;
- the **calibration in use**: the rig and probe files, their figures and dates, with a
  warning when the probe's calibration predates the rig's;
- with a projector, **scans** (:mod:`probescan.app.operator_scan`): the scan of
  ``probescan scan`` into a folder of the session, the live view paused while it holds the
  cameras; the probed points' deviations from the newest scan's surface.
"""

from __future__ import annotations

import csv
import hashlib
import io
import multiprocessing
import os
import threading
import time
from collections import deque
from concurrent.futures import CancelledError, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path

import cv2
import numpy as np

from probescan.app.inspect import read_plan
from probescan.app.operator_scan import Scans
from probescan.app.point_stds import largest_rig_std_mm, point_stds
from probescan.app.probe_session import (
    TipMeasurer,
    journal_tip,
    load_measurer,
    open_cameras,
    open_trigger,
)
from probescan.camera.grey import to_grey
from probescan.devices.spec import CameraSpec, ProjectorSpec, TriggerSpec
from probescan.errors import InputError, ProbescanError
from probescan.flag.detect import detect_faces
from probescan.flag.overlay import overlay
from probescan.flag.records import FaceDetection
from probescan.flag.stereo import StereoDetector
from probescan.hardware.camera import StereoCapture, StereoFrame
from probescan.hardware.trigger import TriggerSource
from probescan.inspection.cloud_deviation import deviations_from_cloud
from probescan.inspection.features import fit_feature
from probescan.inspection.plan import Plan
from probescan.io.probe import read_probe_calibration
from probescan.io.rig import read_rig
from probescan.io.rig_covariance import KEY as RIG_COVARIANCE_KEY
from probescan.probe.measure import MeasureLimits
from probescan.session.edits import deleted_point_ids, edit_point, point_edits, undo_last_edit
from probescan.session.journal import (
    PointRecord,
    RawFrame,
    Session,
    open_session,
    read_points,
)

DISPLAY_WIDTH_PX = 800
"""Width of the live images sent to the page (the display's, not the camera's)."""

JPEG_QUALITY = 80

LIVE_DETECTION_NICE = 5
"""The live detection process's niceness: on a busy machine the live images and the
presses get the CPU first, the faces drawn grow older instead."""

MAX_TIP_STD_MM = MeasureLimits().max_tip_std_mm

RATE_WINDOW = 20
"""Live frames the reported live rate is measured over."""

GEOMETRY_KEYS = ("centre", "point", "apex", "normal", "axis", "radius_mm", "half_angle_deg")
"""What the page draws a fitted feature from (``Feature.to_dict``'s keys)."""


@dataclass(frozen=True)
class OperatorConfig:
    """What ``probescan serve`` opens.

    Attributes
    ----------
    session_dir : Path
        Created, or reopened (recovered) to add to it.
    rig_json, probe_json : Path
        The calibrated rig and the tip calibration.
    cameras : CameraSpec
    trigger : TriggerSpec
        ``sim``: the page's press button is the virtual operator's (no presses of its
        own); ``keyboard`` or ``serial:PATH``: the real button, and the page's too.
    flag_json : Path, optional
        A measured flag model (default the nominal one).
    max_tip_std_mm : float
        A press whose own predicted 3-D std (``std_press_mm``: the rig calibration's part
        left out) is larger is rejected (the other limits:
        :class:`~probescan.probe.measure.MeasureLimits`' defaults).
    display_width_px : int
    plan_yaml : Path, optional
        An inspection plan (:func:`probescan.app.inspect.read_plan`): its features are
        probed in its order, each taking the next accepted points, as many as it lists.
    projector : ProjectorSpec, optional
        The projector of the page's scans (none: no scanning).
    scan_binning : float, optional
        The cameras' binning in scans (default: the virtual world's, else 1).
    """

    session_dir: Path
    rig_json: Path
    probe_json: Path
    cameras: CameraSpec
    trigger: TriggerSpec
    flag_json: Path | None = None
    max_tip_std_mm: float = MAX_TIP_STD_MM
    display_width_px: int = DISPLAY_WIDTH_PX
    plan_yaml: Path | None = None
    projector: ProjectorSpec | None = None
    scan_binning: float | None = None


@dataclass(frozen=True, eq=False)
class LiveFrame:
    """One frame of the live view.

    Attributes
    ----------
    seq : int
        1 for the first frame, +1 per frame.
    time_s : float
        The pair's time on the cameras' clock, s.
    jpeg : dict of str to bytes
        ``left`` and ``right``: the grey images at display size, JPEG (the page draws
        the faces over them).
    faces : list of dict
        Per face seen: ``face_id``, ``camera``, ``accepted``, ``reason``, ``quality``,
        and where to draw it in the display image (pixel-centre origin): ``q_px``, its
        chessboard corners (N, 2), and ``finder_px``, its finder markers O, X, Y (3, 2).
    pose : dict
        What a press would give on the newest pair detected: ``status`` (ok, rejected,
        failed; ``waiting`` before the first detection), ``reason``, when there is a
        tip its predicted 3-D stds (:func:`_tip_stds`), ``faces`` (used), ``detect_s``
        (the detection's and fit's seconds), ``age_s`` (this pair's time minus the
        detected pair's: the faces drawn are that old), ``pair_seq``.
    compute_s : float
        Seconds to shrink and encode this frame (the detection runs in its own process).
    images : dict of str to ndarray
        The display images (H, W) uint8, and ``detections`` the faces in their pixels:
        :meth:`Operator.live_image` draws them for ``/api/live/{camera}.jpg``.
    """

    seq: int
    time_s: float
    jpeg: dict[str, bytes]
    faces: list[dict]
    pose: dict
    compute_s: float
    images: dict[str, np.ndarray]
    detections: dict[str, list[FaceDetection]]


@dataclass(frozen=True, eq=False)
class _Detected:
    """The faces found in a live pair and what a press on it would give (:func:`_pose`)."""

    seq: int
    time_s: float
    found: tuple[list[FaceDetection], list[FaceDetection]]
    pose: dict
    compute_s: float


class _Recording:
    """A detector handed to :meth:`TipMeasurer.measure` that keeps what it found."""

    def __init__(self, detector: StereoDetector):
        self.detector = detector
        self.found: tuple[list[FaceDetection], list[FaceDetection]] = ([], [])

    def detect(self, left: np.ndarray, right: np.ndarray):
        self.found = self.detector.detect(left, right)
        return self.found


class _OneAfterTheOther:
    """Both images detected in this process, left then right."""

    def __init__(self, flag):
        self.flag = flag

    def detect(self, left: np.ndarray, right: np.ndarray):
        return detect_faces(left, self.flag), detect_faces(right, self.flag)


_live: dict = {}
"""The live detection process's measurer and detector (:func:`_init_live_process`)."""


def _init_live_process(probe_json, rig_json, flag_json, max_tip_std_mm: float) -> None:
    os.nice(LIVE_DETECTION_NICE)
    limits = MeasureLimits(max_tip_std_mm=max_tip_std_mm)
    _live["measurer"] = m = load_measurer(probe_json, rig_json, flag_json, limits=limits)
    # one process, one core: the other is left to drawing the live images and to presses
    _live["detector"] = _OneAfterTheOther(m.flag)


def _live_analyse(left: np.ndarray, right: np.ndarray):
    """In the live detection process: the faces in both images and the pose's summary."""
    return _analysed(_live["measurer"], _Recording(_live["detector"]), left, right)


def _analysed(measurer: TipMeasurer, recording: _Recording, left, right):
    outcome = measurer.measure(left, right, recording)
    return recording.found, _pose(outcome)


def _pose(outcome) -> dict:
    """What a press would give: ``status``, ``reason``, with a tip its stds
    (:func:`_tip_stds`) and ``faces`` (those used)."""
    pose = {"status": outcome.status, "reason": outcome.reason}
    m = outcome.measurement
    if m is not None:
        pose.update(_tip_stds(m), faces=[int(f) for f in m.face_ids])
    return pose


def _tip_stds(m) -> dict:
    """A tip's predicted 3-D stds, mm: ``std_mm`` (total), ``std_press_mm`` (the press's
    own, what ``max_tip_std_mm`` holds) and ``std_rig_mm`` (the rig calibration's part,
    shared by every press and the scan; 0 with a rig file without its covariance)."""
    return {"std_mm": float(m.std_mm), "std_press_mm": float(m.std_press_mm),
            "std_rig_mm": float(m.std_rig_mm)}  # fmt: skip


class Operator:
    """The devices, the measurer and the session of one serving of the operator's page.

    Parameters
    ----------
    config : OperatorConfig
    stereo : StereoCapture, optional
        Cameras to use instead of those of ``config.cameras`` (not opened).

    Raises
    ------
    InputError
        A calibration file missing or malformed, a tip calibration of another flag.
    HardwareError
        A camera cannot be opened, the session cannot be written or is in use.
    """

    def __init__(self, config: OperatorConfig, *, stereo: StereoCapture | None = None):
        self.config = config
        self.measurer: TipMeasurer = load_measurer(
            config.probe_json, config.rig_json, config.flag_json,
            limits=MeasureLimits(max_tip_std_mm=config.max_tip_std_mm),
        )  # fmt: skip
        self._calibration = calibration_info(config.rig_json, config.probe_json)
        self.plan: Plan | None = None if config.plan_yaml is None else read_plan(config.plan_yaml)
        if config.projector is not None and (config.projector.kind == "sim") != (
            config.cameras.kind == "sim"
        ):
            raise InputError("--projector", "the virtual cameras see only the virtual projector "
                             "(and real cameras a real one)")  # fmt: skip
        self.stereo = stereo if stereo is not None else open_cameras(config.cameras, probe=True)
        self._lock = threading.RLock()  # the detector, the session and the press counter
        self._live_cond = threading.Condition()
        self._live: LiveFrame | None = None
        self._published: deque[float] = deque(maxlen=RATE_WINDOW)
        self._detect_cond = threading.Condition()
        self._newest: tuple[int, StereoFrame] | None = None
        self._detected: _Detected | None = None
        self._detections: deque[float] = deque(maxlen=RATE_WINDOW)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._trigger: TriggerSource | None = None
        self._pool: ProcessPoolExecutor | None = None
        self._presses = 0
        self.version = 0  # +1 at every change of the points (a press, an edit)
        self.last_press: dict | None = None
        self.live_error: str | None = None
        self._cameras_lock = threading.Lock()  # held by the live view's grab and by a scan
        self._cameras_lent = False  # True while a scan has the cameras
        self._deviation: dict[tuple[int, int], tuple[float | None, str]] = {}
        self.scans: Scans | None = None
        if config.projector is not None:
            self.scans = Scans(config.session_dir, config.rig_json, config.cameras,
                               config.projector, binning=config.scan_binning,
                               on_change=self._changed)  # fmt: skip
        self.stereo.open()
        try:
            self.session: Session = open_session(config.session_dir, create=True)
        except BaseException:
            self.stereo.close()
            raise
        self._cal_ids = {
            kind: self.session.add_calibration(kind, path).id for kind, path in self.measurer.files
        }
        self._detector = StereoDetector(self.measurer.flag)

    # ------------------------------------------------------------------ running
    def start(self) -> None:
        """Start the cameras' capture thread, the live view and the trigger's thread."""
        if self.stereo.pair_by == "timestamp":
            self.stereo.start()
        c = self.config
        self._pool = ProcessPoolExecutor(
            1, mp_context=multiprocessing.get_context("spawn"), initializer=_init_live_process,
            initargs=(c.probe_json, c.rig_json, c.flag_json, c.max_tip_std_mm),
        )  # fmt: skip
        self._spawn(self._live_loop, "operator-live")
        self._spawn(self._detect_loop, "operator-detect")
        if self.config.trigger.kind != "sim":
            self._trigger = open_trigger(self.config.trigger)
            self._spawn(self._trigger_loop, "operator-trigger")

    def _spawn(self, target, name: str) -> None:
        t = threading.Thread(target=target, name=name, daemon=True)
        t.start()
        self._threads.append(t)

    def close(self) -> None:
        """Stop the threads (a running scan is cancelled: its images stay), close the
        devices and the session (everything stays stored)."""
        self._stop.set()
        running = None if self.scans is None else self.scans.running()
        if running is not None:
            running.cancel.set()
        if self._trigger is not None:
            self._trigger.close()
        for cond in (self._live_cond, self._detect_cond):
            with cond:
                cond.notify_all()
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        for t in self._threads:
            t.join(timeout=5)
        try:
            self.stereo.close()
        finally:
            with self._lock:
                self._detector.close()
                self.session.close()

    # ------------------------------------------------------------------ live view
    def _live_loop(self) -> None:
        """Each new pair drawn with the newest detection and published (the cameras' rate
        while drawing keeps up); the detection thread is handed the newest pair."""
        seq = 0
        while not self._stop.is_set():
            try:
                with self._cameras_lock:
                    pair = None if self._cameras_lent else self.stereo.grab_latest()
            except ProbescanError as exc:
                self.live_error = str(exc)
                self._stop.wait(0.5)
                continue
            if pair is None:  # a scan has the cameras
                self._stop.wait(0.1)
                continue
            seq += 1
            with self._detect_cond:
                self._newest = (seq, pair)
                self._detect_cond.notify_all()
                detected = self._detected
            t0 = time.perf_counter()
            frame = self._live_frame(seq, pair, detected, t0)
            self.live_error = None
            with self._live_cond:
                self._live = frame
                self._published.append(time.monotonic())
                self._live_cond.notify_all()

    def _detect_loop(self) -> None:
        """The flag's faces and the tip's pose of the newest pair, as fast as they come."""
        done = 0
        while not self._stop.is_set():
            with self._detect_cond:
                self._detect_cond.wait_for(lambda d=done: self._new_pair(d), timeout=1.0)
                if self._stop.is_set() or not self._newest or self._newest[0] <= done:
                    continue
                done, pair = self._newest
            t0 = time.perf_counter()
            try:
                future = self._pool.submit(_live_analyse, pair.left.image, pair.right.image)
                while not future.done():  # closing does not wait for a detection to end
                    if self._stop.wait(0.05):
                        return
                found, pose = future.result()
            except (BrokenProcessPool, CancelledError, RuntimeError) as exc:
                if not self._stop.is_set():
                    self.live_error = f"the live detection stopped: {exc or type(exc).__name__}"
                return
            result = _Detected(done, pair.time_s, found, pose, time.perf_counter() - t0)
            with self._detect_cond:
                self._detected = result
                self._detections.append(time.monotonic())

    def _new_pair(self, done: int) -> bool:
        return self._stop.is_set() or (self._newest is not None and self._newest[0] > done)

    def _analyse(self, pair: StereoFrame):
        recording = _Recording(self._detector)
        outcome = self.measurer.measure(pair.left.image, pair.right.image, recording)
        return recording.found, outcome

    def _live_frame(self, seq, pair, detected: _Detected | None, t0) -> LiveFrame:
        jpeg, faces, images, drawn = {}, [], {}, {}
        found = ([], []) if detected is None else detected.found
        for side, frame, dets in (("left", pair.left, found[0]), ("right", pair.right, found[1])):
            small, s = display_image(frame.image, self.config.display_width_px)
            images[side] = small
            drawn[side] = [_scaled(d, s) for d in dets]
            ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            jpeg[side] = buf.tobytes()
            faces += [
                {"face_id": d.face_id, "camera": side, "accepted": bool(d.accepted),
                 "reason": d.reason, "quality": round(float(d.quality), 3),
                 "q_px": np.round(d.q_px, 1).tolist(),
                 "finder_px": np.round(d.finder_px, 1).tolist()}
                for d in drawn[side]
            ]  # fmt: skip
        pose: dict = {"status": "waiting", "reason": "detecting the flag"}
        if detected is not None:
            pose = {**detected.pose, "detect_s": detected.compute_s,
                    "age_s": pair.time_s - detected.time_s, "pair_seq": detected.seq}  # fmt: skip
        return LiveFrame(seq, pair.time_s, jpeg, faces, pose, time.perf_counter() - t0,
                         images, drawn)  # fmt: skip

    def live_image(self, camera: str, timeout_s: float = 5.0) -> bytes | None:
        """The newest live image of ``camera`` (``left`` or ``right``) with its faces drawn
        (:func:`probescan.flag.overlay.overlay`), JPEG; None without a live frame."""
        frame = self.wait_live(0, timeout_s)
        if frame is None:
            return None
        rgb = overlay(frame.images[camera], frame.detections[camera])
        ok, buf = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        return buf.tobytes()

    def detection_rate_hz(self) -> float:
        """Detections (faces and pose) per second over the last :data:`RATE_WINDOW`."""
        with self._detect_cond:
            return _rate(self._detections)

    def live_rate_hz(self) -> float:
        """Live frames per second over the last :data:`RATE_WINDOW` frames (0 before two)."""
        with self._live_cond:
            return _rate(self._published)

    def wait_live(self, after_seq: int, timeout_s: float) -> LiveFrame | None:
        """The newest live frame once its seq exceeds ``after_seq``; None after
        ``timeout_s`` without one, or once closed."""
        with self._live_cond:
            self._live_cond.wait_for(
                lambda: self._stop.is_set() or (self._live and self._live.seq > after_seq),
                timeout=timeout_s,
            )
            live = self._live
        return live if live is not None and live.seq > after_seq else None

    # ------------------------------------------------------------------ presses
    def _trigger_loop(self) -> None:
        while not self._stop.is_set():
            try:
                event = self._trigger.wait(0.2)
            except ProbescanError as exc:
                self.live_error = f"trigger: {exc}"
                return
            if event is not None and not self._stop.is_set():
                self.press(source=event.source, pressed_s=event.time_s - event.latency_s)

    def press(self, *, source: str = "page", pressed_s: float | None = None) -> dict:
        """Take the pair of a press, measure it, store and journal both.

        Parameters
        ----------
        source : str
            Who pressed (``page``, or the trigger's source).
        pressed_s : float, optional
            The press's moment on the cameras' clock (default now).

        Returns
        -------
        dict
            ``acquisition_id``, ``status`` (ok, rejected, failed), ``reason``, and with a
            tip ``point_id``, ``p_mm`` (3,), its stds (:func:`_tip_stds`), ``cov_mm2``
            (3, 3), ``faces``.
        """
        with self._cameras_lock:
            if self._cameras_lent:
                raise InputError("press", "a scan is running: press once it is done")
            pair = self.stereo.pair_of_press(
                time.monotonic() if pressed_s is None else pressed_s
            )
            # cameras that know where the press was taken (a world's plan point)
            where = getattr(self.stereo, "pair_target", dict)()
        with self._lock:
            self._presses += 1
            _, outcome = self._analyse(pair)
            meta = {"skew_s": pair.skew_s, "trigger": source, "measurement_status":
                    outcome.status, "measurement_reason": outcome.reason, **where}  # fmt: skip
            frames = [_raw("left", pair.left), _raw("right", pair.right)]
            record = self.session.add_acquisition(
                "probe", frames, time_s=pair.time_s, trigger_seq=self._presses,
                trigger_source=source, calibration_ids=self._cal_ids.values(), meta=meta,
            )  # fmt: skip
            out = {"acquisition_id": record.id, "status": outcome.status,
                   "reason": outcome.reason}  # fmt: skip
            m = outcome.measurement
            if m is not None:
                out["point_id"] = journal_tip(self.session, record.id, outcome, self._cal_ids)
                out.update(p_mm=[float(v) for v in m.p_world], **_tip_stds(m),
                           cov_mm2=m.cov.tolist(), faces=[int(f) for f in m.face_ids])  # fmt: skip
            self.version += 1
            self.last_press = out
        return out

    # ------------------------------------------------------------------ scans
    def start_scan(self) -> dict:
        """Start a scan (:class:`~probescan.app.operator_scan.Scans`) in a thread of its
        own; the live view and presses pause while it has the cameras. Its job's dict.

        Raises
        ------
        InputError
            Served without a projector, or a scan is running already.
        """
        if self.scans is None:
            raise InputError("scan", "served without a projector (probescan serve "
                             "--projector SPEC)")  # fmt: skip
        job = self.scans.new_job()
        with self._cameras_lock:  # lent now: a press from here on is refused
            try:
                self.stereo.close()
            except ProbescanError as exc:
                job.status, job.error = "failed", f"the live cameras did not close: {exc}"
                raise
            self._cameras_lent = True
        self._spawn(lambda: self._scan(job), f"operator-scan-{job.id}")
        self._changed()
        return job.to_dict()

    def _scan(self, job) -> None:
        self.scans.run(job)  # never raises: the job says how it ended
        with self._cameras_lock:
            if self._stop.is_set():  # closed meanwhile: the cameras stay closed
                return
            try:
                self.stereo.open()
                if self.stereo.pair_by == "timestamp":
                    self.stereo.start()
            except ProbescanError as exc:
                self.live_error = f"the cameras after the scan: {exc}"
            self._cameras_lent = False

    def _changed(self) -> None:
        with self._lock:
            self.version += 1

    def _scan_deviations(self, rows: list[dict]) -> None:
        """Each accepted row's ``dev_scan_mm``: its ball's signed distance to the newest
        done scan's surface (a local plane fit of the cloud,
        :func:`~probescan.inspection.cloud_deviation.deviations_from_cloud`; positive towards the
        scanner) less the ball's radius, None where the scan does not reach it
        (``dev_scan_status`` says why); ``dev_scan_id``, that scan's id."""
        sid = None if self.scans is None else self.scans.latest_done()
        for r in rows:
            r.update(dev_scan_mm=None, dev_scan_status="no scan", dev_scan_id=sid)
        if sid is None:
            return
        todo = [r for r in rows if r["status"] == "ok" and (sid, r["id"]) not in self._deviation]
        if todo:
            try:
                cloud = self.scans.cloud(sid)
            except ProbescanError as exc:
                for r in todo:
                    self._deviation[(sid, r["id"])] = (None, str(exc))
            else:
                dev = deviations_from_cloud(np.array([r["p_mm"] for r in todo]), cloud)
                for r, d, why in zip(todo, dev.distance_mm, dev.status, strict=True):
                    radius = r["tip_radius_mm"]
                    if radius is None:
                        radius = self.measurer.calibration.tip.radius_mm
                    self._deviation[(sid, r["id"])] = (_finite(d - radius), why)
        for r in rows:
            if (sid, r["id"]) in self._deviation:
                r["dev_scan_mm"], r["dev_scan_status"] = self._deviation[(sid, r["id"])]

    # ------------------------------------------------------------------ points
    def points(self) -> list[dict]:
        """Every probed point of the session, in order, with ``deleted`` set for those
        whose latest edit is a delete (rejected tips included, with their status), and
        with a scan their deviation from it (:meth:`_scan_deviations`)."""
        with self._lock:
            deleted = deleted_point_ids(self.session)
            times = {a.id: a.time_utc for a in self.session.acquisitions()}
            points = read_points(self.session.path)
            rows = [_point_row(p, times.get(p.acquisition_id, ""), p.id in deleted)
                    for p in points]  # fmt: skip
            self._scan_deviations(rows)
        return rows

    def edits(self) -> list[dict]:
        """The journalled deletes and restores, oldest first."""
        with self._lock:
            return [e.__dict__ for e in point_edits(self.session)]

    def delete(self, point_id: int, note: str = "") -> dict:
        """Mark a point deleted (journalled; it stays in the session). InputError: no such
        point, or deleted already."""
        return self._edit(lambda: edit_point(self.session, point_id, "delete", note=note))

    def restore(self, point_id: int, note: str = "") -> dict:
        """Restore a deleted point. InputError: no such point, or not deleted."""
        return self._edit(lambda: edit_point(self.session, point_id, "restore", note=note))

    def undo(self) -> dict:
        """Undo the latest delete or restore. InputError: nothing edited yet."""
        return self._edit(lambda: undo_last_edit(self.session))

    def _edit(self, do) -> dict:
        with self._lock:
            edit = do()
            self.version += 1
        return edit.__dict__

    def export_csv(self) -> str:
        """The points not deleted as CSV: ``point_id, acquisition_id, time_utc, x_mm,
        y_mm, z_mm, std_mm, status, reason, faces, std_press_mm, std_rig_mm`` (the stds
        of :func:`~probescan.app.point_stds.point_stds`; empty where unknown)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["point_id", "acquisition_id", "time_utc", "x_mm", "y_mm", "z_mm", "std_mm",
                    "status", "reason", "faces", "std_press_mm", "std_rig_mm"])  # fmt: skip
        for p in self.points():
            if not p["deleted"]:
                w.writerow([p["id"], p["acquisition_id"], p["time_utc"],
                            *(f"{v:.6f}" for v in p["p_mm"]), _csv_mm(p["std_mm"]),
                            p["status"], p["reason"], ";".join(map(str, p["faces"])),
                            _csv_mm(p["std_press_mm"]), _csv_mm(p["std_rig_mm"])])  # fmt: skip
        return buf.getvalue()

    def export_ply(self) -> bytes:
        """The points not deleted as an ASCII PLY: ``x y z`` in mm (float64), ``std_mm``
        (the predicted 3-D std) and ``std_press_mm`` (the press's own; -1 where unknown)."""
        pts = [p for p in self.points() if not p["deleted"]]
        head = ["ply", "format ascii 1.0", "comment probescan probed points, mm",
                f"element vertex {len(pts)}", "property double x", "property double y",
                "property double z", "property double std_mm", "property double std_press_mm",
                "end_header"]  # fmt: skip
        body = [" ".join(f"{v:.6f}" for v in (*p["p_mm"], *(-1.0 if p[k] is None else p[k]
                                                           for k in ("std_mm", "std_press_mm"))))
                for p in pts]  # fmt: skip
        return ("\n".join(head + body) + "\n").encode("ascii")

    # ------------------------------------------------------------------ plan
    def plan_progress(self) -> dict | None:
        """With a plan, each probed feature's points so far and needed, its live fit and
        form (peak to valley of the fit's residuals, mm), and the feature being probed
        (``current``: the first one still short of points; None when all are complete).
        The accepted points not deleted are dealt to the features in the plan's order.
        None without a plan."""
        if self.plan is None:
            return None
        kept = [p for p in self.points() if not p["deleted"] and p["status"] == "ok"]
        out, current, k = [], None, 0
        for spec in self.plan.features:
            need = len(spec.points) + len(spec.points_b)
            if spec.region is not None:
                out.append({"name": spec.name, "kind": spec.kind, "from_scan": True})
                continue
            mine = kept[k : k + need]
            k += len(mine)
            f = {"name": spec.name, "kind": spec.kind, "n_points": len(mine), "n_needed": need,
                 "point_ids": [p["id"] for p in mine], **self._live_fit(spec, mine)}  # fmt: skip
            if current is None and len(mine) < need:
                current = spec.name
            out.append(f)
        return {"features": out, "current": current}

    def _live_fit(self, spec, pts: list[dict]) -> dict:
        if not pts:
            return {"fit": None, "fit_error": "no point yet"}
        p = np.array([q["p_mm"] for q in pts])
        cov = None
        if all(q["cov_mm2"] is not None for q in pts):
            cov = np.array([q["cov_mm2"] for q in pts])
        radius = spec.tip_radius_mm
        if radius is None:
            radius = self.measurer.calibration.tip.radius_mm
        try:
            feature = fit_feature(spec.kind, p, method=spec.method, cov_points=cov,
                                  tip_radius_mm=radius, material=spec.material,
                                  name=spec.name)  # fmt: skip
        except ProbescanError as exc:
            return {"fit": None, "fit_error": str(exc)}
        r = np.asarray(feature.residuals_mm, float)
        d = feature.to_dict()
        fit = {"form_mm": float(r.max() - r.min()) if r.size else 0.0,
               "rms_mm": float(np.sqrt(np.mean(r**2))) if r.size else 0.0,
               "radius_mm": _finite(feature.shape.radius_mm),
               "warnings": list(feature.warnings),
               "residuals_mm": [float(v) for v in r],
               "geometry": {k: d[k] for k in GEOMETRY_KEYS if k in d},
               "contact_mm": np.asarray(feature.contact_points, float).tolist()}  # fmt: skip
        return {"fit": fit, "fit_error": None}

    # ------------------------------------------------------------------ quick check
    def sphere_check(self, diameter_mm: float, n_points: int) -> dict:
        """The calibration's quick check: a reference sphere of known ``diameter_mm``
        probed with the last ``n_points`` accepted points not deleted.

        Returns
        -------
        dict
            ``diameter_mm`` (fitted, at the contact surface: the ball compensated),
            ``error_mm`` (fitted minus nominal), ``diameter_std_mm`` (its predicted std,
            from the points' covariances), ``form_mm`` (peak to valley of the residuals),
            ``point_ids``, ``within_3_std`` (whether the error is within three predicted
            stds), ``warnings``.

        Raises
        ------
        InputError
            Fewer accepted points than asked, or a fit that cannot be made (the message
            says why: fewer than 5 points, points on one side only...).
        """
        kept = [p for p in self.points() if not p["deleted"] and p["status"] == "ok"]
        if len(kept) < n_points:
            raise InputError("sphere check", f"needs {n_points} accepted points, the session "
                             f"has {len(kept)}")  # fmt: skip
        pts = kept[len(kept) - n_points :]
        p = np.array([q["p_mm"] for q in pts])
        cov = np.array([q["cov_mm2"] for q in pts]) if all(q["cov_mm2"] for q in pts) else None
        try:
            f = fit_feature("sphere", p, cov_points=cov, material="inside", name="reference",
                            tip_radius_mm=self.measurer.calibration.tip.radius_mm)  # fmt: skip
        except ProbescanError as exc:
            raise InputError("sphere check", str(exc)) from None
        d = 2.0 * float(f.shape.radius_mm)
        d_std = 2.0 * float(f.std.get("radius_mm", float("nan")))
        r = np.asarray(f.residuals_mm, float)
        error = d - float(diameter_mm)
        return {"diameter_mm": d, "nominal_mm": float(diameter_mm), "error_mm": error,
                "diameter_std_mm": _finite(d_std), "form_mm": float(r.max() - r.min()),
                "point_ids": [q["id"] for q in pts],
                "within_3_std": bool(np.isfinite(d_std) and abs(error) <= 3 * d_std),
                "warnings": list(f.warnings)}  # fmt: skip

    # ------------------------------------------------------------------ state
    def calibration(self) -> dict:
        """The calibration in use (:func:`calibration_info`)."""
        return self._calibration

    def state(self) -> dict:
        """The session, the counts, the live view's health; ``max_tip_std_mm`` (the
        limit a press's own std is held to) and ``rig_std_mm`` (the rig calibration's part
        of the points not deleted, their largest: one error shared by every point and the
        scan; None before any point or where the journal does not hold it)."""
        with self._lock:
            pts = self.points()
        live = self._live
        return {
            "session": str(self.config.session_dir),
            "cameras": self.config.cameras.kind,
            "trigger": self.config.trigger.kind,
            "n_points": sum(not p["deleted"] for p in pts),
            "n_deleted": sum(p["deleted"] for p in pts),
            "max_tip_std_mm": self.config.max_tip_std_mm,
            "rig_std_mm": largest_rig_std_mm(p for p in pts if not p["deleted"]),
            "version": self.version,
            "live_seq": live.seq if live is not None else 0,
            "live_error": self.live_error,
            "live_rate_hz": self.live_rate_hz(),
            "detection_rate_hz": self.detection_rate_hz(),
            "last_press": self.last_press,
            "scanning": self.scans is not None,
            "scan": self.scan_status(),
        }

    def scan_status(self) -> dict | None:
        """The newest scan's job (its progress while it runs); None before any."""
        return None if self.scans is None else self.scans.latest()


def calibration_info(rig_json: Path, probe_json: Path) -> dict:
    """The rig and probe files in use: path, SHA-256, modification time (UTC), figures
    (the rig's ``has_covariance``: whether its calibration's covariance is there, without
    which the tips' stds leave the rig's part out); ``warnings``: the probe's calibration
    predates the rig's (a tip calibration is made with the rig it is measured with:
    recalibrate the probe after the rig)."""
    rig_file = read_rig(rig_json)
    probe = read_probe_calibration(probe_json)
    rig = rig_file.rig
    report = rig_file.metadata.get("calibration") or {}
    rig_info = {
        **_file_info(Path(rig_json)),
        "baseline_mm": float(rig.baseline_mm),
        "has_covariance": RIG_COVARIANCE_KEY in rig_file.metadata,
        "image_size_px": [[int(v) for v in c.image_size] for c in (rig.left, rig.right)],
        "report": {k: v for k, v in report.items() if isinstance(v, int | float | str)},
    }
    probe_info = {
        **_file_info(Path(probe_json)),
        "faces": [int(f) for f in probe.face_ids],
        "method": probe.method,
        "rms_mm": float(probe.rms_mm),
        "tip": probe.tip.kind,
        "tip_radius_mm": float(probe.tip.radius_mm),
    }
    warnings = []
    if probe_info["modified_s"] < rig_info["modified_s"]:
        warnings.append(
            f"the probe's calibration ({probe_info['modified_utc']}) predates the rig's "
            f"({rig_info['modified_utc']}): calibrate the probe again with this rig"
        )
    return {"rig": rig_info, "probe": probe_info, "warnings": warnings}


def _csv_mm(v: float | None) -> str:
    return "" if v is None else f"{v:.6f}"


def _finite(v) -> float | None:
    return float(v) if v is not None and np.isfinite(v) else None


def _rate(times: deque[float]) -> float:
    t = list(times)
    return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 0.0


def _file_info(path: Path) -> dict:
    try:
        data = path.read_bytes()
        mtime = path.stat().st_mtime
    except OSError as exc:
        raise InputError(str(path), f"cannot be read ({exc.strerror or exc})") from None
    return {
        "path": str(path),
        "sha256": hashlib.sha256(data).hexdigest(),
        "modified_s": mtime,
        "modified_utc": datetime.fromtimestamp(mtime, UTC).isoformat(timespec="seconds"),
    }


def display_image(image: np.ndarray, width_px: int) -> tuple[np.ndarray, float]:
    """A camera's image for the page: grey, shrunk to ``width_px`` (never enlarged),
    stretched to its 0.5-99.5 % range as :func:`probescan.flag.overlay.overlay` does.

    Parameters
    ----------
    image : ndarray of shape (H, W) or (H, W, 3), uint8, uint16 or float
    width_px : int

    Returns
    -------
    small : ndarray of shape (h, w), uint8
    scale : float
        ``w / W`` (a pixel (x, y) of the image is at ``(x + 0.5) scale - 0.5`` in ``small``).
    """
    image = to_grey(image)
    h, w = image.shape[:2]
    s = min(1.0, width_px / w)
    small = image
    if s < 1.0:
        small = cv2.resize(image, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
    lo, hi = np.percentile(small[::4, ::4], [0.5, 99.5])  # a sample: a fraction of the cost
    gain = 255.0 / (hi - lo) if hi > lo else 0.0
    if small.dtype == np.uint8:
        lut = np.clip((np.arange(256) - lo) * gain, 0, 255).astype(np.uint8)
        return cv2.LUT(small, lut), s
    return np.clip((small.astype(np.float32) - lo) * gain, 0, 255).astype(np.uint8), s


def _scaled(d: FaceDetection, s: float) -> FaceDetection:
    """A detection in an image scaled by ``s`` (pixel-centre origin: x' = (x + 0.5) s - 0.5)."""
    return replace(d, q_px=(d.q_px + 0.5) * s - 0.5, finder_px=(d.finder_px + 0.5) * s - 0.5)


def _point_row(p: PointRecord, time_utc: str, deleted: bool) -> dict:
    return {
        "id": p.id,
        "acquisition_id": p.acquisition_id,
        "p_mm": [float(v) for v in p.p_mm],
        "cov_mm2": None if p.cov_mm2 is None else [list(row) for row in p.cov_mm2],
        **point_stds(p.meta),
        "status": p.meta.get("status", ""),
        "reason": p.meta.get("reason", ""),
        "faces": p.meta.get("faces", []),
        "tip_radius_mm": p.meta.get("tip_radius_mm"),
        "time_utc": time_utc,
        "deleted": deleted,
    }


def _raw(camera: str, frame) -> RawFrame:
    return RawFrame(camera, frame.image, 0, frame.timestamp_s, frame.seq)
