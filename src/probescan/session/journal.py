"""The session folder and its SQLite journal: acquisitions, frames, points, scans, calibrations.

Layout of a session folder (``docs/session.md``)::

    DIR/journal.sqlite      the journal (WAL mode: also journal.sqlite-wal, -shm)
    DIR/frames/             raw frames, lossless PNG: a<acq:06d>_<camera>_<index:03d>.png
    DIR/calibrations/       copies of the calibration files used: <sha256[:12]>_<name>
    DIR/scans/              point clouds of scans: <sha256[:12]>_<name>
    DIR/orphans/            complete frames no committed row references (moved here on
                            reopening after a crash)
    DIR/.lock               held (flock) by the one process writing the session

Write order of an acquisition: every frame is encoded, hashed, written to a temporary,
fsynced and renamed to its final name; the folder is fsynced; only then is the
acquisition's row and its frames' rows inserted in one transaction and committed
(``synchronous=FULL``: the WAL is fsynced at each commit). So every committed row
references complete, hash-checked files, and a kill at any moment loses at most the
acquisition in flight. Reopening for writing removes leftover temporaries and moves
complete but unreferenced frames to ``orphans/`` (:class:`RecoveryReport`).

Readers (:func:`read_summary`, :func:`read_acquisitions`, :func:`verify_session`,
:func:`export_csv`) never change the folder and may run while a writer is active.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import json
import os
import re
import shutil
import sqlite3
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from probescan.errors import HardwareError, InputError
from probescan.session.files import (
    describe_os_error,
    file_sha256,
    fsync_dir,
    is_temp,
    sha256,
    write_durable,
)

SESSION_FORMAT = "probescan.session"
SESSION_VERSION = 1
JOURNAL = "journal.sqlite"
FRAMES, CALIBRATIONS, SCANS, ORPHANS, LOCK = "frames", "calibrations", "scans", "orphans", ".lock"
FIRST_ID_KEY = "first_acquisition_id"
"""Meta key: the first acquisition's id, when a journal was started beside an earlier
session's frames (moved to orphans/); absent means 1."""
KINDS = ("probe", "scan", "calibration", "other")
"""Acquisition kinds: a probed point's stereo pair, a scan's pattern sequence, a view for
a calibration, anything else."""

_NAME = re.compile(r"^[A-Za-z0-9_-]{1,32}$")

SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE calibration (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL,
    source_path TEXT NOT NULL,
    path TEXT NOT NULL UNIQUE,
    sha256 TEXT NOT NULL UNIQUE,
    size_bytes INTEGER NOT NULL,
    added_utc TEXT NOT NULL,
    note TEXT NOT NULL DEFAULT ''
);
CREATE TABLE acquisition (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL CHECK (kind IN ('probe', 'scan', 'calibration', 'other')),
    time_utc TEXT NOT NULL,
    time_s REAL,
    trigger_seq INTEGER,
    trigger_source TEXT,
    meta TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE acquisition_calibration (
    acquisition_id INTEGER NOT NULL REFERENCES acquisition(id),
    calibration_id INTEGER NOT NULL REFERENCES calibration(id),
    PRIMARY KEY (acquisition_id, calibration_id)
);
CREATE TABLE frame (
    id INTEGER PRIMARY KEY,
    acquisition_id INTEGER NOT NULL REFERENCES acquisition(id),
    camera TEXT NOT NULL,
    idx INTEGER NOT NULL,
    path TEXT NOT NULL UNIQUE,
    sha256 TEXT NOT NULL,
    width INTEGER NOT NULL,
    height INTEGER NOT NULL,
    dtype TEXT NOT NULL,
    timestamp_s REAL,
    camera_seq INTEGER,
    UNIQUE (acquisition_id, camera, idx)
);
CREATE TABLE point (
    id INTEGER PRIMARY KEY,
    acquisition_id INTEGER NOT NULL REFERENCES acquisition(id),
    x_mm REAL NOT NULL,
    y_mm REAL NOT NULL,
    z_mm REAL NOT NULL,
    frame TEXT NOT NULL,
    cov_mm2 TEXT,
    calibration_id INTEGER REFERENCES calibration(id),
    meta TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE scan (
    id INTEGER PRIMARY KEY,
    acquisition_id INTEGER NOT NULL REFERENCES acquisition(id),
    path TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    n_points INTEGER NOT NULL,
    calibration_id INTEGER REFERENCES calibration(id),
    meta TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX frame_acquisition ON frame (acquisition_id);
CREATE INDEX point_acquisition ON point (acquisition_id);
"""


# ----------------------------------------------------------------------------- records
@dataclass(frozen=True, eq=False)
class RawFrame:
    """A frame to store.

    Attributes
    ----------
    camera : str
        ``left``, ``right``... (letters, digits, ``-``, ``_``).
    image : ndarray of shape (H, W), uint8 or uint16
    index : int
        Position in the acquisition (a scan's pattern number; 0 for a stereo pair).
    timestamp_s : float, optional
        The camera's timestamp, s.
    camera_seq : int, optional
        The camera's frame counter.
    """

    camera: str
    image: np.ndarray
    index: int = 0
    timestamp_s: float | None = None
    camera_seq: int | None = None


@dataclass(frozen=True)
class FrameRecord:
    """A stored frame; ``path`` relative to the session folder."""

    id: int
    acquisition_id: int
    camera: str
    index: int
    path: str
    sha256: str
    width: int
    height: int
    dtype: str
    timestamp_s: float | None
    camera_seq: int | None


@dataclass(frozen=True)
class AcquisitionRecord:
    """A committed acquisition and its frames."""

    id: int
    kind: str
    time_utc: str
    time_s: float | None
    trigger_seq: int | None
    trigger_source: str | None
    meta: dict[str, Any]
    frames: tuple[FrameRecord, ...]
    calibration_ids: tuple[int, ...] = ()


@dataclass(frozen=True)
class CalibrationRecord:
    """A calibration file used in the session, copied in (``path``) with its hash."""

    id: int
    kind: str
    source_path: str
    path: str
    sha256: str
    size_bytes: int
    added_utc: str
    note: str


@dataclass(frozen=True)
class PointRecord:
    """A probed point: ``p_mm`` (3,) in ``frame``, covariance (3, 3) mm^2 when known."""

    id: int
    acquisition_id: int
    p_mm: tuple[float, float, float]
    frame: str
    cov_mm2: tuple[tuple[float, ...], ...] | None
    calibration_id: int | None
    meta: dict[str, Any]


@dataclass(frozen=True)
class RecoveryReport:
    """What reopening a session for writing cleaned up (paths relative to the folder).

    Attributes
    ----------
    removed_temporaries : tuple of str
        Half-written files of an interrupted write, deleted.
    orphan_frames : tuple of str
        Complete frames no committed row references (the acquisition in flight when the
        process died), moved to ``orphans/`` under these names (``<stem>.<n>.png`` where
        the name was taken there already).
    journal_missing : bool
        The files were an earlier session's whose journal is gone (a new journal was
        started: :meth:`Session.create`).
    """

    removed_temporaries: tuple[str, ...] = ()
    orphan_frames: tuple[str, ...] = ()
    journal_missing: bool = False

    @property
    def clean(self) -> bool:
        return not self.removed_temporaries and not self.orphan_frames

    def describe(self) -> str:
        """One line for the operator: what was cleaned up, and why."""
        if self.journal_missing:
            return (
                f"no {JOURNAL} beside the earlier session's files: its {len(self.orphan_frames)} "
                f"file(s) moved to {ORPHANS}/ (never written over), a new journal started"
            )
        return (
            f"{len(self.removed_temporaries)} interrupted write(s) removed, "
            f"{len(self.orphan_frames)} uncommitted frame(s) moved to {ORPHANS}/"
        )


@dataclass(frozen=True)
class VerifyReport:
    """Every file a committed row references, checked against its hash."""

    n_files: int
    missing: tuple[str, ...] = ()
    mismatched: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.missing and not self.mismatched


@dataclass(frozen=True)
class SessionSummary:
    """What a session holds (:func:`read_summary`)."""

    path: str
    format: str
    version: int
    created_utc: str
    acquisitions: dict[str, int]
    n_frames: int
    n_points: int
    n_scans: int
    first_utc: str | None
    last_utc: str | None
    calibrations: tuple[CalibrationRecord, ...]
    temporaries: tuple[str, ...] = field(default=())

    @property
    def n_acquisitions(self) -> int:
        return sum(self.acquisitions.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": self.format,
            "version": self.version,
            "path": self.path,
            "created_utc": self.created_utc,
            "n_acquisitions": self.n_acquisitions,
            "acquisitions": dict(self.acquisitions),
            "n_frames": self.n_frames,
            "n_points": self.n_points,
            "n_scans": self.n_scans,
            "first_utc": self.first_utc,
            "last_utc": self.last_utc,
            "calibrations": [
                {
                    "id": c.id,
                    "kind": c.kind,
                    "path": c.path,
                    "source_path": c.source_path,
                    "sha256": c.sha256,
                    "added_utc": c.added_utc,
                }  # fmt: skip
                for c in self.calibrations
            ],
            "temporaries": list(self.temporaries),
        }


def _utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


# ----------------------------------------------------------------------------- writer
class Session:
    """A session folder open for writing by this process (one writer at a time).

    Use :meth:`create` or :meth:`open` (or :func:`open_session`); close it, or use it as a
    context manager. Every ``add_*`` commits before it returns.
    """

    def __init__(
        self,
        path: Path,
        conn: sqlite3.Connection,
        lock_fd: int,
        recovery: RecoveryReport,
        first_id: int = 1,
    ):
        self.path = path
        self._conn = conn
        self._lock_fd = lock_fd
        self.recovery = recovery
        self._first_id = first_id

    # ------------------------------------------------------------------ opening
    @classmethod
    def create(cls, path: str | os.PathLike) -> Session:
        """A new session in ``path`` (created; an existing folder must hold no journal).

        Files an earlier session left in the folder without its journal (the journal
        deleted or lost) are never written over: they are moved to ``orphans/`` first
        (:attr:`recovery`, with ``new_journal`` set), and the new journal numbers its
        acquisitions after the highest one found there.

        Raises
        ------
        InputError
            ``path`` already holds a session, is a file, or holds the journal's write-ahead
            log without the journal (restore the journal: a new one would be mixed with it).
        HardwareError
            The folder cannot be created or written.
        """
        path = Path(path)
        if (path / JOURNAL).exists():
            raise InputError(str(path), "already holds a session (open it instead)")
        if path.exists() and not path.is_dir():
            raise InputError(str(path), "is a file, not a session folder")
        for leftover in (f"{JOURNAL}-wal", f"{JOURNAL}-shm"):
            if (path / leftover).exists():
                raise InputError(
                    str(path / JOURNAL),
                    f"is missing but {leftover} is there: restore the journal, or give "
                    "another folder (a new journal is never started beside an old one's log)",
                )
        try:
            for sub in ("", FRAMES, CALIBRATIONS, SCANS):
                (path / sub).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise HardwareError(
                f"session {path}: cannot create the folder ({describe_os_error(exc)})"
            ) from None
        lock_fd = _lock(path)
        try:
            recovery = _recover(path, set(), new_journal=True)
            first_id = _highest_acquisition(path / ORPHANS) + 1
            meta = [("format", SESSION_FORMAT), ("version", str(SESSION_VERSION)),
                    ("created_utc", _utc_now())]  # fmt: skip
            if first_id > 1:
                meta.append((FIRST_ID_KEY, str(first_id)))
            conn = _connect(path / JOURNAL, path)
            with _sql_errors(path, "creating the journal"):
                with conn:
                    conn.executescript("BEGIN;" + SCHEMA + "COMMIT;")
                with conn:
                    conn.executemany("INSERT INTO meta (key, value) VALUES (?, ?)", meta)
                    conn.execute(f"PRAGMA user_version = {SESSION_VERSION}")
        except BaseException:
            os.close(lock_fd)
            raise
        fsync_dir(path)
        return cls(path, conn, lock_fd, recovery, first_id)

    @classmethod
    def open(cls, path: str | os.PathLike) -> Session:
        """An existing session, recovered after a crash (see :attr:`recovery`).

        Raises
        ------
        InputError
            No session in ``path``, one of another format or a newer version, or a
            damaged journal (never written to then).
        HardwareError
            Another process is writing it, or the folder is not writable.
        """
        path = Path(path)
        _check_session(path)
        lock_fd = _lock(path)
        try:
            conn = _connect(path / JOURNAL, path)
            _check_integrity(conn, path)
            meta = _check_meta(conn, path)
            recovery = _recover(path, _referenced(conn))
        except BaseException:
            os.close(lock_fd)
            raise
        return cls(path, conn, lock_fd, recovery, int(meta.get(FIRST_ID_KEY, 1)))

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
            os.close(self._lock_fd)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ writing
    def add_calibration(
        self, kind: str, file: str | os.PathLike, *, note: str = ""
    ) -> CalibrationRecord:
        """Copy a calibration file into the session and journal it (once per content).

        Parameters
        ----------
        kind : str
            ``rig``, ``tip``, ``flag``...
        file : path
            The file as used (rig JSON, probe calibration JSON...).
        note : str

        Returns
        -------
        CalibrationRecord
            The existing record when a file with the same content was added before.

        Raises
        ------
        InputError
            The file cannot be read.
        HardwareError
            The copy or the journal cannot be written (disk full, not writable).
        """
        source = Path(file)
        try:
            data = source.read_bytes()
        except OSError as exc:
            raise InputError(str(source), f"cannot be read ({exc.strerror or exc})") from None
        digest = sha256(data)
        row = self._conn.execute("SELECT * FROM calibration WHERE sha256 = ?", (digest,)).fetchone()
        if row is not None:
            return _calibration(row)
        rel = f"{CALIBRATIONS}/{digest[:12]}_{source.name}"
        target = self.path / rel
        self._write_files([(target, data)])
        try:
            with _sql_errors(self.path, "journalling a calibration"), self._conn:
                cur = self._conn.execute(
                    "INSERT INTO calibration (kind, source_path, path, sha256, size_bytes, "
                    "added_utc, note) VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (kind, str(source.resolve()), rel, digest, len(data), _utc_now(), note),
                )
        except BaseException:
            target.unlink(missing_ok=True)
            raise
        return _calibration(
            self._conn.execute(
                "SELECT * FROM calibration WHERE id = ?", (cur.lastrowid,)
            ).fetchone()
        )

    def add_acquisition(
        self,
        kind: str,
        frames: Sequence[RawFrame],
        *,
        time_s: float | None = None,
        trigger_seq: int | None = None,
        trigger_source: str | None = None,
        calibration_ids: Iterable[int] = (),
        meta: Mapping[str, Any] | None = None,
    ) -> AcquisitionRecord:
        """Store an acquisition's frames durably, then commit its journal rows.

        Parameters
        ----------
        kind : str
            One of :data:`KINDS`.
        frames : sequence of RawFrame
            At least one; (camera, index) pairs unique.
        time_s : float, optional
            The trigger's (or the capture's) time on the host's monotonic clock, s.
        trigger_seq : int, optional
        trigger_source : str, optional
        calibration_ids : iterable of int
            Calibrations (:meth:`add_calibration`) in force for this acquisition.
        meta : mapping, optional
            Anything JSON-serialisable (exposure, pattern names...).

        Returns
        -------
        AcquisitionRecord

        Raises
        ------
        ValueError
            Bad kind, camera name, image or duplicate frame (a caller's bug).
        HardwareError
            A frame or the journal could not be written (disk full, folder not writable):
            nothing of this acquisition is left behind, every earlier one is intact.
        """
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        if not frames:
            raise ValueError("an acquisition needs at least one frame")
        keys = [(f.camera, int(f.index)) for f in frames]
        if len(set(keys)) != len(keys):
            raise ValueError("two frames of one camera with the same index")
        meta_text = json.dumps(dict(meta or {}), allow_nan=False, sort_keys=True)
        calibration_ids = tuple(int(c) for c in calibration_ids)
        acq_id = self._conn.execute(
            "SELECT COALESCE(MAX(id) + 1, ?) FROM acquisition", (self._first_id,)
        ).fetchone()[0]
        encoded = [_encode(acq_id, f) for f in frames]
        files = [(self.path / rel, data) for rel, data, *_ in encoded]
        self._write_files(files)
        try:
            with _sql_errors(self.path, "journalling an acquisition"), self._conn:
                self._conn.execute(
                    "INSERT INTO acquisition (id, kind, time_utc, time_s, trigger_seq, "
                    "trigger_source, meta) VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (acq_id, kind, _utc_now(), time_s, trigger_seq, trigger_source, meta_text),
                )
                self._conn.executemany(
                    "INSERT INTO acquisition_calibration VALUES (?, ?)",
                    [(acq_id, c) for c in calibration_ids],
                )
                self._conn.executemany(
                    "INSERT INTO frame (acquisition_id, camera, idx, path, sha256, width, height, "
                    "dtype, timestamp_s, camera_seq) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    [
                        (
                            acq_id,
                            f.camera,
                            int(f.index),
                            rel,
                            digest,
                            w,
                            h,
                            dtype,
                            f.timestamp_s,
                            f.camera_seq,
                        )  # fmt: skip
                        for f, (rel, _, digest, w, h, dtype) in zip(frames, encoded, strict=True)
                    ],
                )
        except BaseException:
            for path, _ in files:
                path.unlink(missing_ok=True)
            raise
        return read_acquisition(self._conn, acq_id)

    def add_point(
        self,
        acquisition_id: int,
        p_mm: Sequence[float] | np.ndarray,
        *,
        frame: str = "world",
        cov_mm2: np.ndarray | None = None,
        calibration_id: int | None = None,
        meta: Mapping[str, Any] | None = None,
    ) -> int:
        """Journal a probed point measured from an acquisition; its id.

        Parameters
        ----------
        acquisition_id : int
        p_mm : array of shape (3,), mm
        frame : str
            The frame ``p_mm`` is in (``world``: the scanner's).
        cov_mm2 : ndarray of shape (3, 3), mm^2, optional
        calibration_id : int, optional
            The tip calibration used.
        meta : mapping, optional
        """
        p = np.asarray(p_mm, dtype=np.float64).reshape(3)
        cov = (
            None
            if cov_mm2 is None
            else json.dumps(np.asarray(cov_mm2, float).reshape(3, 3).tolist())
        )
        with _sql_errors(self.path, "journalling a point"), self._conn:
            cur = self._conn.execute(
                "INSERT INTO point (acquisition_id, x_mm, y_mm, z_mm, frame, cov_mm2, "
                "calibration_id, meta) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    int(acquisition_id),
                    *map(float, p),
                    frame,
                    cov,
                    calibration_id,
                    json.dumps(dict(meta or {}), allow_nan=False, sort_keys=True),
                ),  # fmt: skip
            )
        return int(cur.lastrowid)

    def add_scan(
        self,
        acquisition_id: int,
        cloud_file: str | os.PathLike,
        *,
        n_points: int,
        calibration_id: int | None = None,
        meta: Mapping[str, Any] | None = None,
    ) -> int:
        """Copy a scan's point cloud into the session and journal it; its id."""
        source = Path(cloud_file)
        try:
            data = source.read_bytes()
        except OSError as exc:
            raise InputError(str(source), f"cannot be read ({exc.strerror or exc})") from None
        digest = sha256(data)
        rel = f"{SCANS}/{digest[:12]}_{source.name}"
        self._write_files([(self.path / rel, data)])
        with _sql_errors(self.path, "journalling a scan"), self._conn:
            cur = self._conn.execute(
                "INSERT INTO scan (acquisition_id, path, sha256, n_points, calibration_id, meta) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (
                    int(acquisition_id),
                    rel,
                    digest,
                    int(n_points),
                    calibration_id,
                    json.dumps(dict(meta or {}), allow_nan=False, sort_keys=True),
                ),  # fmt: skip
            )
        return int(cur.lastrowid)

    def _write_files(self, files: Sequence[tuple[Path, bytes]]) -> None:
        done: list[Path] = []
        try:
            for path, data in files:
                write_durable(path, data)
                done.append(path)
            for folder in {p.parent for p, _ in files}:
                fsync_dir(folder)
        except OSError as exc:
            for path in done:
                path.unlink(missing_ok=True)
            n = self._conn.execute("SELECT COUNT(*) FROM acquisition").fetchone()[0]
            raise HardwareError(
                f"session {self.path}: cannot write {path.relative_to(self.path)}: "
                f"{describe_os_error(exc)}; acquiring stopped, the {n} acquisition(s) "
                "committed before are intact"
            ) from None

    # ------------------------------------------------------------------ reading
    def acquisitions(self) -> list[AcquisitionRecord]:
        return _acquisitions(self._conn)

    def summary(self) -> SessionSummary:
        return _summary(self.path, self._conn)

    def verify(self) -> VerifyReport:
        return _verify(self.path, self._conn)


def open_session(path: str | os.PathLike, *, create: bool = False) -> Session:
    """:meth:`Session.open`; with ``create``, :meth:`Session.create` when no session is there."""
    path = Path(path)
    if create and not (path / JOURNAL).exists():
        return Session.create(path)
    return Session.open(path)


# ----------------------------------------------------------------------------- readers
def read_summary(path: str | os.PathLike) -> SessionSummary:
    """What the session in ``path`` holds (read only; safe while a writer is active).

    Raises
    ------
    InputError
        No session there, or not one of ours.
    """
    path = Path(path)
    with _reader(path) as conn:
        return _summary(path, conn)


def read_acquisitions(path: str | os.PathLike) -> list[AcquisitionRecord]:
    """Every committed acquisition, in order, with its frames (read only)."""
    path = Path(path)
    with _reader(path) as conn:
        return _acquisitions(conn)


def read_points(path: str | os.PathLike) -> list[PointRecord]:
    """Every probed point, in order (read only)."""
    path = Path(path)
    with _reader(path) as conn:
        return [_point(r) for r in conn.execute("SELECT * FROM point ORDER BY id")]


def verify_session(path: str | os.PathLike) -> VerifyReport:
    """Check every file a committed row references against its hash (read only)."""
    path = Path(path)
    with _reader(path) as conn:
        return _verify(path, conn)


EXPORT_COLUMNS = (
    "acquisition_id", "kind", "time_utc", "time_s", "trigger_seq", "trigger_source",
    "n_frames", "frames", "point_id", "x_mm", "y_mm", "z_mm", "point_frame",
    "point_calibration_id", "calibration_ids", "std_mm", "cov_mm2", "status", "note",
)  # fmt: skip


def export_csv(path: str | os.PathLike, out: str | os.PathLike) -> int:
    """Write one CSV row per probed point, and one per acquisition without a point.

    Columns :data:`EXPORT_COLUMNS`; ``frames`` lists the frame files (relative to the
    session folder) separated by ``;``; the point's columns are empty where the
    acquisition has no point yet. ``std_mm`` is the point's 3-D standard deviation
    (``sqrt(trace(cov))``) and ``cov_mm2`` its covariance (9 values, row by row,
    separated by ``;``) where journalled; ``status`` and ``note`` are the point's
    ``status`` and ``reason`` (meta), or the acquisition's ``measurement_status`` and
    ``measurement_reason`` where it has no point (a measurement that failed). Written
    atomically (temporary, then rename).

    Returns
    -------
    int
        The rows written (without the header).

    Raises
    ------
    InputError
        No session in ``path``, or ``out`` cannot be written.
    """
    path = Path(path)
    with _reader(path) as conn:
        rows = _export_rows(conn)
    out = Path(out)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f)
            writer.writerow(EXPORT_COLUMNS)
            writer.writerows(rows)
        os.replace(tmp, out)
    except OSError as exc:
        with contextlib.suppress(OSError):  # none was made where the folder is a file
            tmp.unlink(missing_ok=True)
        if isinstance(exc, NotADirectoryError):
            raise InputError(str(out), "cannot write: a path above it is a file") from None
        raise InputError(str(out), f"cannot write ({exc.strerror or exc})") from None
    return len(rows)


def _export_rows(conn: sqlite3.Connection) -> list[list[Any]]:
    """The rows of :func:`export_csv` (without the header)."""
    acquisitions = _acquisitions(conn)
    points: dict[int, list[PointRecord]] = {}
    for r in conn.execute("SELECT * FROM point ORDER BY id"):
        p = _point(r)
        points.setdefault(p.acquisition_id, []).append(p)
    rows = []
    for a in acquisitions:
        names = ";".join(f.path for f in a.frames)
        base = [a.id, a.kind, a.time_utc, _blank(a.time_s), _blank(a.trigger_seq),
                a.trigger_source or "", len(a.frames), names]  # fmt: skip
        cal = " ".join(str(c) for c in a.calibration_ids)
        for p in points.get(a.id, [None]):
            if p is None:
                status = [a.meta.get(f"measurement_{k}", "") for k in ("status", "reason")]
                rows.append([*base, "", "", "", "", "", "", cal, "", "", *status])
            else:
                uncertainty = ["", ""]
                if p.cov_mm2 is not None:
                    cov = np.asarray(p.cov_mm2, dtype=np.float64)
                    uncertainty = [f"{np.sqrt(max(np.trace(cov), 0.0)):.6f}",
                                   ";".join(f"{v:.9g}" for v in cov.ravel())]  # fmt: skip
                rows.append([*base, p.id, *(f"{v:.6f}" for v in p.p_mm), p.frame,
                             _blank(p.calibration_id), cal, *uncertainty,
                             p.meta.get("status", ""), p.meta.get("reason", "")])  # fmt: skip
    return rows


def _blank(value: Any) -> Any:
    return "" if value is None else value


# ----------------------------------------------------------------------------- internals
def _check_session(path: Path) -> None:
    if not path.is_dir():
        raise InputError(str(path), "no such session folder")
    if not (path / JOURNAL).is_file():
        raise InputError(str(path), f"not a session folder (no {JOURNAL})")


def _check_meta(conn: sqlite3.Connection, path: Path) -> dict[str, str]:
    try:
        meta = dict(conn.execute("SELECT key, value FROM meta"))
    except (sqlite3.DatabaseError, ValueError) as exc:
        raise InputError(str(path / JOURNAL), f"not a session journal ({exc})") from None
    if meta.get("format") != SESSION_FORMAT:
        raise InputError(str(path / JOURNAL), f"format {meta.get('format')!r}, not a session")
    version = meta.get("version")
    if not (isinstance(version, str) and version.isdigit()):
        raise InputError(str(path / JOURNAL), f"the session version is {version!r}, not a number")
    if int(version) > SESSION_VERSION:
        raise InputError(
            str(path / JOURNAL),
            f"session version {meta['version']} is newer than this probescan's "
            f"({SESSION_VERSION}): upgrade probescan",
        )
    return meta


def _lock(path: Path) -> int:
    try:
        fd = os.open(path / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise HardwareError(f"session {path}: {describe_os_error(exc)} ({exc.strerror})") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise HardwareError(
            f"session {path}: another process is writing it (only one may; "
            "'probescan session show' reads it safely meanwhile)"
        ) from None
    return fd


def _connect(db: Path, path: Path) -> sqlite3.Connection:
    try:
        conn = sqlite3.connect(db, isolation_level=None, check_same_thread=False)
        conn.row_factory = sqlite3.Row
        # WAL: readers run beside the writer, a commit appends to the WAL only.
        # synchronous=FULL: the WAL is fsynced at every commit, so an acquisition whose
        # line was printed survives a power cut too (NORMAL survives a killed process but
        # may lose the last commits on power loss); one fsync per button press is nothing.
        mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
        if mode.lower() != "wal":
            raise HardwareError(f"session {path}: the journal cannot use WAL mode (got {mode})")
        conn.execute("PRAGMA synchronous = FULL")
        conn.execute("PRAGMA foreign_keys = ON")
        conn.execute("PRAGMA busy_timeout = 5000")
    except sqlite3.DatabaseError as exc:
        raise HardwareError(f"session {path}: cannot open the journal ({exc})") from None
    conn.isolation_level = "DEFERRED"  # `with conn:` is one transaction
    return conn


class _sql_errors:
    """SQLite's disk and permission errors as HardwareError (the transaction rolls back)."""

    def __init__(self, path: Path, doing: str):
        self.path, self.doing = path, doing

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if isinstance(exc, sqlite3.DatabaseError) and not isinstance(exc, sqlite3.IntegrityError):
            text = str(exc)
            if "full" in text:
                reason = "the disk is full"
            elif "readonly" in text or "read-only" in text:
                reason = "the session folder is not writable"
            else:
                reason = text
            raise HardwareError(
                f"session {self.path}: {self.doing} failed: {reason}; acquiring stopped, what "
                "was committed before is intact"
            ) from None
        return False


def _check_integrity(conn: sqlite3.Connection, path: Path) -> None:
    """Refuse a journal SQLite finds damaged (``PRAGMA quick_check``: every page read once).

    Raises
    ------
    InputError
        Naming the journal and SQLite's first finding.
    """
    try:
        findings = [r[0] for r in conn.execute("PRAGMA quick_check(5)")]
    except (sqlite3.DatabaseError, ValueError) as exc:  # ValueError: text that is not UTF-8
        findings = [str(exc)]
    if findings != ["ok"]:
        found = "; ".join(" ".join(f.split()) for f in findings)
        raise InputError(
            str(path / JOURNAL),
            f"the journal is damaged (SQLite: {found}): nothing read from it can be trusted; "
            "restore it from a copy",
        )


class _reader:
    """A read-only connection to a session's journal, checked whole first; any SQLite
    error while reading is an InputError naming the journal."""

    def __init__(self, path: Path):
        _check_session(path)
        self.path = path
        uri = (path / JOURNAL).resolve().as_uri() + "?mode=ro"
        try:
            self.conn = sqlite3.connect(uri, uri=True)
            self.conn.row_factory = sqlite3.Row
            self.conn.execute("PRAGMA busy_timeout = 5000")
        except sqlite3.DatabaseError as exc:
            raise InputError(str(path / JOURNAL), f"cannot be read ({exc})") from None
        try:
            _check_integrity(self.conn, path)
            self.meta = _check_meta(self.conn, path)
        except BaseException:
            self.conn.close()
            raise

    def __enter__(self) -> sqlite3.Connection:
        return self.conn

    def __exit__(self, kind, exc, tb) -> None:
        self.conn.close()
        if isinstance(exc, sqlite3.DatabaseError):
            raise InputError(str(self.path / JOURNAL), f"cannot be read ({exc})") from None
        if isinstance(exc, _MALFORMED):  # a value no writer of ours puts there
            raise InputError(
                str(self.path / JOURNAL),
                f"holds a malformed value ({type(exc).__name__}: {exc}): edited by hand?",
            ) from None


_MALFORMED = (ArithmeticError, AttributeError, IndexError, KeyError, TypeError, ValueError)


def _encode(acq_id: int, f: RawFrame) -> tuple[str, bytes, str, int, int, str]:
    if not _NAME.match(f.camera):
        raise ValueError(f"camera name {f.camera!r}: use letters, digits, '-' and '_'")
    image = np.asarray(f.image)
    if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"frames are grey uint8 or uint16 images, got {image.dtype} {image.shape}")
    ok, png = cv2.imencode(".png", np.ascontiguousarray(image), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError("the frame could not be encoded as PNG")
    data = png.tobytes()
    h, w = image.shape
    rel = f"{FRAMES}/a{acq_id:06d}_{f.camera}_{int(f.index):03d}.png"
    return rel, data, sha256(data), w, h, str(image.dtype)


def _referenced(conn: sqlite3.Connection) -> set[str]:
    """Every file path a committed row references (relative to the folder)."""
    referenced = {r[0] for r in conn.execute("SELECT path FROM frame")}
    referenced |= {r[0] for r in conn.execute("SELECT path FROM calibration")}
    referenced |= {r[0] for r in conn.execute("SELECT path FROM scan")}
    return referenced


_ACQUISITION_FILE = re.compile(r"^a(\d{6,})_")


def _highest_acquisition(folder: Path) -> int:
    """The highest acquisition number among the frame files in ``folder`` (0: none)."""
    if not folder.is_dir():
        return 0
    numbers = [int(m.group(1)) for p in folder.iterdir() if (m := _ACQUISITION_FILE.match(p.name))]
    return max(numbers, default=0)


def _free_name(folder: Path, name: str) -> Path:
    """``folder/name``, or ``folder/<stem>.<n><suffix>`` when that exists (never replaced)."""
    target = folder / name
    n = 1
    while target.exists():
        stem, dot, suffix = name.partition(".")
        target = folder / f"{stem}.{n}{dot}{suffix}"
        n += 1
    return target


def _recover(path: Path, referenced: set[str], *, new_journal: bool = False) -> RecoveryReport:
    """Remove temporaries, move files no row references to orphans/ (never over one there)."""
    removed, orphans = [], []
    try:
        for sub in (FRAMES, CALIBRATIONS, SCANS):
            folder = path / sub
            folder.mkdir(exist_ok=True)
            for p in sorted(folder.iterdir()):
                rel = f"{sub}/{p.name}"
                if is_temp(p):
                    p.unlink()
                    removed.append(rel)
                elif p.is_file() and rel not in referenced:
                    (path / ORPHANS).mkdir(exist_ok=True)
                    target = _free_name(path / ORPHANS, p.name)
                    shutil.move(p, target)
                    orphans.append(f"{ORPHANS}/{target.name}")
        for p in path.iterdir():  # an interrupted CSV export or similar
            if is_temp(p):
                p.unlink()
                removed.append(p.name)
    except OSError as exc:
        raise HardwareError(
            f"session {path}: cannot clean up after a crash ({describe_os_error(exc)})"
        ) from None
    if removed or orphans:
        fsync_dir(path / FRAMES)
        fsync_dir(path / ORPHANS)
    return RecoveryReport(tuple(removed), tuple(orphans), new_journal and bool(orphans))


def _frame(r: sqlite3.Row) -> FrameRecord:
    keys = ("id", "acquisition_id", "camera", "idx", "path", "sha256", "width", "height", "dtype",
            "timestamp_s", "camera_seq")  # fmt: skip
    return FrameRecord(*(r[k] for k in keys))


def _calibration(r: sqlite3.Row) -> CalibrationRecord:
    return CalibrationRecord(r["id"], r["kind"], r["source_path"], r["path"], r["sha256"],
                             r["size_bytes"], r["added_utc"], r["note"])  # fmt: skip


def _point(r: sqlite3.Row) -> PointRecord:
    cov = None if r["cov_mm2"] is None else tuple(tuple(row) for row in json.loads(r["cov_mm2"]))
    return PointRecord(r["id"], r["acquisition_id"], (r["x_mm"], r["y_mm"], r["z_mm"]), r["frame"],
                       cov, r["calibration_id"], json.loads(r["meta"]))  # fmt: skip


def _acquisition(r: sqlite3.Row, frames, cals) -> AcquisitionRecord:
    return AcquisitionRecord(r["id"], r["kind"], r["time_utc"], r["time_s"], r["trigger_seq"],
                             r["trigger_source"], json.loads(r["meta"]), tuple(frames),
                             tuple(cals))  # fmt: skip


def read_acquisition(conn: sqlite3.Connection, acq_id: int) -> AcquisitionRecord:
    r = conn.execute("SELECT * FROM acquisition WHERE id = ?", (acq_id,)).fetchone()
    rows = conn.execute(
        "SELECT * FROM frame WHERE acquisition_id = ? ORDER BY camera, idx", (acq_id,)
    )
    frames = [_frame(f) for f in rows]
    cals = [c[0] for c in conn.execute(
        "SELECT calibration_id FROM acquisition_calibration WHERE acquisition_id = ? "
        "ORDER BY calibration_id", (acq_id,))]  # fmt: skip
    return _acquisition(r, frames, cals)


def _acquisitions(conn: sqlite3.Connection) -> list[AcquisitionRecord]:
    frames: dict[int, list[FrameRecord]] = {}
    for f in conn.execute("SELECT * FROM frame ORDER BY acquisition_id, camera, idx"):
        frames.setdefault(f["acquisition_id"], []).append(_frame(f))
    cals: dict[int, list[int]] = {}
    for a, c in conn.execute("SELECT * FROM acquisition_calibration ORDER BY 1, 2"):
        cals.setdefault(a, []).append(c)
    return [
        _acquisition(r, frames.get(r["id"], []), cals.get(r["id"], []))
        for r in conn.execute("SELECT * FROM acquisition ORDER BY id")
    ]


def _summary(path: Path, conn: sqlite3.Connection) -> SessionSummary:
    meta = dict(conn.execute("SELECT key, value FROM meta"))
    kinds = dict(conn.execute("SELECT kind, COUNT(*) FROM acquisition GROUP BY kind ORDER BY kind"))
    first, last = conn.execute("SELECT MIN(time_utc), MAX(time_utc) FROM acquisition").fetchone()
    count = {
        t: conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
        for t in ("frame", "point", "scan")
    }
    cals = tuple(_calibration(r) for r in conn.execute("SELECT * FROM calibration ORDER BY id"))
    temps = tuple(
        f"{sub}/{p.name}"
        for sub in (FRAMES, CALIBRATIONS, SCANS)
        if (path / sub).is_dir()
        for p in sorted((path / sub).iterdir())
        if is_temp(p)
    )
    return SessionSummary(str(path), meta["format"], int(meta["version"]), meta["created_utc"],
                          kinds, count["frame"], count["point"], count["scan"], first, last,
                          cals, temps)  # fmt: skip


def _verify(path: Path, conn: sqlite3.Connection) -> VerifyReport:
    rows = [(r[0], r[1]) for r in conn.execute("SELECT path, sha256 FROM frame ORDER BY id")]
    rows += [(r[0], r[1]) for r in conn.execute("SELECT path, sha256 FROM calibration ORDER BY id")]
    rows += [(r[0], r[1]) for r in conn.execute("SELECT path, sha256 FROM scan ORDER BY id")]
    missing, mismatched = [], []
    for rel, digest in rows:
        p = path / rel
        if not p.is_file():
            missing.append(rel)
        elif file_sha256(p) != digest:
            mismatched.append(rel)
    return VerifyReport(len(rows), tuple(missing), tuple(mismatched))
