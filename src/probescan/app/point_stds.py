"""A probed point's predicted std in its two parts, read back from its journalled meta.

A tip's predicted covariance is the press's own part (corner noise, the tip calibration,
the flag model: what the operator's limit ``--max-tip-std-mm`` holds, and what a retake
changes) plus the rig calibration's part (one error shared by every press and by the scan
of the same rig, which no retake lowers). Their 3-D stds add in squares:
``std_mm ** 2 = std_press_mm ** 2 + std_rig_mm ** 2``
(:class:`probescan.probe.measure.TipMeasurement`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any


def point_stds(meta: Mapping[str, Any]) -> dict[str, float | None]:
    """The 3-D stds of a journalled tip, mm.

    Parameters
    ----------
    meta : mapping
        The point's meta: ``std_mm`` (total), ``std_rig_mm`` and ``std_press_mm`` where
        journalled.

    Returns
    -------
    dict
        ``std_mm`` (total), ``std_press_mm`` (stored, else ``sqrt(std_mm^2 - std_rig_mm^2)``)
        and ``std_rig_mm``; None where the meta cannot tell (a point journalled without its
        rig part: neither part is known).
    """
    std, rig, press = (_number(meta.get(k)) for k in ("std_mm", "std_rig_mm", "std_press_mm"))
    if press is None and std is not None and rig is not None:
        press = math.sqrt(max(std * std - rig * rig, 0.0))
    return {"std_mm": std, "std_press_mm": press, "std_rig_mm": rig}


def largest_rig_std_mm(stds: Iterable[Mapping[str, float | None]]) -> float | None:
    """The largest ``std_rig_mm`` of the points' :func:`point_stds` (None when none is
    known): the session's one figure for the rig calibration's part, which varies little
    over the measuring volume."""
    known = [s["std_rig_mm"] for s in stds if s.get("std_rig_mm") is not None]
    return max(known) if known else None


def _number(v: Any) -> float | None:
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    return float(v) if ok else None
