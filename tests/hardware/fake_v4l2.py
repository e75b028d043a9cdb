"""A UVC camera as OpenCV's V4L2 back-end and the uvcvideo driver present it, on a virtual
clock: the behaviour the real ones have, for tests of :class:`OpenCVCamera` (read against
OpenCV's ``modules/videoio/src/cap_v4l.cpp`` and the kernel's uvcvideo).

- It opens at 640x480 YUYV, 30 frames/s, with a queue of 4 buffers.
- ``set(FOURCC)`` changes the pixel format and snaps the size to the nearest the format
  offers; the size applies once width *and* height are set, snapped to the nearest the
  format offers (``set`` still returns True: the caller must read back); ``FPS`` snaps to
  the nearest rate of the mode; ``BUFFERSIZE`` takes 1-10; ``READ_TIMEOUT_MSEC`` is not a
  V4L2 property and returns False; a control the camera lacks returns False.
- The stream starts at the first ``read()`` (``VIDIOC_STREAMON``): when the USB bus's
  isochronous bandwidth is taken, it fails at once ("No space left on device") and
  ``read()`` returns False, as it does for every later read. The first frame is skipped
  (OpenCV drops it: it is often corrupt).
- Frame k starts at ``t0 + k * period`` and is complete a period later; it goes into a
  free buffer, or is dropped when all are full. ``read()`` hands out the *oldest* filled
  buffer, waiting for the next frame when there is none; a wait longer than
  ``OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT`` seconds (default 10, read at the first wait)
  returns False after that long. ``CAP_PROP_POS_MSEC`` is the last buffer's timestamp,
  the start of its frame on ``CLOCK_MONOTONIC`` (the clock here), in ms, plus
  ``clock_offset_s`` for a driver on another clock.
"""

from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from probescan.hardware.camera_opencv import SELECT_TIMEOUT_ENV, fourcc_code, fourcc_text

USB2_ISO_BYTES_PER_S = 3 * 1024 * 8000
"""A USB 2 bus's isochronous bandwidth: 3 packets of 1024 bytes per 125 us microframe."""

BYTES_PER_PIXEL = {"YUYV": 2.0, "MJPG": 0.3}
"""The bandwidth a stream reserves per pixel and frame (MJPG: what a camera typically asks)."""

WEBCAM_MODES = {
    "YUYV": ((640, 480, (30.0, 15.0)), (1280, 720, (10.0, 5.0)), (1600, 1200, (5.0,))),
    "MJPG": ((640, 480, (30.0, 15.0)), (1280, 720, (30.0, 15.0)), (1600, 1200, (15.0,))),
}
"""What a typical UVC webcam offers: (width, height, frame rates) per pixel format."""


class UsbBus:
    """One USB 2 controller's isochronous bandwidth, shared by the cameras on it."""

    def __init__(self, bytes_per_s: float = USB2_ISO_BYTES_PER_S):
        self.capacity = float(bytes_per_s)
        self.reserved = 0.0


@dataclass
class _State:
    fourcc: str = "YUYV"
    width: int = 640
    height: int = 480
    fps: float = 30.0
    buffers: int = 4


class FakeV4L2Capture:
    """``cv2.VideoCapture(device, cv2.CAP_V4L2)`` on a UVC camera (see the module).

    Parameters
    ----------
    device : int or str
    api : int
    clock : VirtualClock
    bus : UsbBus, optional
        The controller it is plugged into (default: a bus of its own).
    modes : dict
        What the camera offers (default :data:`WEBCAM_MODES`).
    controls : set of int
        The ``CAP_PROP_*`` controls it has.
    clock_offset_s : float
        Added to its timestamps (a driver on another clock).
    stall_after : int, optional
        No frame is taken after this many (a camera that stops).
    opened : bool
    render : callable, optional
        ``render(k, start_s) -> (H, W) uint8``: frame k's grey image (default: all ``k % 256``).
    """

    def __init__(self, device, api, *, clock, bus=None, modes=None,
                 controls=(cv2.CAP_PROP_AUTO_EXPOSURE, cv2.CAP_PROP_EXPOSURE),
                 clock_offset_s=0.0, stall_after=None, opened=True, render=None):  # fmt: skip
        self.device, self.api, self.clock = device, api, clock
        self.bus = bus or UsbBus()
        self.modes = modes or WEBCAM_MODES
        self.controls = set(controls)
        self.clock_offset_s, self.stall_after, self.opened = clock_offset_s, stall_after, opened
        self.render = render
        self.state = _State()
        self.props: dict[int, float] = {}
        self.set_calls: list[tuple[int, float]] = []
        self._pending: dict[str, int] = {}
        self._streaming = False
        self._reserved = 0.0
        self._t0 = 0.0
        self._next_k = 0  # the next frame to complete
        self._queue: deque[int] = deque()
        self._last_k: int | None = None
        self._select_timeout_s: float | None = None
        self.released = False
        self.unplugged = False

    # ------------------------------------------------------------------ properties
    def isOpened(self):
        return self.opened

    def set(self, prop, value):
        self.set_calls.append((prop, value))
        s = self.state
        if prop == cv2.CAP_PROP_FOURCC:
            text = fourcc_text(value)
            if text not in self.modes:
                return False
            s.fourcc = text
            s.width, s.height = self._nearest_size(s.width, s.height)
            s.fps = self._nearest_fps(s.fps)
            return True
        if prop in (cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT):
            key = "w" if prop == cv2.CAP_PROP_FRAME_WIDTH else "h"
            self._pending[key] = round(value)
            if len(self._pending) == 2:  # OpenCV applies the size once both are set
                s.width, s.height = self._nearest_size(self._pending["w"], self._pending["h"])
                s.fps = self._nearest_fps(s.fps)
                self._pending.clear()
            return True
        if prop == cv2.CAP_PROP_FPS:
            s.fps = self._nearest_fps(value)
            return True
        if prop == cv2.CAP_PROP_BUFFERSIZE:
            if not 1 <= round(value) <= 10:
                return False
            s.buffers = round(value)
            return True
        if prop in self.controls:
            self.props[prop] = value
            return True
        return False  # READ_TIMEOUT_MSEC and controls the camera lacks

    def get(self, prop):
        s = self.state
        if prop == cv2.CAP_PROP_FRAME_WIDTH:
            return float(s.width)
        if prop == cv2.CAP_PROP_FRAME_HEIGHT:
            return float(s.height)
        if prop == cv2.CAP_PROP_FPS:
            return float(s.fps)
        if prop == cv2.CAP_PROP_FOURCC:
            return float(fourcc_code(s.fourcc))
        if prop == cv2.CAP_PROP_BUFFERSIZE:
            return float(s.buffers)
        if prop == cv2.CAP_PROP_POS_MSEC:
            if self._last_k is None:
                return 0.0
            return (self.frame_start_s(self._last_k) + self.clock_offset_s) * 1e3
        return self.props.get(prop, -1.0)

    def _nearest_size(self, w, h):
        sizes = [(mw, mh) for mw, mh, _ in self.modes[self.state.fourcc]]
        return min(sizes, key=lambda m: abs(m[0] - w) + abs(m[1] - h))

    def _nearest_fps(self, fps):
        s = self.state
        (rates,) = [r for mw, mh, r in self.modes[s.fourcc] if (mw, mh) == (s.width, s.height)]
        return min(rates, key=lambda r: abs(r - fps))

    # ------------------------------------------------------------------ streaming
    @property
    def period_s(self) -> float:
        return 1.0 / self.state.fps

    def frame_start_s(self, k: int) -> float:
        """When frame k starts (its driver timestamp, before any clock offset)."""
        return self._t0 + k * self.period_s

    def read(self):
        if self.unplugged:
            return False, None  # ENODEV at once
        if not self._streaming:
            s = self.state
            need = s.width * s.height * BYTES_PER_PIXEL[s.fourcc] * s.fps
            if self.bus.reserved + need > self.bus.capacity:
                return False, None  # VIDIOC_STREAMON: ENOSPC, at once
            self.bus.reserved += need
            self._reserved = need
            self._streaming, self._t0 = True, self.clock.now()
            self._next_k = 0
            ok, _ = self._dequeue()  # OpenCV skips the first frame
            if not ok:
                return False, None
        return self._dequeue()

    def _fill(self) -> None:
        now = self.clock.now()
        while self.frame_start_s(self._next_k + 1) <= now + 1e-12:  # frame complete
            if self.stall_after is not None and self._next_k >= self.stall_after:
                return
            if len(self._queue) < self.state.buffers:
                self._queue.append(self._next_k)
            self._next_k += 1  # else dropped: no free buffer

    def _dequeue(self):
        self._fill()
        if not self._queue:
            if self._select_timeout_s is None:
                self._select_timeout_s = float(os.environ.get(SELECT_TIMEOUT_ENV, "10"))
            wait = self.frame_start_s(self._next_k + 1) - self.clock.now()
            stalled = self.stall_after is not None and self._next_k >= self.stall_after
            if stalled or wait > self._select_timeout_s:
                self.clock.sleep(self._select_timeout_s)
                return False, None
            self.clock.sleep(max(0.0, wait))
            self._fill()
        k = self._queue.popleft()
        self._last_k = k
        s = self.state
        if self.render is None:
            grey = np.full((s.height, s.width), k % 256, np.uint8)
        else:
            grey = np.asarray(self.render(k, self.frame_start_s(k)), np.uint8)
        return True, cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)

    def release(self):
        self.released = True
        self.bus.reserved -= self._reserved
        self._reserved, self._streaming = 0.0, False
