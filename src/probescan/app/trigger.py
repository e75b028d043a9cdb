"""Trigger workflows: watch a trigger source and hand each event to the caller.

``probescan trigger monitor`` is :func:`monitor_serial`; the acquisition loop uses the sources
of :mod:`probescan.hardware.trigger` directly.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from probescan.errors import HardwareError
from probescan.hardware.trigger import SerialStats, SerialTrigger, TriggerEvent, TriggerSource

_POLL_S = 0.2


@dataclass(frozen=True)
class MonitorResult:
    """What a monitoring run saw."""

    events: tuple[TriggerEvent, ...]
    seconds: float
    stats: SerialStats | None = None


def event_to_dict(event: TriggerEvent) -> dict[str, Any]:
    """An event as the JSON object ``trigger monitor --json`` prints (``seq``, ``time``...)."""
    return {
        "seq": event.seq,
        "handle": event.handle,
        "time": event.time_s,
        "latency": event.latency_s,
        "wall_time": event.wall_time,
        "source": event.source,
    }


def monitor(
    source: TriggerSource,
    *,
    count: int | None = None,
    timeout_s: float | None = None,
    on_event: Callable[[TriggerEvent], None] | None = None,
) -> tuple[TriggerEvent, ...]:
    """Wait for events from ``source``, calling ``on_event`` for each as it comes.

    Parameters
    ----------
    source : TriggerSource
        Where the events come from (not closed here).
    count : int, optional
        Stop after this many events; default: run until ``timeout_s`` or an interrupt.
    timeout_s : float, optional
        Stop after this many seconds; default: no limit.

    Returns
    -------
    tuple of TriggerEvent
        The events, in arrival order.

    Raises
    ------
    HardwareError
        When ``count`` events did not come within ``timeout_s``.
    """
    if count is not None and count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    start = time.monotonic()
    deadline = None if timeout_s is None else start + timeout_s
    events: list[TriggerEvent] = []
    while count is None or len(events) < count:
        wait_s = _POLL_S if deadline is None else min(_POLL_S, deadline - time.monotonic())
        if wait_s <= 0:
            if count is not None:
                raise HardwareError(
                    f"trigger: {len(events)} of {count} events within {timeout_s:g} s "
                    "(is the receiver plugged in and the handle in range?)"
                )
            break
        event = source.wait(wait_s)
        if event is not None:
            events.append(event)
            if on_event is not None:
                on_event(event)
    return tuple(events)


def monitor_serial(
    port: str,
    *,
    baud: int = 115200,
    count: int | None = None,
    timeout_s: float | None = None,
    on_event: Callable[[TriggerEvent], None] | None = None,
    on_status: Callable[[str], None] | None = None,
) -> MonitorResult:
    """:func:`monitor` on the receiver at ``port``; a missing port is retried until the timeout.

    ``on_status`` gets the port's status changes (missing, connected, the receiver's firmware,
    disconnected, lost presses) as one-line messages.

    Raises
    ------
    HardwareError
        Naming ``port``: it could not be opened at all before ``timeout_s`` (missing, not
        a serial device: with the reason), or ``count`` presses did not come in time.
    """
    start = time.monotonic()
    statuses: list[str] = []

    def status(message: str) -> None:
        statuses.append(message)
        if on_status is not None:
            on_status(message)

    trigger = SerialTrigger(port, baud, on_status=status)
    try:
        try:
            events = monitor(trigger, count=count, timeout_s=timeout_s, on_event=on_event)
        finally:
            trigger.close()
    except HardwareError as exc:
        why = _never_opened(trigger, statuses) or str(exc).removeprefix("trigger: ")
        raise HardwareError(f"trigger {port}: {why}") from None
    never = _never_opened(trigger, statuses)
    if never:
        raise HardwareError(f"trigger {port}: {never}")
    return MonitorResult(events=events, seconds=time.monotonic() - start, stats=trigger.stats)


def _never_opened(trigger: SerialTrigger, statuses: list[str]) -> str:
    """Why the port was never opened during the run ("" when it was)."""
    if trigger.stats.connects:
        return ""
    reasons = [m.split("cannot open (", 1)[1] for m in statuses if "cannot open (" in m]
    reason = f" ({reasons[0].removesuffix('; retrying').removesuffix(')')})" if reasons else ""
    return f"could not be opened{reason}: is it the receiver's serial port, plugged in?"
