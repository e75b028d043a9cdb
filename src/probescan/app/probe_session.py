"""The probing loop: wait for the button, keep the stereo pair of the press, store it.

``probescan probe`` is :func:`probe_session` over the sources named on its command line
(:func:`open_cameras`, :func:`open_trigger`). Each press is one acquisition of kind
``probe`` in the session: both frames (lossless PNG) and the trigger's sequence number
and time. Measuring the tip from the flag's pose comes with the probe calibration; until
then the loop stores the frames only, and says so (``measured`` is False).

Camera set-ups:

- ``sim``: the virtual rig's two cameras, free-running at 15 Hz on the host's clock,
  looking at a calibration board that moves between a few poses (rendered once, cheap).
- ``opencv:IDX,IDX``: two UVC cameras, free-running; the pair nearest the press's
  arrival time is taken from the ring buffer (:meth:`StereoCapture.pair_at`).
- ``genicam:CTI_FILE``: the first two cameras of a GenTL producer, hardware-triggered
  by one pulse on their ``Line0`` inputs (a sync output of the receiver or a pulse
  generator); each press takes the next triggered pair, paired by frame number.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from probescan.errors import InputError
from probescan.hardware.camera import StereoCapture, StereoFrame
from probescan.hardware.camera_genicam import GenICamCamera
from probescan.hardware.camera_opencv import OpenCVCamera
from probescan.hardware.camera_virtual import VirtualCamera
from probescan.hardware.trigger import (
    KeyboardTrigger,
    SerialTrigger,
    TriggerEvent,
    TriggerSource,
    VirtualTrigger,
)
from probescan.session.journal import AcquisitionRecord, RawFrame, RecoveryReport, open_session

NOT_MEASURED = "frames only: the tip is measured once the probe calibration exists"

SIM_PERIOD_S = 1 / 15
SIM_PRESS_INTERVAL_S = 0.4
SIM_VIEWS = 3
_POLL_S = 0.2


@dataclass(frozen=True)
class CameraSpec:
    """What ``--cameras`` names: ``kind`` ``sim``, ``opencv`` (with ``indices``) or
    ``genicam`` (with ``cti_file``)."""

    kind: str
    indices: tuple[int, int] | None = None
    cti_file: str | None = None


@dataclass(frozen=True)
class TriggerSpec:
    """What ``--trigger`` names: ``kind`` ``sim``, ``keyboard`` or ``serial`` (with ``port``)."""

    kind: str
    port: str | None = None


def parse_cameras(text: str) -> CameraSpec:
    """``sim``, ``opencv:IDX,IDX`` or ``genicam:CTI_FILE``.

    Raises
    ------
    InputError
        Anything else (the message shows the accepted forms).
    """
    forms = "sim, opencv:IDX,IDX or genicam:CTI_FILE"
    kind, _, rest = text.partition(":")
    if kind == "sim" and not rest:
        return CameraSpec("sim")
    if kind == "opencv":
        parts = rest.split(",")
        if len(parts) == 2 and all(p.strip().isdigit() for p in parts):
            a, b = (int(p) for p in parts)
            if a != b:
                return CameraSpec("opencv", indices=(a, b))
        raise InputError("--cameras", f"{text!r}: opencv needs two different device indices")
    if kind == "genicam" and rest:
        return CameraSpec("genicam", cti_file=rest)
    raise InputError("--cameras", f"{text!r} is not one of {forms}")


def parse_trigger(text: str) -> TriggerSpec:
    """``sim``, ``keyboard`` or ``serial:PATH``.

    Raises
    ------
    InputError
        Anything else.
    """
    kind, _, rest = text.partition(":")
    if kind in ("sim", "keyboard") and not rest:
        return TriggerSpec(kind)
    if kind == "serial" and rest:
        return TriggerSpec("serial", port=rest)
    raise InputError("--trigger", f"{text!r} is not one of sim, keyboard or serial:PATH")


@functools.lru_cache(maxsize=2)
def sim_board_views(
    n: int = SIM_VIEWS, *, seed: int = 0
) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """``n`` stereo views of the paper rig's board at hand-held poses (200x150 images;
    rendered once per process, read only)."""
    from probescan.sim.boards import PAPER_BOARD, board_poses_handheld, render_board_view
    from probescan.sim.rig import paper_rig

    sim_rig = paper_rig(binning=8)
    poses = board_poses_handheld(sim_rig, PAPER_BOARD, n, seed)
    views = []
    for k, pose in enumerate(poses):
        view = render_board_view(
            sim_rig,
            PAPER_BOARD,
            pose,
            seed=seed + k,
            clutter=False,
            samples_per_side=1,
            refine_samples_per_side=1,
        )
        for image in (view.left, view.right):
            image.flags.writeable = False
        views.append((view.left, view.right))
    return tuple(views)


def open_cameras(spec: CameraSpec) -> StereoCapture:
    """The stereo capture for ``spec`` (not opened).

    ``sim``: :func:`sim_board_views` shown in turn, each for ``SIM_PRESS_INTERVAL_S``
    (so consecutive presses see different poses), by virtual cameras on the host clock.
    """
    if spec.kind == "sim":
        views = sim_board_views()
        hold = max(1, round(SIM_PRESS_INTERVAL_S / SIM_PERIOD_S))

        def cam(side: int, name: str) -> VirtualCamera:
            return VirtualCamera(
                lambda seq, t: views[(seq // hold) % len(views)][side],
                name=name,
                period_s=SIM_PERIOD_S,
            )

        return StereoCapture(cam(0, "left"), cam(1, "right"), tolerance_s=0.002)
    if spec.kind == "opencv":
        a, b = spec.indices
        return StereoCapture(
            OpenCVCamera(a, name="left"), OpenCVCamera(b, name="right"), tolerance_s=0.02
        )
    cti = spec.cti_file
    return StereoCapture(
        GenICamCamera(cti, index=0, name="left"),
        GenICamCamera(cti, index=1, name="right"),
        pair_by="sequence",
        timeout_s=5.0,
    )


def open_trigger(spec: TriggerSpec, *, count: int | None = None) -> TriggerSource:
    """The trigger for ``spec``; ``sim`` presses itself ``count`` times (default 5), every
    ``SIM_PRESS_INTERVAL_S``, starting one interval from now."""
    if spec.kind == "sim":
        n = 5 if count is None else count
        return VirtualTrigger([SIM_PRESS_INTERVAL_S * (k + 1) for k in range(n)], source="sim")
    if spec.kind == "keyboard":
        return KeyboardTrigger()
    return SerialTrigger(spec.port)


@dataclass(frozen=True, eq=False)
class ProbeAcquisition:
    """One press and what was stored for it.

    Attributes
    ----------
    record : AcquisitionRecord
        As committed in the session.
    event : TriggerEvent
    pair : StereoFrame
    measured : bool
        Whether a tip point was measured (not yet: :data:`NOT_MEASURED`).
    """

    record: AcquisitionRecord
    event: TriggerEvent
    pair: StereoFrame
    measured: bool = False

    @property
    def delay_s(self) -> float:
        """The kept pair's time minus the press's, s (0 for hardware-triggered pairs).

        The press is ``event.latency_s`` before the trigger line arrived."""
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
) -> ProbeResult:
    """Run the probing loop until ``count`` presses, ``idle_timeout_s`` without one, or an
    interrupt (Ctrl-C ends the loop; what was stored stays).

    Parameters
    ----------
    session_dir : path
        Created as a new session, or reopened (recovered) to add to it.
    stereo : StereoCapture
        Not opened; opened and closed here. Paired by timestamp: free-running, grabbed
        in a thread, the pair at the press taken from the ring buffer. By sequence:
        hardware-triggered, the next pair after the press.
    trigger : TriggerSource
        Closed here.
    count : int, optional
    idle_timeout_s : float, optional
    on_open : callable, optional
        Called with the recovery report once the session is open.
    on_acquisition : callable, optional
        Called with each :class:`ProbeAcquisition` once committed.

    Returns
    -------
    ProbeResult

    Raises
    ------
    HardwareError
        A camera failed (after its retries), or the session cannot be written (disk
        full, not writable): the loop stops; every acquisition committed before is intact.
    """
    t0 = time.monotonic()
    done: list[ProbeAcquisition] = []
    session = None
    try:
        stereo.open()  # first: a camera that is not there leaves no empty session behind
        session = open_session(session_dir, create=True)
        if on_open is not None:
            on_open(session.recovery)
        free_running = stereo.pair_by == "timestamp"
        if free_running:
            stereo.start()
        last = time.monotonic()
        while count is None or len(done) < count:
            event = trigger.wait(_POLL_S)
            if event is None:
                if idle_timeout_s is not None and time.monotonic() - last > idle_timeout_s:
                    break
                continue
            last = time.monotonic()
            # The button closed ``latency_s`` before the line arrived (radio frames, repeats).
            pressed_s = event.time_s - event.latency_s
            pair = stereo.pair_at(pressed_s) if free_running else stereo.grab()
            record = session.add_acquisition(
                "probe",
                [_raw("left", pair.left), _raw("right", pair.right)],
                time_s=pressed_s,
                trigger_seq=event.seq,
                trigger_source=event.source,
                meta={
                    "skew_s": pair.skew_s,
                    "delay_s": pair.time_s - pressed_s,
                    "trigger_latency_s": event.latency_s,
                    "measurement": NOT_MEASURED,
                },  # fmt: skip
            )
            acq = ProbeAcquisition(record, event, pair)
            done.append(acq)
            if on_acquisition is not None:
                on_acquisition(acq)
    except KeyboardInterrupt:
        pass
    finally:
        try:
            stereo.close()
        finally:
            trigger.close()
            if session is not None:
                session.close()
    recovery = session.recovery if session is not None else RecoveryReport()
    return ProbeResult(Path(session_dir), recovery, tuple(done), time.monotonic() - t0)


def _raw(camera: str, frame) -> RawFrame:
    return RawFrame(camera, frame.image, 0, frame.timestamp_s, frame.seq)
