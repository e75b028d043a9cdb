"""Scans started from the operator's page: the scan of ``probescan scan``, kept in the session.

Each scan runs :func:`probescan.app.scan.scan` over the devices of
:func:`probescan.devices.open.open_scanner` (the serve command's ``--cameras`` and
``--projector``) in a thread of its own, into a folder of the session that no later scan
reuses: ``SESSION/scan_runs/NNN/`` (``left/``, ``right/``, ``sequence.json``,
``cloud.ply``, ``scan.json``, with binned cameras ``rig.json``: what ``probescan scan -o``
writes, and reconstructs again the same way). Its progress is the scan's own
(``capturing 12/44``, ``writing images``, ``decoding``...); a cancel stops it at its next
step, the images it wrote stay. Scans of earlier servings of the session are listed
from their folders.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from probescan.app.scan import scan
from probescan.devices.open import open_scanner
from probescan.devices.spec import CameraSpec, ProjectorSpec
from probescan.errors import InputError, ProbescanError
from probescan.io.ply import read_ply

SCAN_RUNS = "scan_runs"
"""The session's sub-folder of the page's scans, one numbered folder each."""

MAX_VIEW_POINTS = 30_000
"""Points of a scan's cloud sent to the page's 3-D view (an evenly spaced sample)."""


class ScanCancelled(Exception):
    """Raised by a scan's progress callback once it is cancelled (not an error)."""


@dataclass(eq=False)
class ScanJob:
    """One scan of the page: where it writes and how far it is.

    Attributes
    ----------
    id : int
        1 for the session's first scan, +1 per scan (its folder's number).
    folder : Path
    status : str
        ``running``, ``done``, ``failed``, ``cancelled`` or ``incomplete`` (a folder of an
        earlier serving without its ``scan.json``).
    step : str
        The scan's current step (``capturing``, ``writing images``, ``decoding``...).
    done, total : int
        Its progress in that step.
    started_utc : str
    error : str or None
        Why it failed.
    summary : dict or None
        ``scan.json`` once done.
    """

    id: int
    folder: Path
    status: str = "running"
    step: str = "starting"
    done: int = 0
    total: int = 0
    started_utc: str = ""
    error: str | None = None
    summary: dict | None = None
    cancel: threading.Event = field(default_factory=threading.Event)
    seconds: float = 0.0

    def to_dict(self) -> dict:
        s = self.summary or {}
        return {"id": self.id, "folder": str(self.folder), "status": self.status,
                "step": self.step, "done": self.done, "total": self.total,
                "started_utc": self.started_utc, "error": self.error,
                "n_points": s.get("n_points"), "image_size": s.get("image_size"),
                "n_frames": s.get("n_frames"), "seconds": round(self.seconds, 3)}  # fmt: skip


class Scans:
    """The page's scans of one session.

    Parameters
    ----------
    session_dir : Path
    rig_json : Path
        The calibrated rig the scans are reconstructed with.
    cameras : CameraSpec
    projector : ProjectorSpec
    binning : float, optional
        The cameras' binning in scans (the rig is binned to match); default the virtual
        world's ``scan_binning``, 1 for real cameras.
    on_change : callable, optional
        Called (no argument) when a scan ends.
    """

    def __init__(self, session_dir: Path, rig_json: Path, cameras: CameraSpec,
                 projector: ProjectorSpec, *, binning: float | None = None,
                 on_change: Callable[[], None] | None = None):  # fmt: skip
        self.root = Path(session_dir) / SCAN_RUNS
        self.rig_json = Path(rig_json)
        self.cameras, self.projector = cameras, projector
        self.binning = binning
        self.on_change = on_change
        self._lock = threading.Lock()
        self._jobs: dict[int, ScanJob] = {j.id: j for j in _earlier(self.root)}
        self._clouds: dict[int, np.ndarray] = {}

    # ------------------------------------------------------------------ jobs
    def running(self) -> ScanJob | None:
        with self._lock:
            return next((j for j in self._jobs.values() if j.status == "running"), None)

    def new_job(self) -> ScanJob:
        """A job in a new folder (the next number; never one that exists).

        Raises
        ------
        InputError
            A scan is running already, or the folder cannot be made.
        """
        with self._lock:
            if any(j.status == "running" for j in self._jobs.values()):
                raise InputError("scan", "a scan is running: wait for it or cancel it")
            n = max([0, *self._jobs, *_numbers(self.root)]) + 1
            folder = self.root / f"{n:03d}"
            try:
                folder.mkdir(parents=True, exist_ok=False)
            except OSError as exc:
                raise InputError(str(folder), f"cannot make the scan's folder "
                                 f"({exc.strerror or exc})") from None  # fmt: skip
            job = ScanJob(n, folder, started_utc=_now_utc())
            self._jobs[n] = job
        return job

    def run(self, job: ScanJob) -> None:
        """Open the scanner and scan into ``job.folder`` (in the caller's thread); the
        job's status says how it ended (never raises)."""
        t0 = time.perf_counter()

        def progress(step: str, done: int, total: int) -> None:
            if job.cancel.is_set():
                raise ScanCancelled
            job.step, job.done, job.total = step, int(done), int(total)

        try:
            scanner = open_scanner(self.cameras, self.projector)
            binning = self.binning
            if binning is None:
                binning = scanner.truth.world.scan_binning if scanner.truth is not None else 1.0
            result = scan(self.rig_json, scanner, job.folder, binning=binning,
                          progress=progress)  # fmt: skip
            with self._lock:
                self._clouds[job.id] = np.asarray(result.reconstruction.cloud.p, np.float64)
                job.summary = result.to_dict()
                job.status, job.step = "done", "done"
        except ScanCancelled:
            job.status = "cancelled"
        except ProbescanError as exc:
            job.status, job.error = "failed", str(exc)
        except Exception as exc:  # a device back-end's own error: said, never silent
            job.status, job.error = "failed", f"{type(exc).__name__}: {exc}"
        finally:
            job.seconds = time.perf_counter() - t0
            if self.on_change is not None:
                self.on_change()

    def cancel(self, scan_id: int) -> dict:
        """Ask a running scan to stop at its next step.

        Raises
        ------
        InputError
            No such scan (``no such scan``), or it is not running.
        """
        job = self._job(scan_id)
        if job.status != "running":
            raise InputError("scan", f"scan {scan_id} is {job.status}, not running")
        job.cancel.set()
        return job.to_dict()

    def list(self) -> list[dict]:
        with self._lock:
            return [j.to_dict() for j in sorted(self._jobs.values(), key=lambda j: j.id)]

    def get(self, scan_id: int) -> dict:
        return self._job(scan_id).to_dict()

    def latest(self) -> dict | None:
        with self._lock:
            return self._jobs[max(self._jobs)].to_dict() if self._jobs else None

    def _job(self, scan_id: int) -> ScanJob:
        with self._lock:
            job = self._jobs.get(int(scan_id))
        if job is None:
            raise InputError("scan", f"no such scan {scan_id}")
        return job

    # ------------------------------------------------------------------ clouds
    def cloud(self, scan_id: int) -> np.ndarray:
        """A done scan's cloud, (N, 3) float64 mm in the rig's world (read from its
        ``cloud.ply`` once for scans of an earlier serving).

        Raises
        ------
        InputError
            No such scan, not done, or its cloud cannot be read.
        """
        job = self._job(scan_id)
        if job.status != "done":
            raise InputError("scan", f"scan {scan_id} is {job.status}: no cloud")
        with self._lock:
            p = self._clouds.get(job.id)
        if p is None:
            p = np.asarray(read_ply(job.folder / "cloud.ply").p, np.float64)
            with self._lock:
                self._clouds[job.id] = p
        return p

    def view_cloud(self, scan_id: int) -> np.ndarray:
        """At most :data:`MAX_VIEW_POINTS` of the cloud, evenly spaced, (M, 3) float32."""
        p = self.cloud(scan_id)
        if len(p) > MAX_VIEW_POINTS:
            p = p[np.linspace(0, len(p) - 1, MAX_VIEW_POINTS).astype(np.int64)]
        return np.ascontiguousarray(p, dtype="<f4")

    def latest_done(self) -> int | None:
        """The newest done scan's id."""
        with self._lock:
            done = [j.id for j in self._jobs.values() if j.status == "done"]
        return max(done) if done else None


def _numbers(root: Path) -> list[int]:
    try:
        return [int(p.name) for p in root.iterdir() if p.name.isdigit()]
    except OSError:
        return []


def _earlier(root: Path) -> list[ScanJob]:
    """The scans of earlier servings, from their folders."""
    jobs = []
    for n in sorted(_numbers(root)):
        folder = root / f"{n:03d}"
        job = ScanJob(n, folder, status="incomplete", step="")
        try:
            job.summary = json.loads((folder / "scan.json").read_text(encoding="utf-8"))
            job.status = job.step = "done"
        except (OSError, ValueError):
            pass
        jobs.append(job)
    return jobs


def _now_utc() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
