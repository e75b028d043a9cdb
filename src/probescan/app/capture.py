"""Board capture for a camera calibration: a stereo pair per press, kept and checked.

:func:`capture_board_pairs` waits for ``n_views`` presses of the trigger, keeps the pair
taken at each (:func:`pairs_at_presses`), writes it as ``left_NN.png`` /
``right_NN.png``, finds the board in both images and reports after each press how much
of each image the boards found so far cover (the operator's guide to where the board
must go next). The folder is then calibrated as any folder of image pairs
(:func:`~probescan.app.calibrate.calibrate_cameras`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from probescan.camera.boards import BoardSpec
from probescan.camera.detection import detect_board
from probescan.devices import open as devices
from probescan.devices.spec import parse_cameras, parse_trigger
from probescan.errors import HardwareError, InputError
from probescan.hardware.camera import StereoCapture, StereoFrame
from probescan.hardware.trigger import TriggerSource

COVERAGE_CELLS = 32
"""Columns of the grid the coverage is counted on (rows in proportion)."""


@dataclass(frozen=True)
class CapturedPair:
    """One press of a board capture.

    Attributes
    ----------
    index : int
        From 0, in press order.
    left_path, right_path : Path
    found_left, found_right : bool
        The board found in each image.
    coverage_left, coverage_right : float
        Fraction of each image covered by the boards found so far (0 to 1).
    """

    index: int
    left_path: Path
    right_path: Path
    found_left: bool
    found_right: bool
    coverage_left: float
    coverage_right: float


def open_board_devices(
    cameras: str, trigger: str, *, count: int
) -> tuple[StereoCapture, TriggerSource]:
    """The cameras (the operator holding the board in front of them) and the trigger named
    by ``--cameras`` and ``--trigger``, for ``count`` presses.

    Raises
    ------
    InputError
        A spec that is none of the accepted forms, a world file missing or malformed, a
        world without board poses.
    """
    stereo = devices.open_cameras(parse_cameras(cameras), scene="board")
    return stereo, devices.open_trigger(parse_trigger(trigger), count=count)


class _Coverage:
    """Grid cells of one image covered by the convex hulls of the boards found."""

    def __init__(self, size: tuple[int, int]):
        w, h = size
        self.scale = COVERAGE_CELLS / w
        self.mask = np.zeros((max(1, round(h * self.scale)), COVERAGE_CELLS), np.uint8)

    def add(self, q_px: np.ndarray) -> None:
        hull = cv2.convexHull(((q_px + 0.5) * self.scale).astype(np.float32))
        cv2.fillConvexPoly(self.mask, np.round(hull).astype(np.int32), 1)

    @property
    def fraction(self) -> float:
        return float(self.mask.mean())


def capture_board_pairs(
    stereo: StereoCapture,
    trigger: TriggerSource,
    spec: BoardSpec,
    n_views: int,
    out_dir: str | os.PathLike,
    *,
    idle_timeout_s: float | None = None,
    on_pair: Callable[[CapturedPair], None] | None = None,
) -> list[CapturedPair]:
    """Keep a stereo pair per press until ``n_views`` presses (or ``idle_timeout_s``
    without one).

    Parameters
    ----------
    stereo : StereoCapture
        Not opened; opened and closed here.
    trigger : TriggerSource
        Closed here.
    spec : BoardSpec
        The board to look for.
    n_views : int
    out_dir : path
        Receives ``left_NN.png`` and ``right_NN.png``; earlier pairs of that name are
        refused (never overwritten).
    idle_timeout_s : float, optional
    on_pair : callable, optional
        Called with each :class:`CapturedPair` as it is kept.

    Returns
    -------
    list of CapturedPair

    Raises
    ------
    InputError
        The folder cannot be written, or already holds pairs.
    HardwareError
        A camera failed; no press within ``idle_timeout_s`` before any pair.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(str(out), f"cannot write the folder ({exc.strerror})") from None
    if any(out.glob("left_*.png")) or any(out.glob("right_*.png")):
        raise InputError(str(out), "already holds left_*.png / right_*.png: capture into an "
                         "empty folder (nothing is overwritten)")  # fmt: skip
    digits = max(2, len(str(n_views - 1)))
    kept: list[CapturedPair] = []
    coverage: list[_Coverage] | None = None
    for pair in pairs_at_presses(stereo, trigger, n_views, idle_timeout_s=idle_timeout_s):
        k = len(kept)
        paths = (out / f"left_{k:0{digits}d}.png", out / f"right_{k:0{digits}d}.png")
        found = []
        for path, frame in zip(paths, (pair.left, pair.right), strict=True):
            if not cv2.imwrite(str(path), frame.image):
                raise InputError(str(path), "cannot write the image")
        images = (pair.left.image, pair.right.image)
        if coverage is None:
            coverage = [_Coverage(im.shape[1::-1]) for im in images]
        for cov, image in zip(coverage, images, strict=True):
            det = detect_board(image, spec)
            found.append(det is not None)
            if det is not None:
                cov.add(det.q_px)
        item = CapturedPair(k, *paths, *found, coverage[0].fraction, coverage[1].fraction)
        kept.append(item)
        if on_pair is not None:
            on_pair(item)
    return kept


def pairs_at_presses(
    stereo: StereoCapture,
    trigger: TriggerSource,
    n: int,
    *,
    idle_timeout_s: float | None = None,
) -> Iterator[StereoFrame]:
    """The stereo pair of each press, ``n`` presses (or until ``idle_timeout_s`` without
    one), as the probing loop takes it (:meth:`StereoCapture.pair_of_press`): the ring
    buffer's pair nearest the press for free-running cameras, a pair fired at the press
    for software-triggered ones, the next triggered pair otherwise (the virtual world's
    cameras: the operator's next pose on a press of another trigger than its own). Opens
    the cameras, and closes them and the trigger at the end (also when the caller stops
    early).

    Raises
    ------
    HardwareError
        A camera failed, or no press came at all.
    """
    count = 0
    try:
        stereo.open()
        if stereo.pair_by == "timestamp":
            stereo.start()
        last = time.monotonic()
        while count < n:
            event = trigger.wait(0.2)
            if event is None:
                if idle_timeout_s is not None and time.monotonic() - last > idle_timeout_s:
                    break
                continue
            last = time.monotonic()
            pair = stereo.pair_of_press(event.time_s - event.latency_s)
            count += 1
            yield pair
    finally:
        try:
            stereo.close()
        finally:
            trigger.close()
    if count == 0:
        raise HardwareError("no press came: no pair was kept (is the trigger connected?)")
