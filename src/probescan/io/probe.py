"""Tip-calibration files: ``probe.json``.

``probe.json`` is versioned JSON (``format`` ``probescan.probe_calibration``, ``version``
1) bound to the flag model it was made with by that model's fingerprint: reading it for
another flag is an :class:`~probescan.errors.InputError` that says so.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from probescan.errors import InputError
from probescan.flag.model import FlagModel
from probescan.io.files import parsing, read_text, write_text_atomic
from probescan.probe.tip_calibration import (
    FaceTipCalibration,
    PlaneReport,
    ProbeCalibration,
    TipSpec,
)

PROBE_FORMAT = "probescan.probe_calibration"
PROBE_VERSION = 1


def probe_calibration_to_dict(cal: ProbeCalibration) -> dict[str, Any]:
    """The calibration as a JSON-ready dict of the ``probescan.probe_calibration`` format."""
    return {
        "format": PROBE_FORMAT,
        "version": PROBE_VERSION,
        "units": "mm",
        "flag_fingerprint": cal.flag_fingerprint,
        "flag_measured": cal.flag_measured,
        "tip": {"kind": cal.tip.kind, "radius_mm": cal.tip.radius_mm},
        "method": cal.method,
        "faces": [
            {
                "id": f.face_id,
                "method": f.method,
                "p_tip_face": f.p_tip_face.tolist(),
                "cov_face": np.asarray(f.cov_face).tolist(),
                "p_tip_flag": f.p_tip_flag.tolist(),
                "cov_flag": np.asarray(f.cov_flag).tolist(),
                "std_mm": f.std_mm,
                "rms_mm": f.rms_mm,
                "angle_deg": f.angle_deg,
                "n_used": f.n_used,
                "planes": [
                    {
                        "n_points": p.n_points,
                        "n_near": p.n_near,
                        "n_inliers": p.n_inliers,
                        "rms_mm": p.rms_mm,
                        "normal_world": np.asarray(p.normal_world).tolist(),
                    }
                    for p in f.planes
                ],
            }
            for f in cal.faces
        ],
    }


def _vector(value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite numbers of shape {shape}")
    return a


def probe_calibration_from_dict(
    d: Mapping[str, Any], *, source: str = "probe calibration", flag: FlagModel | None = None
) -> ProbeCalibration:
    """A calibration from its dict; InputError naming ``source`` when malformed.

    Parameters
    ----------
    d : mapping
    source : str
        The file's name, for messages.
    flag : FlagModel, optional
        The flag in use: a calibration made with another flag model is refused.
    """
    if d.get("format") != PROBE_FORMAT:
        raise InputError(source, f"not a probescan probe calibration (format {d.get('format')!r})")
    if d.get("version") != PROBE_VERSION:
        raise InputError(source, f"unsupported probe calibration version {d.get('version')!r}")
    try:
        tip = TipSpec(str(d["tip"]["kind"]), float(d["tip"]["radius_mm"]))
        faces = []
        for e in d["faces"]:
            planes = tuple(
                PlaneReport(
                    int(p["n_points"]), int(p["n_near"]), int(p["n_inliers"]),
                    float(p["rms_mm"]), _vector(p["normal_world"], (3,), "normal_world"),
                )
                for p in e.get("planes", [])
            )  # fmt: skip
            faces.append(
                FaceTipCalibration(
                    face_id=int(e["id"]),
                    method=str(e["method"]),
                    p_tip_face=_vector(e["p_tip_face"], (3,), "p_tip_face"),
                    cov_face=_vector(e["cov_face"], (3, 3), "cov_face"),
                    p_tip_flag=_vector(e["p_tip_flag"], (3,), "p_tip_flag"),
                    cov_flag=_vector(e["cov_flag"], (3, 3), "cov_flag"),
                    rms_mm=float(e["rms_mm"]),
                    planes=planes,
                    angle_deg=float(e["angle_deg"]),
                    n_used=int(e["n_used"]),
                )
            )
        if not faces:
            raise ValueError("no face")
        fingerprint = str(d["flag_fingerprint"])
        cal = ProbeCalibration(
            faces=tuple(sorted(faces, key=lambda f: f.face_id)),
            flag_fingerprint=fingerprint,
            flag_measured=bool(d["flag_measured"]),
            tip=tip,
        )
    except InputError as exc:
        raise InputError(source, exc.problem) from None
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(source, f"malformed probe calibration: {exc}") from None
    if flag is not None and fingerprint != flag.fingerprint:
        raise InputError(
            source,
            f"calibrated with flag {fingerprint}, but the flag in use is {flag.fingerprint} "
            f"({flag.name}{', measured' if flag.measured else ', nominal'}): this probe.json "
            "belongs to another flag; calibrate the tip with this one",
        )
    return cal


def write_probe_calibration(path: str | os.PathLike, cal: ProbeCalibration) -> None:
    """Write ``probe.json`` (atomically)."""
    write_text_atomic(path, json.dumps(probe_calibration_to_dict(cal), indent=2) + "\n")


def read_probe_calibration(
    path: str | os.PathLike, *, flag: FlagModel | None = None
) -> ProbeCalibration:
    """Read ``probe.json``; InputError when missing, malformed or of another flag."""
    text = read_text(path, what="a probe calibration")
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(str(path), f"not JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(d, dict):
        raise InputError(str(path), "not a probescan probe calibration (not a JSON object)")
    with parsing(path, "probe calibration"):
        return probe_calibration_from_dict(d, source=str(path), flag=flag)
