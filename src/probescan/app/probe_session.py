"""The probing loop: wait for the button, keep the stereo pair of the press, measure the tip,
store both.

``probescan probe`` is :func:`probe_session` over the sources named on its command line
(:func:`open_cameras`, :func:`open_trigger`). Each press is one acquisition of kind
``probe`` in the session: both frames (lossless PNG) and the trigger's sequence number
and time. With a :class:`TipMeasurer` (``probe.json``, ``rig.json`` and the flag model:
:func:`load_measurer`) each pair is also measured: the flag's faces detected in both
images, the pose fitted, the tip in the rig's world with its covariance
(:func:`probescan.probe.measure.measure_tip_from_detections`). The outcome is the
operator's live feedback (``ok``; ``rejected`` with the limit that failed; ``failed``
with the reason, e.g. no face in both cameras) and is journalled with the acquisition:
its status and reason in the acquisition's meta, the tip (accepted or rejected, with its
covariance) as a point of the session, the calibration files copied into the session and
referenced. Without a measurer the loop stores the frames only, and says so.

The cameras and the trigger are opened from their spec strings by
:mod:`probescan.devices` (``sim[:WORLD]``, ``opencv:IDX,IDX``, ``genicam:CTI_FILE``;
``sim[:WORLD]``, ``keyboard``, ``serial:PATH``): free-running cameras give the pair
nearest the press's time from the ring buffer (:meth:`StereoCapture.pair_at`),
hardware-triggered ones the next triggered pair.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from probescan.app.shared_errors import KEY as SHARED_ERRORS_KEY
from probescan.app.shared_errors import journal_entry
from probescan.camera.model import StereoRig
from probescan.devices import open as devices
from probescan.devices.open import (  # noqa: F401 (the probing loop's devices, for cli.probe)
    SIM_PERIOD_S,
    open_trigger,
    sim_board_views,
    sim_probe_views,
)
from probescan.devices.spec import (  # noqa: F401
    CAMERAS_HELP,
    CameraSpec,
    TriggerSpec,
    parse_cameras,
    parse_trigger,
)
from probescan.errors import ProbescanError
from probescan.flag.detect import detect_faces
from probescan.flag.model import FlagModel, nominal_flag
from probescan.flag.stereo import StereoDetector
from probescan.hardware.camera import Clock, StereoCapture, StereoFrame
from probescan.hardware.trigger import (
    TriggerEvent,
    TriggerSource,
)
from probescan.io.flag import load_flag_model
from probescan.io.probe import read_probe_calibration
from probescan.io.rig import read_rig
from probescan.io.rig_covariance import covariance_from_metadata
from probescan.probe.measure import (
    MeasureLimits,
    TipMeasurement,
    check_calibration,
    measure_tip_from_detections,
)
from probescan.probe.pose import RigUncertainty
from probescan.probe.tip_calibration import ProbeCalibration
from probescan.session.journal import AcquisitionRecord, RawFrame, RecoveryReport, open_session

NOT_MEASURED = "frames only: the tip is measured once the probe calibration exists"

_POLL_S = 0.2


def open_cameras(spec: CameraSpec, *, probe: bool = False) -> StereoCapture:
    """The stereo capture of the probing loop for ``spec`` (not opened): the virtual
    world's operator holds the probe (``sim:WORLD``, or ``sim`` with ``probe``: the
    hand-held probe to measure); ``sim`` without ``probe`` shows the board (frames only,
    cheap). See :func:`probescan.devices.open.open_cameras`."""
    scene = "probe" if probe or spec.world is not None else "board"
    return devices.open_cameras(spec, scene=scene)


@dataclass(frozen=True, eq=False)
class TipOutcome:
    """What the measurement of one stereo pair gave.

    Attributes
    ----------
    status : str
        ``ok`` (a tip within the limits), ``rejected`` (a tip, limits not met) or
        ``failed`` (no tip).
    reason : str
        Why it was rejected or failed ("" when ok).
    measurement : TipMeasurement or None
        The tip (None when failed).
    """

    status: str
    reason: str
    measurement: TipMeasurement | None = None


class Measurer(Protocol):
    """What the probing loop measures each pair with (:class:`TipMeasurer`).

    ``files``: ``(kind, path)`` of the calibration files to copy into the session;
    ``detector()``: a per-run helper handed back to ``measure`` (with ``close()``), or
    None; ``measure(left, right, detector)``: the :class:`TipOutcome` of one pair."""

    files: tuple[tuple[str, str], ...]

    def detector(self) -> StereoDetector | None: ...

    def measure(self, left: np.ndarray, right: np.ndarray, detector) -> TipOutcome: ...


@dataclass(frozen=True, eq=False)
class TipMeasurer:
    """What turns a press's stereo pair into a tip: the calibrated rig, the flag model and
    the tip calibration made with it.

    Parameters
    ----------
    rig : StereoRig
    flag : FlagModel
    calibration : ProbeCalibration
        Checked against ``flag`` (InputError for a calibration of another flag).
    limits : MeasureLimits
        When an acquisition is rejected.
    files : tuple of (str, str)
        ``(kind, path)`` of the files the parts were read from, copied into the session
        (``rig``, ``tip``, ``flag``).
    rig_uncertainty : RigUncertainty or None
        The rig calibration's covariance (the rig file's ``calibration_covariance``),
        propagated into every tip's covariance; None leaves the rig's part out.
    """

    rig: StereoRig
    flag: FlagModel
    calibration: ProbeCalibration
    limits: MeasureLimits = MeasureLimits()
    files: tuple[tuple[str, str], ...] = ()
    rig_uncertainty: RigUncertainty | None = None

    def __post_init__(self) -> None:
        check_calibration(self.calibration, self.flag)

    def detector(self) -> StereoDetector:
        """A detector of this flag for both images of a pair at once (the right one in a
        worker process); close it after the run."""
        return StereoDetector(self.flag)

    def measure(
        self, left: np.ndarray, right: np.ndarray, detector: StereoDetector | None = None
    ) -> TipOutcome:
        """The tip from one stereo pair (never raises for what the images show).

        ``detector`` (made for this flag) detects both images at once; default one after
        the other here."""
        for side, image, cam in (("left", left, self.rig.left), ("right", right, self.rig.right)):
            h, w = image.shape[:2]
            if (w, h) != tuple(cam.image_size):
                return TipOutcome(
                    "failed",
                    f"the {side} frame is {w}x{h}, the rig's {side} camera "
                    f"{cam.image_size[0]}x{cam.image_size[1]}: not this rig's cameras",
                )
        if detector is None:
            dl, dr = detect_faces(left, self.flag), detect_faces(right, self.flag)
        else:
            dl, dr = detector.detect(left, right)
        try:
            m = measure_tip_from_detections(
                dl, dr, self.rig, self.flag, self.calibration, limits=self.limits,
                rig_uncertainty=self.rig_uncertainty,
            )  # fmt: skip
        except ProbescanError as exc:
            return TipOutcome("failed", str(exc))
        return TipOutcome("ok" if m.accepted else "rejected", m.reason, m)


def load_measurer(
    probe_json: str | Path,
    rig_json: str | Path,
    flag_json: str | Path | None = None,
    *,
    limits: MeasureLimits | None = None,
) -> TipMeasurer:
    """The measurer of ``probe.json`` (the tip calibration), ``rig.json`` and the flag model
    (``flag.json``; default the nominal flag). The rig file's calibration covariance, where
    it holds one (:mod:`probescan.io.rig_covariance`), is the measurer's rig uncertainty.

    Raises
    ------
    InputError
        A file missing or malformed, or a tip calibration made with another flag (the
        message says which).
    """
    flag = nominal_flag() if flag_json is None else load_flag_model(flag_json)
    calibration = read_probe_calibration(probe_json, flag=flag)
    rig_file = read_rig(rig_json)
    rig = rig_file.rig
    cov = covariance_from_metadata(rig_file.metadata, rig, source=str(rig_json))
    unc = None if cov is None else RigUncertainty.from_covariance(cov.cov)
    files = [("tip", str(probe_json)), ("rig", str(rig_json))]
    if flag_json is not None:
        files.append(("flag", str(flag_json)))
    return TipMeasurer(rig, flag, calibration, limits or MeasureLimits(), tuple(files), unc)


@dataclass(frozen=True, eq=False)
class ProbeAcquisition:
    """One press and what was stored for it.

    Attributes
    ----------
    record : AcquisitionRecord
        As committed in the session.
    event : TriggerEvent
    pair : StereoFrame
    outcome : TipOutcome or None
        The measurement (None: frames only, no measurer).
    point_id : int or None
        The journalled tip's id in the session (None: no tip).
    host_clock : bool
        Whether the pair's timestamps are on the host's clock (free-running cameras); a
        triggered pair's are each camera's own.
    """

    record: AcquisitionRecord
    event: TriggerEvent
    pair: StereoFrame
    outcome: TipOutcome | None = None
    point_id: int | None = None
    host_clock: bool = True

    @property
    def measured(self) -> bool:
        """Whether a tip within the limits was measured."""
        return self.outcome is not None and self.outcome.status == "ok"

    @property
    def delay_s(self) -> float:
        """The kept pair's time minus the press's, s (0 for triggered pairs: taken at the
        press, on the cameras' own clocks).

        The press is ``event.latency_s`` before the trigger line arrived."""
        if not self.host_clock:
            return 0.0
        return self.pair.time_s - (self.event.time_s - self.event.latency_s)


@dataclass(frozen=True)
class ProbeResult:
    """A probing run: the session, what reopening it recovered, the acquisitions."""

    session_dir: Path
    recovery: RecoveryReport
    acquisitions: tuple[ProbeAcquisition, ...]
    seconds: float


def probe_session(
    session_dir: str | Path,
    stereo: StereoCapture,
    trigger: TriggerSource,
    *,
    count: int | None = None,
    idle_timeout_s: float | None = None,
    on_open: Callable[[RecoveryReport], None] | None = None,
    on_acquisition: Callable[[ProbeAcquisition], None] | None = None,
    measurer: Measurer | None = None,
    clock: Clock = time.monotonic,
    capture_thread: bool = True,
) -> ProbeResult:
    """Run the probing loop until ``count`` presses, ``idle_timeout_s`` without one, or an
    interrupt (Ctrl-C ends the loop; what was stored stays).

    Capture and measurement are decoupled: a pinning thread takes each press as it
    arrives, pins its stereo pair at once (the pair nearest the press from the ring
    buffer, or the next triggered pair) and queues it; this thread measures and stores
    the queued pairs in order, when it is free. A measurement slower than the ring
    buffer, or a busy CPU, delays the feedback but never loses a press or gives it the
    frames of a later moment.

    Parameters
    ----------
    session_dir : path
        Created as a new session, or reopened (recovered) to add to it.
    stereo : StereoCapture
        Not opened; opened and closed here. Each press's pair is
        :meth:`StereoCapture.pair_of_press`: free-running cameras, the pair at the press
        from the ring buffer; software-triggered ones, a pair fired at the press;
        hardware-triggered ones, the press's own pulse.
    trigger : TriggerSource
        Closed here. A trigger with ``report_outcome(accepted)`` (the virtual operator) is
        told each measured press's outcome, as an operator sees it on the feedback; one
        whose ``done`` turns true (its presses through) ends the loop.
    count : int, optional
    idle_timeout_s : float, optional
        Seconds on ``clock`` without a press.
    on_open : callable, optional
        Called with the recovery report once the session is open.
    on_acquisition : callable, optional
        Called with each :class:`ProbeAcquisition` once committed.
    measurer : Measurer, optional
        Measure the tip of each pair (a :class:`TipMeasurer`); its files are copied into
        the session, each acquisition references them, its outcome is in its meta
        (``measurement_status``, ``measurement_reason``) and its tip (accepted or
        rejected) is journalled as a point with its covariance (meta: ``status``,
        ``reason``, ``std_mm``, ``faces``...). None: frames only.
    clock : callable
        The clock of the trigger and the cameras (a virtual rig's
        :meth:`VirtualClock.now`); default ``time.monotonic``.
    capture_thread : bool
        Grab free-running cameras in a thread of their own, filling the ring buffer
        (:meth:`StereoCapture.start`). False on a virtual clock, where nothing runs by
        itself: the pinning thread grabs up to each press.

    Returns
    -------
    ProbeResult

    Raises
    ------
    HardwareError
        A camera failed (after its retries), or the session cannot be written (disk
        full, not writable): the loop stops; every acquisition committed before is
        intact, and so is every press pinned before a camera failed.
    """
    t0 = time.monotonic()
    done: list[ProbeAcquisition] = []
    # an operator who watches the feedback (the virtual one) is told each outcome
    report_outcome = getattr(trigger, "report_outcome", None)
    session = None
    detector = None
    pinner = None
    stop = threading.Event()
    pins: queue.Queue = queue.Queue()
    try:
        stereo.open()  # first: a camera that is not there leaves no empty session behind
        session = open_session(session_dir, create=True)
        if on_open is not None:
            on_open(session.recovery)
        cal_ids: dict[str, int] = {}
        if measurer is not None:
            for kind, path in measurer.files:
                cal_ids[kind] = session.add_calibration(kind, path).id
            detector = measurer.detector()
        if capture_thread and stereo.pair_by == "timestamp":
            stereo.start()
        pinner = threading.Thread(
            target=_pin_presses,
            args=(stereo, trigger, pins, stop, count, idle_timeout_s, clock),
            name="probe-pinning",
            daemon=True,
        )
        pinner.start()
        try:
            while True:
                item = _next_pin(pins)
                if item is _END:
                    break
                if isinstance(item, BaseException):
                    raise item
                acq = _store(session, item, measurer, detector, cal_ids)
                done.append(acq)
                if on_acquisition is not None:
                    on_acquisition(acq)
                if report_outcome is not None and acq.outcome is not None:
                    report_outcome(acq.measured)
        except KeyboardInterrupt:
            # the presses pinned before Ctrl-C keep their frames, unmeasured
            _stop_pinning(stop, trigger, pinner)
            for item in _drain(pins):
                acq = _store(session, item, None, None, cal_ids, interrupted=measurer is not None)
                done.append(acq)
                if on_acquisition is not None:
                    on_acquisition(acq)
    except KeyboardInterrupt:
        pass
    finally:
        try:
            _stop_pinning(stop, trigger, pinner)
            stereo.close()
        finally:
            trigger.close()
            if detector is not None:
                detector.close()
            if session is not None:
                session.close()
    recovery = session.recovery if session is not None else RecoveryReport()
    return ProbeResult(Path(session_dir), recovery, tuple(done), time.monotonic() - t0)


@dataclass(frozen=True, eq=False)
class _Pinned:
    """A press and the stereo pair pinned for it, waiting to be measured and stored."""

    event: TriggerEvent
    pair: StereoFrame
    pressed_s: float
    host_clock: bool
    where: dict


_END = object()
"""Queued by the pinning thread when it stops (after an error, the error first)."""


def _pin_presses(
    stereo: StereoCapture,
    trigger: TriggerSource,
    pins: queue.Queue,
    stop: threading.Event,
    count: int | None,
    idle_timeout_s: float | None,
    clock: Clock,
) -> None:
    """The pinning thread: each press's pair into ``pins`` as soon as the press arrives."""
    n = 0
    last = clock()
    # a trigger, or else cameras, that know where each press was taken (the virtual
    # operator's plan point: its own presses, or those of another trigger over a world)
    press_target = getattr(trigger, "press_target", None)
    pair_target = getattr(stereo, "pair_target", None)
    try:
        while not stop.is_set() and (count is None or n < count):
            event = trigger.wait(_POLL_S)
            if event is None:
                if getattr(trigger, "done", False):  # a source that knows it is through
                    break
                if idle_timeout_s is not None and clock() - last > idle_timeout_s:
                    break
                continue
            last = clock()
            # The button closed ``latency_s`` before the line arrived (radio frames, repeats).
            pressed_s = event.time_s - event.latency_s
            pair = stereo.pair_of_press(pressed_s)
            if press_target is not None:
                where = press_target(event.seq)
            else:
                where = {} if pair_target is None else pair_target()
            pins.put(_Pinned(event, pair, pressed_s, stereo.pair_by == "timestamp", where))
            n += 1
    except BaseException as exc:  # handed to the measuring thread, after the pinned presses
        if not stop.is_set():
            pins.put(exc)
    finally:
        pins.put(_END)


def _next_pin(pins: queue.Queue):
    while True:  # a timed get, so that Ctrl-C is seen while waiting
        try:
            return pins.get(timeout=_POLL_S)
        except queue.Empty:
            continue


def _drain(pins: queue.Queue) -> list[_Pinned]:
    items = []
    while True:
        try:
            item = pins.get_nowait()
        except queue.Empty:
            return items
        if isinstance(item, _Pinned):
            items.append(item)


def _stop_pinning(stop: threading.Event, trigger: TriggerSource, pinner) -> None:
    stop.set()
    if pinner is not None and pinner.is_alive():
        trigger.close()  # wakes its wait
        pinner.join()


def _store(
    session,
    item: _Pinned,
    measurer: Measurer | None,
    detector,
    cal_ids: dict[str, int],
    *,
    interrupted: bool = False,
) -> ProbeAcquisition:
    """Measure a pinned press (with a measurer), commit its frames and outcome."""
    event, pair, pressed_s = item.event, item.pair, item.pressed_s
    meta: dict = {"trigger_latency_s": event.latency_s, **item.where}
    if item.host_clock:  # a triggered pair's stamps are on two camera clocks: no skew, no delay
        meta.update(skew_s=pair.skew_s, delay_s=pair.time_s - pressed_s)
    if event.handle is not None:
        meta["trigger_handle"] = event.handle
    frames = [_raw("left", pair.left), _raw("right", pair.right)]

    def commit():
        return session.add_acquisition(
            "probe", frames, time_s=pressed_s, trigger_seq=event.seq,
            trigger_source=event.source, calibration_ids=cal_ids.values(), meta=meta,
        )  # fmt: skip

    outcome = None
    if interrupted:
        meta.update(measurement_status="error", measurement_reason="interrupted")
    elif measurer is None:
        meta["measurement"] = NOT_MEASURED
    else:
        try:
            outcome = measurer.measure(pair.left.image, pair.right.image, detector)
        except BaseException:
            # whatever stopped the measurement, the press's frames are kept
            meta.update(measurement_status="error", measurement_reason="interrupted")
            commit()
            raise
        meta.update(measurement_status=outcome.status, measurement_reason=outcome.reason)
    record = commit()
    point_id = None
    if outcome is not None and outcome.measurement is not None:
        point_id = journal_tip(session, record.id, outcome, cal_ids)
    return ProbeAcquisition(record, event, pair, outcome, point_id, item.host_clock)


def journal_tip(session, acquisition_id: int, outcome: TipOutcome, cal_ids: dict[str, int]) -> int:
    """The tip as a point of the session: its covariance, and in its meta the figures and
    its sensitivities to the errors it shares with other presses
    (:func:`probescan.app.shared_errors.journal_entry`); the point's id. The probing loop
    and the operator's page journal their tips by it."""
    m = outcome.measurement
    meta = {
        "status": outcome.status,
        "reason": outcome.reason,
        "std_mm": m.std_mm,
        "std_tracking_mm": m.std_tracking_mm,
        "std_press_mm": m.std_press_mm,
        "std_rig_mm": m.std_rig_mm,
        "faces": list(m.face_ids),
        "faces_ignored": list(m.faces_ignored),
        "mode": m.mode,
        "tip": m.tip.kind,
        "tip_radius_mm": m.tip.radius_mm,
        SHARED_ERRORS_KEY: journal_entry(m, cal_ids),
    }
    return session.add_point(
        acquisition_id, m.p_world, frame="world", cov_mm2=m.cov, calibration_id=cal_ids.get("tip"),
        meta=meta,
    )  # fmt: skip


def _raw(camera: str, frame) -> RawFrame:
    return RawFrame(camera, frame.image, 0, frame.timestamp_s, frame.seq)
