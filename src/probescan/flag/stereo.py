"""Flag faces in both images of a stereo pair, the two detections at the same time.

The detector is Python for most of its time and holds the interpreter's lock, so two
threads take as long as one image after the other (measured: benchmarks/
bench_flag_detect.py). :class:`StereoDetector` instead keeps a worker process that
detects the right image while this process detects the left one: on two cores a pair
costs about one image plus the copy of the right image to the worker through a pipe
(docs/flag.md has the figures). The worker is started once (about a second) and
serves every pair after that: the live tracker's set-up. It is a fresh interpreter
running this module (``python -m probescan.flag.stereo``), not a multiprocessing child:
a user's script that makes a detector is never imported again in the worker (as
multiprocessing's spawn would do without an ``if __name__ == "__main__"`` guard, running
the script's cameras twice).

Results are the same as :func:`~probescan.flag.detect.detect_faces` on each image (the
same code, the same inputs). A worker that dies is not a lost measurement: the pair is
detected here, one image after the other, and so are the pairs after it.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import traceback
from multiprocessing.connection import Connection

import numpy as np

from probescan.flag.detect import detect_faces, detector_grey
from probescan.flag.grid import QualityLimits
from probescan.flag.model import FlagModel, flag_from_dict, flag_to_dict
from probescan.flag.records import FaceDetection

_log = logging.getLogger(__name__)

_START_TIMEOUT_S = 60.0
"""Longest wait for a new worker to say it is ready (imports numpy, OpenCV, probescan)."""


def _serve(reader: Connection, writer: Connection) -> None:
    """The worker's loop: the flag and the limits first, then the faces of each image
    received until the parent closes its end."""
    flag_dict, limits = reader.recv()
    flag = flag_from_dict(flag_dict)
    writer.send("ready")
    while True:
        try:
            shape, dtype = reader.recv()
            grey = np.frombuffer(reader.recv_bytes(), dtype=dtype).reshape(shape)
        except (EOFError, OSError):
            return
        try:
            writer.send(("ok", detect_faces(grey, flag, limits=limits)))
        except Exception:  # a bug: reported to the parent, which detects the image itself
            writer.send(("error", traceback.format_exc()))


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
            parallel = (os.cpu_count() or 1) >= 2
        self._reader: Connection | None = None
        self._writer: Connection | None = None
        self._process: subprocess.Popen | None = None
        if parallel:
            self._start()

    @property
    def parallel(self) -> bool:
        """Whether a worker detects the right images."""
        return self._reader is not None

    def _start(self) -> None:
        from_parent, to_worker = os.pipe()  # (read end, write end)
        from_worker, to_parent = os.pipe()
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        command = [sys.executable, "-m", __name__, str(from_parent), str(to_parent)]
        conn = Connection(from_worker, writable=False), Connection(to_worker, readable=False)
        try:
            process = subprocess.Popen(
                command, pass_fds=(from_parent, to_parent), env=env, stdin=subprocess.DEVNULL
            )
        except OSError as exc:
            _log.warning("flag detection in one process (no worker: %s)", exc)
            for c in conn:
                c.close()
            return
        finally:
            os.close(from_parent)
            os.close(to_parent)
        reader, writer = conn
        try:
            writer.send((flag_to_dict(self.flag), self.limits))
            if not reader.poll(_START_TIMEOUT_S) or reader.recv() != "ready":
                raise OSError("the worker did not start")
        except (OSError, EOFError) as exc:
            _log.warning("flag detection in one process (no worker: %s)", exc)
            process.kill()
            process.wait()
            reader.close()
            writer.close()
            return
        self._reader, self._writer, self._process = reader, writer, process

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
        grey_left = detector_grey(left, "left image")
        grey_right = np.ascontiguousarray(detector_grey(right, "right image"))
        if self._reader is None:
            return self._here(grey_left), self._here(grey_right)
        try:
            self._writer.send((grey_right.shape, grey_right.dtype.str))
            self._writer.send_bytes(grey_right.reshape(-1))  # flat: a 2-D view sends rows
        except OSError as exc:
            self._stop_worker(f"the worker is gone: {exc}")
            return self._here(grey_left), self._here(grey_right)
        found_left = self._here(grey_left)
        try:
            status, payload = self._reader.recv()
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
        ends = (self._reader, self._writer)
        process, self._reader, self._writer, self._process = self._process, None, None, None
        for end in ends:
            if end is not None:
                end.close()  # the worker sees the pipe closed and ends
        if process is not None:
            try:
                process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()

    def __enter__(self) -> StereoDetector:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


if __name__ == "__main__":  # the worker: python -m probescan.flag.stereo READ_FD WRITE_FD
    _serve(
        Connection(int(sys.argv[1]), writable=False), Connection(int(sys.argv[2]), readable=False)
    )
