"""Probed-point files: ``probe_points.csv``, one row per probed point.

The whole file is rewritten after each point (atomically, through
:func:`probescan.io.files.write_atomic`), so an interruption never loses a point already
written nor leaves half a file.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence

import numpy as np

from probescan.errors import InputError
from probescan.inspection.probed import ProbedPoint
from probescan.io.files import parsing, read_text, write_text_atomic

CSV_COLUMNS = (
    "id", "x_mm", "y_mm", "z_mm", "std_mm", "faces",
    "distance_scan_mm", "distance_mesh_mm", "status",
)  # fmt: skip


def _num(x: float, digits: int) -> str:
    return "" if not math.isfinite(x) else f"{x:.{digits}f}"


def probe_points_csv(points: Sequence[ProbedPoint]) -> str:
    """The text of ``probe_points.csv``: a header, then one row per point (NaN as empty)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for p in points:
        w.writerow(
            [
                p.point_id, _num(p.p_world[0], 4), _num(p.p_world[1], 4), _num(p.p_world[2], 4),
                _num(p.std_mm, 4), " ".join(map(str, p.face_ids)),
                _num(p.distance_scan_mm, 4), _num(p.distance_mesh_mm, 4), p.status,
            ]
        )  # fmt: skip
    return buf.getvalue()


def write_probe_points(path: str | os.PathLike, points: Sequence[ProbedPoint]) -> None:
    """Write ``probe_points.csv`` (atomically: rewrite it with every point after each press)."""
    write_text_atomic(path, probe_points_csv(points))


def read_probe_points(path: str | os.PathLike) -> tuple[ProbedPoint, ...]:
    """Read ``probe_points.csv`` back (to resume a session); InputError naming the row."""
    text = read_text(path, what="a probe points file")
    with parsing(path, "probe points file"):
        rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(rows[0]) != CSV_COLUMNS:
        raise InputError(
            str(path), f"not a probe points file (header must be {','.join(CSV_COLUMNS)})"
        )

    def num(s: str) -> float:
        return float(s) if s.strip() else float("nan")

    out = []
    for n, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        try:
            if len(row) != len(CSV_COLUMNS):
                raise ValueError(f"{len(row)} fields, expected {len(CSV_COLUMNS)}")
            p = np.array([num(row[1]), num(row[2]), num(row[3])])
            p.setflags(write=False)
            out.append(
                ProbedPoint(
                    int(row[0]), p, num(row[4]), tuple(int(k) for k in row[5].split()),
                    num(row[6]), num(row[7]), row[8],
                )
            )  # fmt: skip
        except ValueError as exc:
            raise InputError(str(path), f"line {n}: {exc}") from None
    return tuple(out)
