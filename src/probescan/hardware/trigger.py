"""Trigger sources: the wireless button on a serial port, the keyboard, and the virtual rig's.

Every source has the same two methods (:class:`TriggerSource`): ``wait(timeout_s)`` returns the
next :class:`TriggerEvent` or ``None`` when none came in time, and ``close()``. Events are
stamped with ``time.monotonic()`` when they arrive (a reading thread does it for the serial
port, so the stamp does not depend on when the caller asks), which is the clock the cameras'
frames are paired against.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import IO, Protocol, runtime_checkable

from probescan.errors import InputError
from probescan.hardware.trigger_protocol import (
    MAX_LINE_LENGTH,
    PROTOCOL_VERSION,
    RECEIVER_REPEAT_WINDOW_MS,
    SEQ_MODULUS,
    HelloLine,
    parse_line,
    press_latency_s,
    seq_step,
)

_log = logging.getLogger(__name__)


def _wall_time_now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


@dataclass(frozen=True)
class TriggerEvent:
    """One trigger (a button press).

    Attributes
    ----------
    seq : int
        The source's press counter: 1 for the first press, +1 per press, 65535 wraps to 0
        (the handle's firmware counts so too).
    time_s : float
        ``time.monotonic()`` when the event reached this process, seconds.
    source : str
        Which source: ``"serial:/dev/ttyACM0"``, ``"keyboard"``, ``"virtual"``.
    wall_time : str
        The same moment as ISO 8601 UTC wall-clock time, for journals and humans.
    latency_s : float
        Estimated seconds from the press itself to ``time_s`` (the button was pressed at
        ``time_s - latency_s``): for the radio button debounce, air time and serial line,
        102 ms, or 190 ms and more when the first copies were lost; 0 for the other sources.
    handle : int or None
        The radio handle's id (0-255) for the serial receiver; None for the other sources.
    """

    seq: int
    time_s: float
    source: str
    wall_time: str = field(default_factory=_wall_time_now)
    latency_s: float = 0.0
    handle: int | None = None


@runtime_checkable
class TriggerSource(Protocol):
    """What the acquisition loop needs from a trigger."""

    def wait(self, timeout_s: float) -> TriggerEvent | None:
        """The next event, or ``None`` when none arrived within ``timeout_s`` seconds."""
        ...

    def close(self) -> None:
        """Release the device; further ``wait`` calls return ``None`` at once."""
        ...


class _EventQueue:
    """A thread-safe FIFO of events with a timed ``get``, shared by the sources."""

    def __init__(self) -> None:
        self._events: deque[TriggerEvent] = deque()
        self._cond = threading.Condition()
        self.closed = False

    def put(self, event: TriggerEvent) -> None:
        with self._cond:
            self._events.append(event)
            self._cond.notify_all()

    def get(self, timeout_s: float, deadline_hint: float | None = None) -> TriggerEvent | None:
        """Pop the oldest event, waiting up to ``timeout_s`` (or until ``deadline_hint``)."""
        deadline = time.monotonic() + max(0.0, timeout_s)
        with self._cond:
            while not self._events and not self.closed:
                until = deadline if deadline_hint is None else min(deadline, deadline_hint)
                remaining = until - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)
            return self._events.popleft() if self._events and not self.closed else None

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()


class VirtualTrigger:
    """The virtual rig's button: presses at scripted times and/or by :meth:`press`.

    Parameters
    ----------
    times_s : iterable of float
        Seconds after construction at which the button is pressed (sorted here).
    source : str
        The ``source`` of the events.
    clock : callable, optional
        The clock events are stamped on; default ``time.monotonic``.
    sleep : callable, optional
        ``sleep(seconds)`` on ``clock``, for a virtual clock
        (:class:`~probescan.hardware.virtual_clock.VirtualClock`): :meth:`wait` then
        sleeps on it up to the next scripted press and never waits in wall time (presses
        by :meth:`press` from another thread are seen at the next ``wait``). Default: wait
        in wall time.
    """

    def __init__(
        self,
        times_s: Iterable[float] = (),
        *,
        source: str = "virtual",
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
    ):
        self._clock, self._sleep = clock, sleep
        self._t0 = clock()
        self._script = deque(sorted(float(t) for t in times_s))
        self._queue = _EventQueue()
        self._lock = threading.Lock()
        self._seq = 0
        self.source = source

    @property
    def remaining(self) -> int:
        """Scripted presses not yet delivered."""
        return len(self._script)

    def press(self) -> TriggerEvent:
        """Press the button now; the event is queued for :meth:`wait` and returned."""
        return self._emit(self._clock())

    def wait(self, timeout_s: float) -> TriggerEvent | None:
        if self._sleep is not None:
            return self._wait_virtual(max(0.0, timeout_s))
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            self._release_due()
            due = self._t0 + self._script[0] if self._script else None
            event = self._queue.get(deadline - time.monotonic(), deadline_hint=due)
            if event is not None or self._queue.closed:
                return event
            if time.monotonic() >= deadline:
                return None

    def close(self) -> None:
        self._queue.close()

    def _wait_virtual(self, timeout_s: float) -> TriggerEvent | None:
        self._release_due()
        event = self._queue.get(0.0)
        if event is not None or self._queue.closed:
            return event
        now = self._clock()
        if self._script and self._t0 + self._script[0] - now <= timeout_s:
            self._sleep(max(0.0, self._t0 + self._script[0] - now))
            self._emit(self._t0 + self._script.popleft())  # the press slept up to
        else:
            self._sleep(timeout_s)
        self._release_due()
        return self._queue.get(0.0)

    def _release_due(self) -> None:
        now = self._clock()
        while self._script and self._t0 + self._script[0] <= now:
            self._emit(self._t0 + self._script.popleft())

    def _emit(self, time_s: float) -> TriggerEvent:
        with self._lock:
            self._seq = (self._seq + 1) % SEQ_MODULUS
            event = TriggerEvent(seq=self._seq, time_s=time_s, source=self.source)
        self._queue.put(event)
        return event


class KeyboardTrigger:
    """A press per line (Enter) read from a text stream, by default standard input.

    A daemon thread reads the stream, so a blocked read never holds up :meth:`close`; at end
    of stream no more events come.
    """

    def __init__(self, stream: IO[str] | None = None, *, source: str = "keyboard"):
        self._stream = sys.stdin if stream is None else stream
        self._queue = _EventQueue()
        self._seq = 0
        self.source = source
        self._thread = threading.Thread(target=self._read, name="keyboard-trigger", daemon=True)
        self._thread.start()

    def wait(self, timeout_s: float) -> TriggerEvent | None:
        return self._queue.get(timeout_s)

    def close(self) -> None:
        self._queue.close()

    def _read(self) -> None:
        for _line in iter(self._stream.readline, ""):
            if self._queue.closed:
                return
            self._seq = (self._seq + 1) % SEQ_MODULUS
            self._queue.put(
                TriggerEvent(seq=self._seq, time_s=time.monotonic(), source=self.source)
            )


@dataclass
class SerialStats:
    """What a :class:`SerialTrigger` has seen so far (counts since it was made)."""

    events: int = 0
    duplicates: int = 0
    lost: int = 0
    restarts: int = 0
    bad_lines: int = 0
    late_copies: int = 0
    connects: int = 0
    hello: HelloLine | None = None


class SerialTrigger:
    """The wireless button's receiver on a serial port (pyserial), robust to a flaky link.

    A reading thread opens the port, reads lines, parses them
    (:mod:`probescan.hardware.trigger_protocol`) and queues one event per press. It survives:

    - a missing or unplugged port: one message, then it retries with back-off (0.1 s doubling
      to ``max_backoff_s``) and reconnects when the port comes back;
    - garbage bytes and partial or overlong lines: skipped (counted in ``stats.bad_lines``);
    - duplicates, per handle (a receiver hears up to four): a line repeating the last
      ``seq`` of its handle within ``duplicate_window_s`` and within the receiver's own
      repeat window on its clock (``rx_ms``, :data:`RECEIVER_REPEAT_WINDOW_MS`) is the same
      press reported again, dropped and counted in ``stats.duplicates``;
    - restarts: a handle switched off and on counts from 1 again; a ``seq`` that goes
      back, or repeats after the receiver's window, is a new press of a restarted handle
      (reported, counted in ``stats.restarts``), never silenced;
    - lost presses: a jump in a handle's ``seq`` is reported, counted in ``stats.lost``.

    Parameters
    ----------
    port : str
        The device path, e.g. ``/dev/ttyACM0`` (a symlink such as /dev/serial/by-id/... is
        best: it survives replugging into another USB socket).
    baud : int
        Line speed; the receiver firmware uses 115200.
    on_status : callable of str, optional
        Called with each human-readable status change (missing port, connected, receiver
        firmware, disconnected, lost presses); default: the module's logger at WARNING/INFO.
    duplicate_window_s : float
        Seconds within which a repeated ``seq`` is a duplicate.
    max_backoff_s : float
        Longest wait between two attempts to open the port.
    """

    def __init__(
        self,
        port: str,
        baud: int = 115200,
        *,
        on_status: Callable[[str], None] | None = None,
        duplicate_window_s: float = 2.0,
        max_backoff_s: float = 2.0,
    ):
        self.port = str(port)
        self.baud = int(baud)
        self.source = f"serial:{self.port}"
        self.stats = SerialStats()
        self._on_status = on_status or _log.warning
        self._duplicate_window_s = float(duplicate_window_s)
        self._max_backoff_s = float(max_backoff_s)
        self._queue = _EventQueue()
        self._stop = threading.Event()
        # per handle: (seq, time_s, rx_ms) of its last event
        self._last: dict[int, tuple[int, float, int]] = {}
        self._serial = None
        self._thread = threading.Thread(target=self._run, name="serial-trigger", daemon=True)
        self._thread.start()

    @property
    def connected(self) -> bool:
        """Whether the port is open now."""
        return self._serial is not None

    def wait(self, timeout_s: float) -> TriggerEvent | None:
        return self._queue.get(timeout_s)

    def close(self) -> None:
        self._stop.set()
        self._queue.close()
        self._thread.join(timeout=2.0)

    # The reading thread ---------------------------------------------------------------

    def _run(self) -> None:
        import serial

        backoff = 0.1
        missing_reported = False
        while not self._stop.is_set():
            try:
                port = serial.Serial(self.port, self.baud, timeout=0.05, exclusive=True)
            except (serial.SerialException, OSError, ValueError) as exc:
                if not missing_reported:
                    self._on_status(f"{self.port}: cannot open ({_reason(exc)}); retrying")
                    missing_reported = True
                self._stop.wait(backoff)
                backoff = min(2 * backoff, self._max_backoff_s)
                continue
            self._serial = port
            self.stats.connects += 1
            self._on_status(f"{self.port}: connected at {self.baud} baud")
            backoff, missing_reported = 0.1, False
            try:
                self._read_lines(port)
            except (serial.SerialException, OSError) as exc:
                if not self._stop.is_set():
                    self._on_status(f"{self.port}: disconnected ({_reason(exc)}); reconnecting")
                    missing_reported = True
            finally:
                self._serial = None
                try:
                    port.close()
                except (serial.SerialException, OSError):
                    pass

    def _read_lines(self, port) -> None:
        buffer = b""
        while not self._stop.is_set():
            chunk = port.read(max(1, port.in_waiting))
            if not chunk:
                continue
            now = time.monotonic()
            buffer += chunk
            *lines, buffer = buffer.split(b"\n")
            for line in lines:
                self._handle_line(line, now)
            if len(buffer) > MAX_LINE_LENGTH:  # no newline in sight: garbage
                self.stats.bad_lines += 1
                start = buffer.rfind(b"$")
                buffer = buffer[start:] if start > 0 else b""

    def _handle_line(self, raw: bytes, now: float) -> None:
        start = raw.rfind(b"$")  # a line begins at its last '$'; before it is noise
        if start < 0:
            if raw.strip():
                self.stats.bad_lines += 1
            return
        if start > 0 and raw[:start].strip():
            self.stats.bad_lines += 1
        try:
            message = parse_line(raw[start:])
        except InputError:
            self.stats.bad_lines += 1
            return
        if isinstance(message, HelloLine):
            self.stats.hello = message
            note = "" if message.protocol == PROTOCOL_VERSION else " (unsupported protocol)"
            self._on_status(
                f"{self.port}: receiver {message.name} {message.firmware_version}, protocol "
                f"{message.protocol}{note}"
            )
            return
        handle = message.handle
        last = self._last.get(handle)
        if last is not None:
            last_seq, last_time, last_rx = last
            step = seq_step(last_seq, message.seq)
            rx_apart_ms = (message.receiver_ms - last_rx) % (1 << 32)
            if step == 0 and now - last_time <= self._duplicate_window_s and (
                rx_apart_ms < RECEIVER_REPEAT_WINDOW_MS
            ):
                self.stats.duplicates += 1
                return
            if step == 0 or step >= SEQ_MODULUS // 2:
                self.stats.restarts += 1
                self._on_status(
                    f"{self.port}: handle {handle} restarted (seq {message.seq} after "
                    f"{last_seq})"
                )
            elif step > 1:
                self.stats.lost += step - 1
                self._on_status(
                    f"{self.port}: handle {handle}: {step - 1} press(es) lost between seq "
                    f"{last_seq} and {message.seq}"
                )
        if message.copy:
            self.stats.late_copies += 1
        self._last[handle] = (message.seq, now, message.receiver_ms)
        self.stats.events += 1
        latency_s = press_latency_s(message.copy, len(raw) - start + 1, self.baud)
        self._queue.put(
            TriggerEvent(seq=message.seq, time_s=now, source=self.source, latency_s=latency_s,
                         handle=handle)  # fmt: skip
        )


def _reason(exc: BaseException) -> str:
    errno_text = getattr(exc, "strerror", None)
    return " ".join(str(errno_text or exc).split()) or type(exc).__name__
