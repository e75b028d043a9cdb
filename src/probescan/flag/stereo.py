"""Flag faces in both images of a stereo pair, the two detections at the same time.

The detector is Python for most of its time and holds the interpreter's lock, so two
threads take as long as one image after the other (measured: benchmarks/
bench_flag_detect.py). :class:`StereoDetector` instead keeps a worker process that
detects the right image while this process detects the left one: on two cores a pair
costs about one image plus the copy of the right image to the worker (a pipe, about
a millisecond for 1600 x 1200 x 8 bit). The worker is started once (about a second) and
serves every pair after that: the live tracker's set-up.

Results are the same as :func:`~probescan.flag.detect.detect_faces` on each image (the
same code, the same inputs). A worker that dies is not a lost measurement: the pair is
detected here, one image after the other, and so are the pairs after it.
"""

from __future__ import annotations

import logging
import multiprocessing
import traceback

import numpy as np

from probescan.errors import InputError
from probescan.flag.detect import detect_faces
from probescan.flag.finder import as_grey
from probescan.flag.grid import QualityLimits
from probescan.flag.model import FlagModel, flag_from_dict, flag_to_dict
from probescan.flag.records import FaceDetection

_log = logging.getLogger(__name__)

_START_TIMEOUT_S = 60.0
"""Longest wait for a new worker to say it is ready (imports numpy, OpenCV, probescan)."""


def _worker(conn, flag_dict: dict, limits: QualityLimits) -> None:
    """Detect the faces of each image received until the pipe closes."""
    flag = flag_from_dict(flag_dict)
    conn.send("ready")
    while True:
        try:
            shape, dtype = conn.recv()
            grey = np.frombuffer(conn.recv_bytes(), dtype=dtype).reshape(shape)
        except (EOFError, OSError):
            return
        try:
            conn.send(("ok", detect_faces(grey, flag, limits=limits)))
        except Exception:  # a bug: reported to the parent, which detects the image itself
            conn.send(("error", traceback.format_exc()))


def _grey(image: np.ndarray, side: str) -> np.ndarray:
    try:
        grey = as_grey(image)
    except ValueError as exc:
        raise InputError(f"{side} image", str(exc)) from None
    if min(grey.shape) < 16:
        raise InputError(f"{side} image", f"too small to hold a flag face: {grey.shape}")
    return np.ascontiguousarray(grey)


class StereoDetector:
    """Detects the flag's faces in both images of each stereo pair.

    Parameters
    ----------
    flag : FlagModel
    limits : QualityLimits, optional
        Pass limits of the grid-quality check.
    parallel : bool
        True: the right image in a worker process, started here (the default on a
        machine with at least two cores); False: one image after the other.

    Use as a context manager (or call :meth:`close`) so the worker stops with it.
    """

    def __init__(
        self,
        flag: FlagModel,
        *,
        limits: QualityLimits | None = None,
        parallel: bool | None = None,
    ) -> None:
        self.flag = flag
        self.limits = limits or QualityLimits()
        if parallel is None:
            parallel = (multiprocessing.cpu_count() or 1) >= 2
        self._conn = None
        self._process = None
        if parallel:
            self._start()

    @property
    def parallel(self) -> bool:
        """Whether a worker detects the right images."""
        return self._conn is not None

    def _start(self) -> None:
        # spawn, not fork: the parent may run threads (progress bars, renderers) whose
        # locks a forked child would inherit held
        ctx = multiprocessing.get_context("spawn")
        here, there = ctx.Pipe()
        process = ctx.Process(
            target=_worker, args=(there, flag_to_dict(self.flag), self.limits), daemon=True
        )
        try:
            process.start()
            there.close()
            if not here.poll(_START_TIMEOUT_S) or here.recv() != "ready":
                raise OSError("the worker did not start")
        except (OSError, EOFError) as exc:
            _log.warning("flag detection in one process (no worker: %s)", exc)
            process.kill()
            here.close()
            return
        self._conn, self._process = here, process

    def _stop_worker(self, why: str) -> None:
        _log.warning("flag detection in one process from now on (%s)", why)
        self.close()

    def detect(
        self, left: np.ndarray, right: np.ndarray
    ) -> tuple[list[FaceDetection], list[FaceDetection]]:
        """The faces in each image.

        Parameters
        ----------
        left, right : ndarray of shape (H, W) or (H, W, 3)
            The two images (as :func:`~probescan.flag.detect.detect_faces` takes them).

        Returns
        -------
        (list of FaceDetection, list of FaceDetection)
            The left and the right image's faces, as ``detect_faces`` gives them.

        Raises
        ------
        InputError
            An image that is not a 2-D grey or 3-channel array of numbers, naming it.
        """
        grey_left, grey_right = _grey(left, "left"), _grey(right, "right")
        if self._conn is None:
            return self._here(grey_left), self._here(grey_right)
        try:
            self._conn.send((grey_right.shape, grey_right.dtype.str))
            self._conn.send_bytes(grey_right.reshape(-1))  # flat: a 2-D view sends rows
        except OSError as exc:
            self._stop_worker(f"the worker is gone: {exc}")
            return self._here(grey_left), self._here(grey_right)
        found_left = self._here(grey_left)
        try:
            status, payload = self._conn.recv()
        except (EOFError, OSError) as exc:
            self._stop_worker(f"the worker is gone: {exc or 'closed'}")
            return found_left, self._here(grey_right)
        if status != "ok":
            self._stop_worker(f"the worker failed:\n{payload}")
            return found_left, self._here(grey_right)
        return found_left, payload

    def _here(self, grey: np.ndarray) -> list[FaceDetection]:
        return detect_faces(grey, self.flag, limits=self.limits)

    def close(self) -> None:
        """Stop the worker (the detector goes on in one process if used again)."""
        conn, process, self._conn, self._process = self._conn, self._process, None, None
        if conn is not None:
            conn.close()
        if process is not None:
            process.join(timeout=5.0)
            if process.is_alive():
                process.kill()

    def __enter__(self) -> StereoDetector:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
