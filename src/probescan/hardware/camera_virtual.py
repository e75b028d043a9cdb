"""The virtual rig's cameras: a render function behind the camera Protocol.

A :class:`VirtualCamera` takes frame ``k`` at ``t0 + k * period_s`` (``t0`` the clock's
time at ``open``) and gets its image from ``render(seq, time_s)``, for instance a view
of :mod:`probescan.sim` lit by whatever the virtual projector shows at that time. Like a
free-running camera with a one-frame buffer (V4L2 with one buffer, GenICam's
"NewestOnly"), a grab returns the newest frame already taken and not yet delivered, or
waits (sleeps on the clock) for the next one; older undelivered frames are lost. On a
:class:`~probescan.hardware.virtual_clock.VirtualClock` the timestamps are exact and nothing
waits in wall time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from probescan.errors import HardwareError
from probescan.hardware.camera import CameraTimeoutError, Clock, Frame
from probescan.hardware.projector import VirtualProjector

Render = Callable[[int, float], np.ndarray]
"""``render(seq, time_s) -> image (H, W)``: the frame taken at ``time_s``."""


class VirtualCamera:
    """A camera that renders its frames.

    Parameters
    ----------
    render : callable
        ``render(seq, time_s)`` returning a grey image (H, W) uint8 or uint16; ``time_s`` is
        the end of the frame's exposure.
    name : str
    period_s : float, s
        Frame interval (1 / frame rate).
    clock : callable, optional
        The clock frames are timed on; default ``time.monotonic`` (waits in wall time).
    sleep : callable, optional
        ``sleep(seconds)`` matching the clock; default ``time.sleep``.
    dropouts : set of int, optional
        Frame numbers that never arrive (their grab times out): fault injection for tests
        of the retry path.
    """

    def __init__(
        self,
        render: Render,
        *,
        name: str = "virtual",
        period_s: float = 1 / 30,
        clock: Clock = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        dropouts: set[int] | frozenset[int] = frozenset(),
    ):
        if period_s <= 0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        self.render = render
        self.name = name
        self.period_s = float(period_s)
        self._clock, self._sleep = clock, sleep
        self.dropouts = frozenset(dropouts)
        self._t0: float | None = None
        self._next = 0

    genlock: VirtualCamera | None = None
    """A camera this one shares its trigger with (:func:`genlock`): the one opened second
    takes the first one's frame times, as two cameras on one trigger line do."""

    def open(self) -> None:
        if self._t0 is None:
            peer = self.genlock
            self._t0 = peer._t0 if peer is not None and peer._t0 is not None else self._clock()
            self._next = 0

    def grab(self, timeout_s: float) -> Frame:
        """The newest undelivered frame, waiting for the next one if there is none.

        Raises
        ------
        CameraTimeoutError
            The next frame is more than ``timeout_s`` away, or is a dropout (the clock
            then advances by ``timeout_s``, as a real wait would).
        """
        if self._t0 is None:
            raise HardwareError(f"camera {self.name!r}: grab before open")
        now = self._clock()
        # the newest frame already taken and not yet delivered, else the next one
        k = max(self._next, math.floor((now - self._t0) / self.period_s + 1e-9))
        t = self._t0 + k * self.period_s
        if t - now > timeout_s or k in self.dropouts:
            self._sleep(timeout_s)
            self._next = k + 1 if k in self.dropouts else k
            raise CameraTimeoutError(f"camera {self.name!r}: no frame within {timeout_s:g} s")
        if t > now:
            self._sleep(t - now)
        self._next = k + 1
        image = np.asarray(self.render(k, t))
        return Frame(image, t, k, self.name)

    def close(self) -> None:
        self._t0 = None


def genlock(left: VirtualCamera, right: VirtualCamera) -> tuple[VirtualCamera, VirtualCamera]:
    """Put two virtual cameras on one trigger: whichever opens second exposes its frames at
    the first one's times, so a stereo pair's timestamps agree exactly however long the
    host took between the two opens (a loaded machine).

    Returns
    -------
    (left, right), the same cameras.
    """
    left.genlock, right.genlock = right, left
    return left, right


def pattern_lit_render(
    patterns: Sequence[np.ndarray],
    images: Sequence[np.ndarray],
    projector: VirtualProjector,
    *,
    exposure_s: float,
    dark: np.ndarray,
) -> Render:
    """A render function for a :class:`VirtualCamera` that sees what ``projector`` shows.

    The camera's view of each pattern is rendered beforehand (``images[k]`` under
    ``patterns[k]``, e.g. one camera of :func:`~probescan.sim.scan.render_scan`); a frame
    is the blend of the views of the patterns on the wall during its exposure
    (``[time_s - exposure_s, time_s]``, :meth:`VirtualProjector.on_during`), weighted by
    the time each was on, and ``dark`` for the time nothing was: the scene's light is
    linear in the projected light, so a pattern that changes during an exposure gives
    the mix a real camera would record.

    Raises
    ------
    HardwareError
        (at a grab) The projector shows an image that is none of ``patterns``.
    """
    if len(patterns) != len(images):
        raise ValueError(f"{len(patterns)} patterns but {len(images)} images")
    views = {
        np.asarray(p).tobytes(): np.asarray(im, np.float64)
        for p, im in zip(patterns, images, strict=True)
    }
    dark_f = np.asarray(dark, np.float64)
    dtype = np.asarray(dark).dtype
    top = np.iinfo(dtype).max

    def render(seq: int, time_s: float) -> np.ndarray:
        parts = projector.on_during(time_s - exposure_s, time_s)
        total = dark_f * (1.0 - sum(w for _, w in parts))
        for pattern, weight in parts:
            view = views.get(pattern.tobytes())
            if view is None:
                raise HardwareError("virtual camera: the projector shows an unknown pattern")
            total = total + weight * view
        return np.clip(np.rint(total), 0, top).astype(dtype)

    return render
