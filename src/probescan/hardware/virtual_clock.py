"""A manual clock for the virtual rig: time advances only when someone sleeps on it.

Virtual cameras, the virtual projector and a workflow's pacing share one, so a paced
capture on the virtual rig is deterministic and takes no wall time.
"""

from __future__ import annotations

import threading


class VirtualClock:
    """Seconds since 0, advanced by :meth:`sleep` (thread-safe)."""

    def __init__(self, start_s: float = 0.0):
        self._t = float(start_s)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def sleep(self, duration_s: float) -> None:
        if duration_s < 0:
            raise ValueError(f"cannot sleep a negative time ({duration_s} s)")
        with self._lock:
            self._t += float(duration_s)
