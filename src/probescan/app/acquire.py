"""Paced structured-light capture: show a pattern, wait for it to be on and exposed, capture.

A projector shows a new image some time after it is told to (the display's refresh plus
the projector's own frame buffer: ``latency_s``), and a camera frame taken while the old
image was still on, or during the change, mixes two patterns and decodes wrong. So each
pattern is shown, the capture waits ``latency_s + exposure_s``, and the first stereo pair
whose both frames were exposed entirely under the new pattern (timestamp, the end of the
exposure, at or after show + latency + exposure) is kept; older frames still buffered in
the cameras are dropped.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from probescan.errors import HardwareError
from probescan.hardware.camera import StereoCapture, StereoFrame
from probescan.hardware.projector import Projector, check_exposure

Progress = Callable[[str, int, int], None]

_MAX_STALE_PAIRS = 50


def capture_sequence(
    projector: Projector,
    stereo_source: StereoCapture,
    patterns: Sequence[np.ndarray],
    latency_s: float,
    exposure_s: float,
    *,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    progress: Progress | None = None,
) -> list[StereoFrame]:
    """Show each pattern and capture the stereo pair exposed under it.

    Parameters
    ----------
    projector : Projector
        A projector with a ``preload(patterns)`` method is given the patterns first (the
        virtual rig renders its cameras' views of them in one pass).
    stereo_source : StereoCapture
        Opened; its cameras' timestamps on ``clock`` (the end of each exposure).
    patterns : sequence of ndarray (H, W) uint8
        At the projector's size, in the order to show them
        (:func:`~probescan.structured_light.patterns.render_patterns`).
    latency_s : float, s
        From ``show`` returning until the image is on the wall (measure it).
    exposure_s : float, s
        The cameras' exposure time.
    clock, sleep : callable
        The cameras' clock and a sleep on it (the virtual rig passes its own).
    progress : callable, optional
        ``progress("capturing", done, total)``.

    Returns
    -------
    list of StereoFrame
        One pair per pattern, in order.

    Raises
    ------
    HardwareError
        An exposure that is not a whole number of the projector's refresh periods
        (:func:`~probescan.hardware.projector.check_exposure`), a camera failed, or the
        cameras kept delivering frames older than the pattern (their clock is not
        ``clock``).
    """
    if latency_s < 0 or exposure_s < 0:
        raise ValueError("latency_s and exposure_s must be >= 0")
    check_exposure(exposure_s, getattr(projector, "refresh_period_s", None),
                   getattr(projector, "name", ""))  # fmt: skip
    preload = getattr(projector, "preload", None)
    if preload is not None:
        preload(patterns)
    pairs = []
    for k, pattern in enumerate(patterns):
        projector.show(pattern)
        ready_s = clock() + latency_s + exposure_s
        sleep(latency_s + exposure_s)
        for _ in range(_MAX_STALE_PAIRS):
            pair = stereo_source.grab_latest()
            if min(pair.left.timestamp_s, pair.right.timestamp_s) >= ready_s:
                break
        else:
            raise HardwareError(
                f"pattern {k}: {_MAX_STALE_PAIRS} stereo pairs all older than the pattern "
                f"(newest at {pair.time_s:.3f} s, the pattern ready at {ready_s:.3f} s): are "
                "the cameras' timestamps on the host's clock?"
            )
        pairs.append(pair)
        if progress is not None:
            progress("capturing", k + 1, len(patterns))
    return pairs
