"""Replay of a recorded folder of frames through the camera Protocol.

A recording is a folder of PNG (or TIFF) frames, played in natural order (``f2`` before
``f10``). Their timestamps come from a sidecar ``timestamps.csv`` in the folder when
there is one: a header line ``file,timestamp_s`` (an optional third column ``seq``), then
one line per frame, by file name; frames it does not list are an error. Without a
sidecar, frame ``k`` is at ``k * period_s``.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import cv2
import numpy as np

from probescan.camera.grey import to_grey
from probescan.errors import HardwareError, InputError
from probescan.hardware.camera import EndOfRecordingError, Frame

SIDECAR = "timestamps.csv"
_SUFFIXES = (".png", ".tif", ".tiff")
_DIGITS = re.compile(r"(\d+)")


def _natural_key(name: str) -> tuple:
    return tuple((0, int(p), "") if p.isdigit() else (1, 0, p) for p in _DIGITS.split(name))


class ReplayCamera:
    """Frames of a recorded folder, one per grab.

    Parameters
    ----------
    folder : path
    name : str
    period_s : float, s
        Frame interval when the folder has no ``timestamps.csv``.
    loop : bool
        Start again after the last frame (timestamps keep increasing by the recording's
        length plus one interval); otherwise the grab after the last frame raises
        :class:`~probescan.hardware.camera.EndOfRecordingError`.
    """

    def __init__(self, folder: str | Path, *, name: str = "", period_s: float = 1 / 30,
                 loop: bool = False):  # fmt: skip
        self.folder = Path(folder)
        self.name = name or f"replay:{self.folder.name}"
        self.period_s = float(period_s)
        self.loop = loop
        self.files: list[Path] = []
        self.timestamps_s = np.zeros(0)
        self.seqs: list[int] = []
        self._next = 0

    def open(self) -> None:
        """List the frames and read the sidecar.

        Raises
        ------
        InputError
            No such folder, no frames in it, or a sidecar that does not parse or misses
            frames.
        """
        if not self.folder.is_dir():
            raise InputError(str(self.folder), "no such folder (a recording to replay)")
        files = sorted(
            (p for p in self.folder.iterdir() if p.suffix.lower() in _SUFFIXES and p.is_file()),
            key=lambda p: _natural_key(p.name),
        )
        if not files:
            raise InputError(str(self.folder), "no PNG or TIFF frames in the folder")
        sidecar = self.folder / SIDECAR
        if sidecar.is_file():
            times, seqs = _read_sidecar(sidecar, [p.name for p in files])
        else:
            times = np.arange(len(files)) * self.period_s
            seqs = list(range(len(files)))
        self.files, self.timestamps_s, self.seqs = files, times, seqs
        self._next = 0

    def grab(self, timeout_s: float) -> Frame:
        """The next frame of the recording (``timeout_s`` is not used: files are there).

        Raises
        ------
        EndOfRecordingError
            After the last frame, unless ``loop``.
        HardwareError
            A frame file that cannot be read.
        """
        n = len(self.files)
        if n == 0:
            raise HardwareError(f"camera {self.name!r}: grab before open")
        k = self._next
        if k >= n and not self.loop:
            raise EndOfRecordingError(f"camera {self.name!r}: end of the recording ({n} frames)")
        lap, i = divmod(k, n)
        path = self.files[i]
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise HardwareError(f"camera {self.name!r}: cannot read frame {path}")
        length_s = self.timestamps_s[-1] - self.timestamps_s[0] + self.period_s
        t = float(self.timestamps_s[i] + lap * length_s)
        self._next += 1
        try:
            grey = to_grey(image)
        except ValueError as exc:
            raise HardwareError(f"camera {self.name!r}: frame {path} {exc}") from None
        return Frame(grey, t, self.seqs[i] + lap * n, self.name)

    def close(self) -> None:
        self._next = 0


def _read_sidecar(path: Path, names: list[str]) -> tuple[np.ndarray, list[int]]:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(str(path), f"cannot be read ({exc})") from None
    if not rows or "file" not in rows[0] or "timestamp_s" not in rows[0]:
        raise InputError(str(path), "needs a header line 'file,timestamp_s' and one row a frame")
    by_name = {}
    for line, row in enumerate(rows, start=2):
        try:
            t = float(row["timestamp_s"])
            seq = int(row["seq"]) if row.get("seq") not in (None, "") else None
        except ValueError:
            raise InputError(str(path), f"line {line}: not a number") from None
        by_name[row["file"]] = (t, seq)
    missing = [n for n in names if n not in by_name]
    if missing:
        raise InputError(str(path), f"no timestamp for {len(missing)} frame(s), e.g. {missing[0]}")
    times = np.array([by_name[n][0] for n in names])
    if np.any(np.diff(times) <= 0):
        raise InputError(str(path), "timestamps do not increase in the frames' order")
    seqs = [by_name[n][1] if by_name[n][1] is not None else k for k, n in enumerate(names)]
    return times, seqs
