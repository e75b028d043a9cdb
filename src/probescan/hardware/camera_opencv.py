"""UVC cameras through OpenCV's V4L2 back-end (``cv2.VideoCapture(device, cv2.CAP_V4L2)``).

What the driver does, and what this class does about it:

- **Queued buffers.** V4L2 fills a queue of buffers (OpenCV asks for 4) and ``read()``
  hands out the *oldest* filled one; a frame that finds no free buffer is dropped. A
  frame stamped when ``read()`` returns can be frames old. Each frame is therefore stamped
  with the driver's own timestamp (``CAP_PROP_POS_MSEC`` after the read: the buffer's
  ``timeval``, on ``CLOCK_MONOTONIC`` for uvcvideo, taken at the start of the frame, the
  clock ``time.monotonic`` reads) plus the exposure, so a frame's time is the end of its
  exposure however long it waited; the queue is asked to hold one buffer
  (``CAP_PROP_BUFFERSIZE``, ``buffers=``). Each stamp is checked against the host's
  clock: one in the future, before the stream started or not after the previous frame's
  is a driver on another clock, refused (``timestamps="host"`` opts into stamping at the
  read's return instead, with a one-buffer queue, knowingly).
- **Read timeout.** The V4L2 back-end ignores ``CAP_PROP_READ_TIMEOUT_MSEC`` (its ``set``
  returns False) and waits in ``select()`` for ``OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT``
  seconds (default 10, read once per process at the first wait). ``open`` sets that
  variable (unless the user did) to ``read_timeout_s`` rounded up to whole seconds, so
  a camera that stops reports in seconds, not ``3 x 10 s``.
- **Driver defaults.** A UVC camera opens at 640x480 YUYV. The pixel format
  (``fourcc="MJPG"``) is set first, then the size, the frame rate, the buffers and the
  exposure, each ``set`` checked and each value read back; what the driver did not take
  is an error naming it. Two uncompressed (YUYV) cameras on one USB 2 bus exceed its
  isochronous bandwidth: the stream start fails (``VIDIOC_STREAMON``: "No space left on
  device"), reported as what it is, with what to change.
- **Stable names.** ``device`` may be an index (``/dev/video<index>``) or a path, best
  ``/dev/v4l/by-id/usb-...-video-index0``: indices change with the plugging order,
  which would swap left and right against the calibration.

Two UVC cameras are not synchronised: pair them by timestamp within half a frame interval
(:attr:`OpenCVCamera.period_s`; :class:`~probescan.hardware.camera.StereoCapture` derives
its tolerance from it), and hold the probe still for the press.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2

from probescan.camera.grey import to_grey
from probescan.errors import HardwareError
from probescan.hardware.camera import CameraTimeoutError, Clock, Frame

_log = logging.getLogger(__name__)

SELECT_TIMEOUT_ENV = "OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT"
"""OpenCV's V4L2 back-end waits this many seconds for a frame (whole seconds, per process)."""

TIMESTAMP_MODES = ("driver", "host")

_V4L2_EXPOSURE_UNIT_S = 100e-6
"""V4L2's ``exposure_time_absolute`` (``CAP_PROP_EXPOSURE`` there) counts 100 us."""

_V4L2_MANUAL_EXPOSURE = 1.0
"""``CAP_PROP_AUTO_EXPOSURE`` value of V4L2's ``V4L2_EXPOSURE_MANUAL``."""

_CLOCK_SLACK_S = 0.005
"""How far a driver stamp may lie after the host's reading of the clock (rounding, ms)."""


class StreamStartError(HardwareError):
    """The camera refused to start streaming (not a timeout: retrying does not help)."""


def fourcc_code(text: str) -> int:
    """The V4L2 / OpenCV code of a four-character pixel format (``"MJPG"``, ``"YUYV"``)."""
    if len(text) != 4 or not text.isascii():
        raise ValueError(f"a pixel format is four ASCII characters, got {text!r}")
    return cv2.VideoWriter_fourcc(*text)


def fourcc_text(code: float) -> str:
    """The four characters of a pixel format code (``get(CAP_PROP_FOURCC)``)."""
    value = int(code)
    return "".join(chr((value >> (8 * k)) & 0xFF) for k in range(4))


class OpenCVCamera:
    """A UVC camera opened by ``cv2.VideoCapture(device, cv2.CAP_V4L2)``.

    Parameters
    ----------
    device : int or str
        ``/dev/video<index>`` by index, or a device path (``/dev/v4l/by-id/...``).
    name : str
    width, height : int, optional
        Frame size, px; refused when the driver gives another.
    fps : float, optional
        Frame rate; refused when the driver gives another (within 1 %).
    exposure : float, optional
        ``CAP_PROP_EXPOSURE`` in V4L2's unit, 100 us, with auto exposure off; the
        driver's auto exposure otherwise.
    fourcc : str, optional
        Pixel format, e.g. ``"MJPG"`` (compressed: two cameras fit on one USB 2 bus) or
        ``"YUYV"``; set before the size, which depends on it.
    buffers : int
        Buffers the driver queues (``CAP_PROP_BUFFERSIZE``, 1 to 10).
    read_timeout_s : float, s
        The V4L2 back-end's wait for a frame (``OPENCV_VIDEOIO_V4L_SELECT_TIMEOUT``,
        rounded up to whole seconds; the first camera of a process sets it).
    timestamps : {"driver", "host"}
        ``"driver"``: the buffer's timestamp (checked against the host clock);
        ``"host"``: the clock's time when ``read()`` returns (drivers on another clock).
    api : int
        OpenCV's back-end, default ``cv2.CAP_V4L2``.
    capture_factory : callable, optional
        ``factory(device, api)`` makes the capture object (default ``cv2.VideoCapture``);
        tests pass a fake with ``isOpened``, ``read``, ``set``, ``get`` and ``release``.
    clock : callable, optional
        The host clock, default ``time.monotonic`` (``CLOCK_MONOTONIC``, the V4L2 one).
    """

    def __init__(
        self,
        device: int | str,
        *,
        name: str = "",
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        exposure: float | None = None,
        fourcc: str | None = None,
        buffers: int = 1,
        read_timeout_s: float = 1.0,
        timestamps: str = "driver",
        api: int = cv2.CAP_V4L2,
        capture_factory: Callable[[int | str, int], Any] | None = None,
        clock: Clock = time.monotonic,
    ):
        if timestamps not in TIMESTAMP_MODES:
            raise ValueError(f"timestamps must be one of {TIMESTAMP_MODES}, got {timestamps!r}")
        if not 1 <= int(buffers) <= 10:
            raise ValueError(f"buffers must be 1 to 10, got {buffers}")
        if fourcc is not None:
            fourcc_code(fourcc)  # checked now
        self.device = device if isinstance(device, str) else int(device)
        self.name = name or f"opencv:{self.device}"
        self.width, self.height, self.fps, self.exposure = width, height, fps, exposure
        self.fourcc, self.buffers = fourcc, int(buffers)
        self.read_timeout_s = float(read_timeout_s)
        self.timestamps, self.api = timestamps, int(api)
        self._factory = capture_factory or cv2.VideoCapture
        self._clock = clock
        self._cap: Any = None
        self._seq = 0
        self._first_read_s = 0.0
        self._last_start_s: float | None = None
        self.period_s: float | None = None
        """The frame interval the driver runs at, s (known once open)."""
        self.pixel_format: str | None = None
        """The pixel format the driver delivers (known once open)."""

    # ------------------------------------------------------------------ opening
    def open(self) -> None:
        if self._cap is not None:
            return
        if isinstance(self.device, str) and not Path(self.device).exists():
            raise HardwareError(
                f"camera {self.name!r}: no video device {self.device} (plugged in? "
                "'ls -l /dev/v4l/by-id' lists the cameras by name)"
            )
        if self.api == cv2.CAP_V4L2:
            # read once per process by the back-end, at its first wait for a frame
            os.environ.setdefault(SELECT_TIMEOUT_ENV, str(max(1, math.ceil(self.read_timeout_s))))
        cap = self._factory(self.device, self.api)
        if not cap.isOpened():
            cap.release()
            raise HardwareError(
                f"camera {self.name!r}: cannot open video device {self.device} (is it plugged "
                "in, and not in use by another program? on Linux, see 'v4l2-ctl --list-devices')"
            )
        try:
            self._configure(cap)
        except BaseException:
            cap.release()
            raise
        self._cap = cap
        self._seq = 0

    def _configure(self, cap: Any) -> None:
        # the pixel format first: the sizes and rates a camera offers depend on it; width
        # then height (V4L2 applies the size once both are set)
        settings: list[tuple[str, int, float]] = []
        if self.fourcc is not None:
            settings.append(("pixel format " + self.fourcc, cv2.CAP_PROP_FOURCC,
                             float(fourcc_code(self.fourcc))))  # fmt: skip
        if self.width is not None:
            settings.append((f"width {self.width}", cv2.CAP_PROP_FRAME_WIDTH, float(self.width)))
        if self.height is not None:
            settings.append(
                (f"height {self.height}", cv2.CAP_PROP_FRAME_HEIGHT, float(self.height))
            )
        if self.fps is not None:
            settings.append((f"{self.fps:g} frames/s", cv2.CAP_PROP_FPS, float(self.fps)))
        settings.append((f"{self.buffers} buffer(s)", cv2.CAP_PROP_BUFFERSIZE, float(self.buffers)))
        if self.exposure is not None:
            settings += [
                ("manual exposure", cv2.CAP_PROP_AUTO_EXPOSURE, _V4L2_MANUAL_EXPOSURE),
                (f"exposure {self.exposure:g}", cv2.CAP_PROP_EXPOSURE, float(self.exposure)),
            ]
        if self.api != cv2.CAP_V4L2:
            timeout_ms = self.read_timeout_s * 1e3
            settings.append(
                (f"read timeout {timeout_ms:g} ms", cv2.CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms)
            )
        for what, prop, value in settings:
            if not cap.set(prop, value):
                raise HardwareError(
                    f"camera {self.name!r}: the driver refused {what} (see what it offers: "
                    f"'v4l2-ctl -d {self._device_path()} --list-formats-ext --list-ctrls')"
                )
        self.pixel_format = fourcc_text(cap.get(cv2.CAP_PROP_FOURCC))
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if (self.width is not None and w != self.width) or (
            self.height is not None and h != self.height
        ):
            raise HardwareError(
                f"camera {self.name!r}: the driver gives {w}x{h} {self.pixel_format}, "
                f"{self.width}x{self.height} were asked for (a size it does not offer in this "
                f"pixel format? 'v4l2-ctl -d {self._device_path()} --list-formats-ext')"
            )
        rate = float(cap.get(cv2.CAP_PROP_FPS))
        if self.fps is not None and not (rate > 0 and abs(rate - self.fps) <= 0.01 * self.fps):
            raise HardwareError(
                f"camera {self.name!r}: the driver runs at {rate:g} frames/s, {self.fps:g} were "
                f"asked for at {w}x{h} {self.pixel_format}"
            )
        self.period_s = 1.0 / rate if rate > 0 else None

    def _device_path(self) -> str:
        return self.device if isinstance(self.device, str) else f"/dev/video{self.device}"

    # ------------------------------------------------------------------ grabbing
    def grab(self, timeout_s: float) -> Frame:
        """The oldest frame the driver holds, or the next one.

        ``timeout_s`` bounds the read on back-ends that honour a read timeout; on V4L2 the
        wait is ``read_timeout_s`` (whole seconds, set at ``open``).

        Raises
        ------
        CameraTimeoutError
            ``read()`` returned no frame.
        StreamStartError
            The first read failed at once: the stream did not start (USB bandwidth).
        HardwareError
            Not opened, a frame of the wrong size, or a driver stamp not on the host's
            clock.
        """
        if self._cap is None:
            raise HardwareError(f"camera {self.name!r}: grab before open")
        started = self._clock()
        if self._seq == 0:
            self._first_read_s, self._last_start_s = started, None
        ok, image = self._cap.read()
        now = self._clock()
        if not ok or image is None:
            if self._seq == 0 and now - started < 0.5 * self.read_timeout_s:
                raise StreamStartError(self._stream_start_message())
            raise CameraTimeoutError(
                f"camera {self.name!r}: no frame within {self.read_timeout_s:g} s"
            )
        try:
            gray = to_grey(image)
        except ValueError as exc:
            raise HardwareError(f"camera {self.name!r}: its frame {exc}") from None
        h, w = gray.shape
        if (self.width is not None and w != self.width) or (
            self.height is not None and h != self.height
        ):
            raise HardwareError(
                f"camera {self.name!r}: delivers {w}x{h} frames, {self.width}x{self.height} "
                "were asked for (a size the driver does not offer?)"
            )
        frame = Frame(gray, self._timestamp(now), self._seq, self.name)
        self._seq += 1
        return frame

    def _timestamp(self, now: float) -> float:
        """The end of the frame's exposure on the host clock, s."""
        if self.timestamps == "host":
            return now
        start_s = float(self._cap.get(cv2.CAP_PROP_POS_MSEC)) * 1e-3
        # not in the future; the first frame not before the stream started (in the first
        # read), the others after the previous one
        earliest = self._first_read_s if self._last_start_s is None else self._last_start_s
        if not (earliest - _CLOCK_SLACK_S <= start_s <= now + _CLOCK_SLACK_S) or (
            self._last_start_s is not None and start_s <= self._last_start_s
        ):
            raise HardwareError(
                f"camera {self.name!r}: the driver's frame timestamp {start_s:.3f} s is not on "
                f"the host's monotonic clock (now {now:.3f} s): a driver on another clock "
                "(uvcvideo's 'clock' module parameter?); set it to CLOCK_MONOTONIC, or stamp "
                "frames on arrival (timestamps='host')"
            )
        self._last_start_s = start_s
        if self.exposure is not None:
            return start_s + self.exposure * _V4L2_EXPOSURE_UNIT_S
        return start_s + (self.period_s or 0.0)  # automatic exposure: at most a frame interval

    def _stream_start_message(self) -> str:
        fmt = self.pixel_format or "?"
        return (
            f"camera {self.name!r}: the stream did not start ({fmt}"
            f"{'' if self.width is None else f' {self.width}x{self.height}'}): most likely "
            "'No space left on device' from VIDIOC_STREAMON, the USB bus's bandwidth taken "
            "by another camera on the same controller (two uncompressed YUYV streams do not "
            "fit on USB 2). Use fourcc='MJPG', a smaller size or frame rate, or plug the "
            "cameras into different USB controllers ('lsusb -t'); 'dmesg' shows the error"
        )

    def close(self) -> None:
        if self._cap is not None:
            cap, self._cap = self._cap, None
            cap.release()
