"""Cameras behind one Protocol, and the stereo capture that pairs their frames.

Every back-end (:mod:`~probescan.hardware.camera_opencv` for UVC cameras,
:mod:`~probescan.hardware.camera_genicam` for hardware-triggered industrial cameras,
:mod:`~probescan.hardware.camera_replay` for recorded folders,
:mod:`~probescan.hardware.camera_virtual` for the virtual rig) is a :class:`FrameSource`:
``open()``, ``grab(timeout_s)`` returning a :class:`Frame`, ``close()``. Named
``FrameSource`` so as not to clash with :class:`probescan.camera.model.Camera`, the
camera's geometric model.

:class:`StereoCapture` grabs both cameras, pairs their frames (by the devices' frame
numbers for triggered cameras, by nearest timestamps within a tolerance otherwise) and keeps
the last pairs in a ring buffer. :meth:`StereoCapture.pair_of_press` gives a press its
pair: for free-running cameras the kept pair nearest the press (:meth:`StereoCapture.pair_at`,
even when the trigger's message arrives after the next frames), for software-triggered ones
a pair fired at the press (:meth:`StereoCapture.grab_fired`), for hardware-triggered ones the
next pair.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from probescan.errors import HardwareError


@dataclass(frozen=True, eq=False)
class Frame:
    """One image from a camera.

    Attributes
    ----------
    image : ndarray of shape (H, W), uint8 or uint16
        Grey levels as the sensor delivered them (colour cameras are converted to grey).
    timestamp_s : float, s
        When the frame was taken, on the source's clock (see each back-end: the host's
        ``time.monotonic`` at delivery for UVC, the camera's clock for GenICam, the
        recording's for replay, the virtual clock for the virtual rig).
    seq : int
        The source's frame counter since ``open()``, from 0; frames dropped by the device
        leave gaps only where the device numbers its frames.
    camera : str
        The source's name (``"left"``, ``"right"``...).
    """

    image: np.ndarray
    timestamp_s: float
    seq: int
    camera: str = ""


class CameraTimeoutError(HardwareError):
    """No frame came within the timeout (one try; :func:`grab_retry` retries)."""


class EndOfRecordingError(HardwareError):
    """A replayed recording has no more frames."""


@runtime_checkable
class FrameSource(Protocol):
    """A camera: open it, grab frames, close it.

    ``grab`` raises :class:`CameraTimeoutError` when no frame arrives within
    ``timeout_s`` and :class:`~probescan.errors.HardwareError` for any other failure
    (device gone, not opened). ``open`` twice or ``close`` on a closed source is harmless.
    """

    name: str

    def open(self) -> None: ...

    def grab(self, timeout_s: float) -> Frame: ...

    def close(self) -> None: ...


def grab_retry(source: FrameSource, timeout_s: float, retries: int = 2) -> Frame:
    """``source.grab(timeout_s)``, tried again ``retries`` times on a timeout.

    Raises
    ------
    HardwareError
        After ``retries + 1`` timeouts, naming the camera, the tries and what to check.
    """
    for _ in range(retries + 1):
        try:
            return source.grab(timeout_s)
        except CameraTimeoutError:
            continue
    raise HardwareError(
        f"camera {source.name!r}: no frame in {retries + 1} tries of {timeout_s:g} s "
        "(check its cable and power, that it is not in use by another program, and for a "
        "triggered camera the trigger wiring and mode)"
    )


@dataclass(frozen=True, eq=False)
class StereoFrame:
    """A left and a right frame taken together.

    Attributes
    ----------
    left, right : Frame
    """

    left: Frame
    right: Frame

    @property
    def time_s(self) -> float:
        """The mean of the two timestamps, s."""
        return 0.5 * (self.left.timestamp_s + self.right.timestamp_s)

    @property
    def skew_s(self) -> float:
        """Right minus left timestamp, s."""
        return self.right.timestamp_s - self.left.timestamp_s


PAIR_MODES = ("timestamp", "sequence")

_MAX_CATCH_UP_GRABS = 1000

_DEFAULT_TOLERANCE_S = 0.005
"""Pairing tolerance when neither the caller nor the cameras' frame rate gives one."""


class StereoCapture:
    """Two frame sources paired into stereo frames, the last ones kept in a ring buffer.

    Parameters
    ----------
    left, right : FrameSource
    pair_by : {"timestamp", "sequence"}
        ``"timestamp"``: frames of free-running cameras on one clock are paired when their
        timestamps differ by at most ``tolerance_s``; otherwise the older frame is dropped
        and its camera grabbed again. ``"sequence"``: frames of cameras triggered by the
        same pulse are paired by equal ``seq``; the camera behind is grabbed again.
    tolerance_s : float, s, optional
        Largest timestamp difference of a pair (``pair_by="timestamp"``). Default: half
        the longer frame interval of the two cameras where both report one (``period_s``,
        known once open: free-running cameras are at most that far apart), else 5 ms.
    buffer_size : int
        Pairs kept for :meth:`pair_at`.
    timeout_s : float, s
        Timeout of each grab.
    retries : int
        Timeouts tolerated per grab before the capture fails (:func:`grab_retry`).
    max_resync : int
        Frames dropped while pairing before the capture fails (the cameras are not
        synchronised, or on different clocks).
    """

    def __init__(
        self,
        left: FrameSource,
        right: FrameSource,
        *,
        pair_by: str = "timestamp",
        tolerance_s: float | None = None,
        buffer_size: int = 8,
        timeout_s: float = 1.0,
        retries: int = 2,
        max_resync: int = 10,
    ):
        if pair_by not in PAIR_MODES:
            raise ValueError(f"pair_by must be one of {PAIR_MODES}, got {pair_by!r}")
        if buffer_size < 1:
            raise ValueError(f"buffer_size must be >= 1, got {buffer_size}")
        self.left, self.right = left, right
        self.pair_by = pair_by
        self._tolerance_given = tolerance_s
        self.tolerance_s = _DEFAULT_TOLERANCE_S if tolerance_s is None else float(tolerance_s)
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.max_resync = int(max_resync)
        self._buffer: deque[StereoFrame] = deque(maxlen=buffer_size)
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error: BaseException | None = None

    # ------------------------------------------------------------------ life cycle
    def open(self) -> None:
        self.left.open()
        try:
            self.right.open()
        except BaseException:
            self.left.close()
            raise
        if self._tolerance_given is None:
            periods = [getattr(c, "period_s", None) for c in (self.left, self.right)]
            if all(p is not None and p > 0 for p in periods):
                self.tolerance_s = 0.5 * max(periods)

    def close(self) -> None:
        self.stop()
        try:
            self.left.close()
        finally:
            self.right.close()

    def __enter__(self) -> StereoCapture:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        """Grab pairs continuously in a thread (free-running cameras), filling the buffer.

        A grabbing error stops the thread and is raised by the next :meth:`grab_latest`
        or :meth:`pair_at`.
        """
        if self._thread is not None:
            return
        self._stop.clear()
        self._error = None
        self._thread = threading.Thread(target=self._run, name="stereo-capture", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join()
        self._thread = None

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self.grab()
        except BaseException as exc:  # handed to the waiting caller
            with self._cond:
                self._error = exc
                self._cond.notify_all()

    # ------------------------------------------------------------------ pairing
    def grab(self) -> StereoFrame:
        """Grab one frame from each camera, pair them, keep the pair in the buffer.

        Raises
        ------
        HardwareError
            A camera timed out ``retries + 1`` times, or no pair was found within
            ``max_resync`` dropped frames (the message gives the last difference).
        """
        left = grab_retry(self.left, self.timeout_s, self.retries)
        right = grab_retry(self.right, self.timeout_s, self.retries)
        for _ in range(self.max_resync):
            if self._paired(left, right):
                break
            if self._behind(left, right):
                left = grab_retry(self.left, self.timeout_s, self.retries)
            else:
                right = grab_retry(self.right, self.timeout_s, self.retries)
        else:
            if not self._paired(left, right):
                raise HardwareError(self._unpaired_message(left, right))
        pair = StereoFrame(left, right)
        if self.pair_by == "sequence":
            self._check_intervals(pair)
        with self._cond:
            self._buffer.append(pair)
            self._cond.notify_all()
        return pair

    def _check_intervals(self, pair: StereoFrame) -> None:
        """Equal frame numbers must also be equally far from the previous pair on each
        camera's own clock (one trigger each), else the numbering slipped."""
        with self._cond:
            previous = self._buffer[-1] if self._buffer else None
        if previous is None or pair.left.seq - previous.left.seq <= 0:
            return
        dl = pair.left.timestamp_s - previous.left.timestamp_s
        dr = pair.right.timestamp_s - previous.right.timestamp_s
        if abs(dl - dr) > self.tolerance_s:
            raise HardwareError(
                f"cameras {self.left.name!r} and {self.right.name!r}: frames "
                f"{pair.left.seq} are {dl * 1e3:.1f} and {dr * 1e3:.1f} ms after the previous "
                "pair on each camera's clock: the cameras' frame numbers slipped (a trigger "
                "one of them missed?)"
            )

    @property
    def software_triggered(self) -> bool:
        """Whether both cameras are fired by the host (``software_trigger`` and ``fire``)."""
        return all(getattr(c, "software_trigger", False) for c in (self.left, self.right))

    def pair_of_press(self, time_s: float) -> StereoFrame:
        """The pair for a button press at ``time_s`` (on the cameras' clock when
        free-running): free-running cameras, the kept pair nearest it (:meth:`pair_at`);
        software-triggered ones, a pair fired now (:meth:`grab_fired`); hardware-triggered
        ones, the next pair (:meth:`grab`), the press's own pulse."""
        if self.pair_by == "timestamp":
            return self.pair_at(time_s)
        if self.software_triggered:
            return self.grab_fired()
        return self.grab()

    def grab_fired(self) -> StereoFrame:
        """Fire both software-triggered cameras and pair the two frames of that trigger.

        Frames already queued are dropped first (taken before the trigger), then each
        camera is fired and its next frame taken: the pair is the two frames of one
        trigger whatever the device numbered them. A camera whose frame does not come
        (an incomplete buffer the producer dropped) has both fired again, up to
        ``retries`` times.

        Raises
        ------
        HardwareError
            No pair after ``retries + 1`` triggers, or a camera failed.
        """
        cams = (self.left, self.right)
        for _ in range(self.retries + 1):
            for cam in cams:
                cam.drop_stale()
            for cam in cams:
                cam.fire()
            try:
                left, right = (cam.grab(self.timeout_s) for cam in cams)
            except CameraTimeoutError:
                continue
            pair = StereoFrame(left, right)
            with self._cond:
                self._buffer.append(pair)
                self._cond.notify_all()
            return pair
        raise HardwareError(
            f"cameras {self.left.name!r} and {self.right.name!r}: no pair in "
            f"{self.retries + 1} software triggers of {self.timeout_s:g} s (check that both "
            "are in software-trigger mode and their exposure is shorter than the timeout)"
        )

    def _paired(self, left: Frame, right: Frame) -> bool:
        if self.pair_by == "sequence":
            return left.seq == right.seq
        return abs(left.timestamp_s - right.timestamp_s) <= self.tolerance_s

    def _behind(self, left: Frame, right: Frame) -> bool:
        if self.pair_by == "sequence":
            return left.seq < right.seq
        return left.timestamp_s < right.timestamp_s

    def _unpaired_message(self, left: Frame, right: Frame) -> str:
        if self.pair_by == "sequence":
            what = f"frame numbers {left.seq} and {right.seq}"
        else:
            dt_ms = (right.timestamp_s - left.timestamp_s) * 1e3
            what = f"timestamps {dt_ms:+.1f} ms apart (tolerance {self.tolerance_s * 1e3:.1f} ms)"
        return (
            f"cameras {self.left.name!r} and {self.right.name!r} do not pair after "
            f"{self.max_resync} dropped frames: {what}; are they synchronised and on one clock?"
        )

    @property
    def buffered(self) -> tuple[StereoFrame, ...]:
        """The pairs in the ring buffer, oldest first."""
        with self._cond:
            return tuple(self._buffer)

    def grab_latest(self) -> StereoFrame:
        """A new pair: grabbed now, or with :meth:`start`, the next one the thread makes."""
        if self._thread is None:
            return self.grab()
        with self._cond:
            n = len(self._buffer)
            newest = self._buffer[-1] if n else None
            if not self._cond.wait_for(
                lambda: (
                    self._error is not None or (self._buffer and self._buffer[-1] is not newest)
                ),
                timeout=self._wait_limit_s(),
            ):
                raise HardwareError(self._no_pair_message())
            self._raise_thread_error()
            return self._buffer[-1]

    def pair_at(self, time_s: float) -> StereoFrame:
        """The kept pair nearest ``time_s`` (a trigger's time, on the cameras' clock).

        Waits (grabbing, or for the thread of :meth:`start`) until a pair at or after
        ``time_s`` has arrived, so the nearest one is known, then picks it from the ring
        buffer: a press that reaches the software after the next frames still gets the
        frames of its moment, as long as it is no more than ``buffer_size`` frames late.

        Raises
        ------
        HardwareError
            A camera failed, or the press is older than every kept pair by more than one
            frame interval (the buffer is too short for the trigger's delay).
        """
        if self._thread is None:
            for _ in range(_MAX_CATCH_UP_GRABS):
                if self._buffer and self._buffer[-1].time_s >= time_s:
                    break
                self.grab()
            else:
                raise HardwareError(
                    f"cameras {self.left.name!r} and {self.right.name!r}: "
                    f"{_MAX_CATCH_UP_GRABS} pairs grabbed and none reaches the trigger's time "
                    f"{time_s:.3f} s (newest {self._buffer[-1].time_s:.3f} s): are the trigger "
                    "and the cameras on one clock?"
                )
            pairs = tuple(self._buffer)
        else:
            with self._cond:
                if not self._cond.wait_for(
                    lambda: (
                        self._error is not None
                        or (self._buffer and self._buffer[-1].time_s >= time_s)
                    ),
                    timeout=self._wait_limit_s(),
                ):
                    raise HardwareError(self._no_pair_message())
                self._raise_thread_error()
                pairs = tuple(self._buffer)
        best = min(pairs, key=lambda p: abs(p.time_s - time_s))
        if best is pairs[0] and len(pairs) > 1 and time_s < pairs[0].time_s:
            interval = (pairs[-1].time_s - pairs[0].time_s) / (len(pairs) - 1)
            if pairs[0].time_s - time_s > interval:
                raise HardwareError(
                    f"the trigger at {time_s:.3f} s is {pairs[0].time_s - time_s:.3f} s older "
                    f"than the oldest kept stereo pair: the trigger's delay exceeds the "
                    f"ring buffer of {len(pairs)} pairs"
                )
        return best

    def _wait_limit_s(self) -> float:
        return (self.retries + 1) * self.timeout_s * (self.max_resync + 2)

    def _raise_thread_error(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            self._thread = None
            raise error

    def _no_pair_message(self) -> str:
        return (
            f"cameras {self.left.name!r} and {self.right.name!r}: no stereo pair within "
            f"{self._wait_limit_s():g} s"
        )


Clock = Callable[[], float]
"""A clock in seconds (``time.monotonic`` for real devices)."""
