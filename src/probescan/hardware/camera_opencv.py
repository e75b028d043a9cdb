"""UVC (and any other OpenCV-supported) cameras through ``cv2.VideoCapture``.

Timestamps are the host's ``time.monotonic()`` when ``read()`` returns: UVC drivers do
not give a trustworthy exposure time through OpenCV, and the host clock is the one the
serial trigger stamps its events with, so :meth:`StereoCapture.pair_at` can match them.
Two UVC cameras are not synchronised: pair them by timestamp with a tolerance of about
half a frame interval, and hold the probe still for the press.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import cv2

from probescan.errors import HardwareError
from probescan.hardware.camera import CameraTimeoutError, Clock, Frame, to_gray


class OpenCVCamera:
    """A camera opened by ``cv2.VideoCapture(index)``.

    Parameters
    ----------
    index : int
        The device index (``/dev/video<index>`` on Linux).
    name : str
    width, height : int, optional
        Requested frame size, px; checked against what the driver delivers.
    fps : float, optional
        Requested frame rate.
    exposure : float, optional
        ``CAP_PROP_EXPOSURE`` in the driver's own unit (V4L2: 100 us steps with auto
        exposure off); the driver's auto exposure otherwise.
    capture_factory : callable, optional
        Makes the capture object from the index (default ``cv2.VideoCapture``); tests
        pass a fake with ``isOpened``, ``read``, ``set``, ``get`` and ``release``.
    clock : callable, optional
        Timestamp clock, default ``time.monotonic``.
    """

    def __init__(
        self,
        index: int,
        *,
        name: str = "",
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        exposure: float | None = None,
        capture_factory: Callable[[int], Any] | None = None,
        clock: Clock = time.monotonic,
    ):
        self.index = int(index)
        self.name = name or f"opencv:{self.index}"
        self.width, self.height, self.fps, self.exposure = width, height, fps, exposure
        self._factory = capture_factory or cv2.VideoCapture
        self._clock = clock
        self._cap: Any = None
        self._seq = 0

    def open(self) -> None:
        if self._cap is not None:
            return
        cap = self._factory(self.index)
        if not cap.isOpened():
            cap.release()
            raise HardwareError(
                f"camera {self.name!r}: cannot open video device {self.index} (is it plugged "
                "in, and not in use by another program? on Linux, see 'v4l2-ctl --list-devices')"
            )
        settings = [
            (cv2.CAP_PROP_FRAME_WIDTH, self.width),
            (cv2.CAP_PROP_FRAME_HEIGHT, self.height),
            (cv2.CAP_PROP_FPS, self.fps),
        ]
        if self.exposure is not None:
            settings += [(cv2.CAP_PROP_AUTO_EXPOSURE, 1), (cv2.CAP_PROP_EXPOSURE, self.exposure)]
        for prop, value in settings:
            if value is not None:
                cap.set(prop, float(value))
        self._cap = cap
        self._seq = 0

    def grab(self, timeout_s: float) -> Frame:
        """The next frame.

        OpenCV's ``read`` has no timeout argument: ``CAP_PROP_READ_TIMEOUT_MSEC`` is set
        to ``timeout_s`` (honoured by the V4L2 and FFmpeg back-ends), and a failed read is
        a timeout.

        Raises
        ------
        CameraTimeoutError
            ``read()`` returned no frame.
        HardwareError
            Not opened, or a frame of the wrong size.
        """
        if self._cap is None:
            raise HardwareError(f"camera {self.name!r}: grab before open")
        self._cap.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, float(timeout_s) * 1e3)
        ok, image = self._cap.read()
        t = self._clock()
        if not ok or image is None:
            raise CameraTimeoutError(f"camera {self.name!r}: no frame within {timeout_s:g} s")
        gray = to_gray(image)
        h, w = gray.shape
        if (self.width is not None and w != self.width) or (
            self.height is not None and h != self.height
        ):
            raise HardwareError(
                f"camera {self.name!r}: delivers {w}x{h} frames, {self.width}x{self.height} "
                "were asked for (a size the driver does not offer?)"
            )
        frame = Frame(gray, t, self._seq, self.name)
        self._seq += 1
        return frame

    def close(self) -> None:
        if self._cap is not None:
            cap, self._cap = self._cap, None
            cap.release()
