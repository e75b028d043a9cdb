"""Probed points from files and sessions, and one feature fitted to them.

A points file is CSV with a header naming ``x,y,z`` (mm) or ``x_mm,y_mm,z_mm`` (as
``probescan session export`` writes it), optionally ``cov_mm2`` (the nine entries of each
point's covariance, row by row, separated by ``;``) and ``id``; rows without coordinates
(an acquisition without a point) are skipped, and so are rows whose ``status`` column says
``rejected`` or ``failed``. A session's points are its journalled tips whose status is
``ok``, with their covariances.
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass

import numpy as np

from probescan.errors import EstimationError, InputError
from probescan.geometry.features import KINDS, METHODS
from probescan.inspection.features import MATERIAL_SIDES, Feature, fit_feature
from probescan.io.files import read_text
from probescan.session.journal import read_points

FIT_KINDS = KINDS
FIT_METHODS = METHODS
__all__ = ["FIT_KINDS", "FIT_METHODS", "MATERIAL_SIDES", "PointSet", "fit_points_file",
           "read_points_csv", "read_session_points"]  # fmt: skip
_COLUMNS = (("x", "y", "z"), ("x_mm", "y_mm", "z_mm"))
_SKIPPED_STATUS = ("rejected", "failed", "error")


@dataclass(frozen=True, eq=False)
class PointSet:
    """Probed points with what is known of them.

    Parameters
    ----------
    p : ndarray of shape (N, 3), float64, mm
    cov : ndarray of shape (N, 3, 3), mm^2, or None
        Each point's covariance, where every point has one.
    ids : tuple of int
        The points' ids (their row numbers in a file, from 1; their ids in a session).
    source : str
        The file or folder, for messages.
    tip_radius_mm : float or None
        The ball's radius the session's points were measured with (None for a file).
    n_skipped : int
        Rows or points left out (no coordinates, rejected).
    """

    p: np.ndarray
    cov: np.ndarray | None
    ids: tuple[int, ...]
    source: str
    tip_radius_mm: float | None = None
    n_skipped: int = 0

    def select(self, ids) -> PointSet:
        """The points with these ids, in that order; InputError naming a missing one."""
        where = {i: k for k, i in enumerate(self.ids)}
        missing = [i for i in ids if i not in where]
        if missing:
            raise InputError(self.source, f"no point with id {', '.join(map(str, missing))}")
        k = [where[i] for i in ids]
        return PointSet(
            self.p[k], None if self.cov is None else self.cov[k], tuple(ids), self.source,
            self.tip_radius_mm,
        )  # fmt: skip


def _number(text: str, where: str, source: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError(source, f"{where}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise InputError(source, f"{where}: {text!r} is not a finite number")
    return v


def read_points_csv(path: str | os.PathLike) -> PointSet:
    """The points of a CSV file (module doc).

    Raises
    ------
    InputError
        No such file, no ``x,y,z`` columns in the header, a value that is not a number, a
        covariance that is not nine numbers, or no point at all.
    """
    source = str(path)
    rows = list(csv.reader(io.StringIO(read_text(path, what="a CSV file of points"))))
    if not rows:
        raise InputError(source, "empty: expected a header line x,y,z")
    header = [h.strip().lower() for h in rows[0]]
    names = next((c for c in _COLUMNS if all(n in header for n in c)), None)
    if names is None:
        raise InputError(source, f"the header {','.join(rows[0])!r} names no x,y,z columns (mm)")
    ix = [header.index(n) for n in names]
    icov = header.index("cov_mm2") if "cov_mm2" in header else None
    iid = next((header.index(n) for n in ("id", "point_id") if n in header), None)
    istatus = header.index("status") if "status" in header else None
    p, cov, ids, skipped = [], [], [], 0
    for line, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        cells = row + [""] * (len(header) - len(row))
        status = cells[istatus].strip().lower() if istatus is not None else ""
        if all(not cells[i].strip() for i in ix) or status in _SKIPPED_STATUS:
            skipped += 1
            continue
        p.append([_number(cells[i].strip(), f"line {line}", source) for i in ix])
        if icov is not None and cells[icov].strip():
            values = [_number(v, f"line {line} cov_mm2", source) for v in cells[icov].split(";")]
            if len(values) != 9:
                raise InputError(source, f"line {line}: cov_mm2 needs 9 values, got {len(values)}")
            cov.append(np.reshape(values, (3, 3)))
        ident = cells[iid].strip() if iid is not None else ""
        ids.append(int(_number(ident, f"line {line} id", source)) if ident else len(ids) + 1)
    if not p:
        raise InputError(source, "no points (every row lacks coordinates or was rejected)")
    return PointSet(
        np.array(p), np.array(cov) if len(cov) == len(p) else None, tuple(ids), source,
        None, skipped,
    )  # fmt: skip


def read_session_points(path: str | os.PathLike) -> PointSet:
    """The accepted probed points of a session (status ``ok``), with their covariances.

    Raises
    ------
    InputError
        No session there, or no accepted point in it.
    """
    records = read_points(path)
    ok = [r for r in records if r.meta.get("status", "ok") == "ok"]
    if not ok:
        raise InputError(str(path), f"no accepted probed point in the session ({len(records)} "
                         "points journalled)")  # fmt: skip
    cov = None
    if all(r.cov_mm2 is not None for r in ok):
        cov = np.array([r.cov_mm2 for r in ok], dtype=np.float64)
    radii = {float(r.meta["tip_radius_mm"]) for r in ok if "tip_radius_mm" in r.meta}
    return PointSet(
        np.array([r.p_mm for r in ok], dtype=np.float64), cov, tuple(r.id for r in ok),
        str(path), radii.pop() if len(radii) == 1 else None, len(records) - len(ok),
    )  # fmt: skip


def fit_points_file(
    kind: str,
    path: str | os.PathLike,
    *,
    method: str = "lsq",
    tip_radius_mm: float = 0.0,
    material: str | None = None,
) -> Feature:
    """One feature fitted to the points of a CSV file (``probescan fit``).

    Errors name the file: a fit the points cannot give is reported as
    ``<file>: <why>``.
    """
    points = read_points_csv(path)
    try:
        return fit_feature(
            kind, points.p, method=method, cov_points=points.cov, tip_radius_mm=tip_radius_mm,
            material=material, name=f"{kind} of {os.path.basename(str(path))}",
        )  # fmt: skip
    except EstimationError as exc:
        raise type(exc)(f"{path}: {exc}") from None
