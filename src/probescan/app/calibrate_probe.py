"""The probe's tip calibration over the devices.

``pivot`` (:func:`calibrate_pivot`): the tip seated in a divot, the probe turned about it
while the button is pressed; at each press the faces seen in both cameras are detected and
each one's pose fitted from its own corners; per face, the poses' common fixed point is the
tip (:func:`probescan.probe.tip_calibration.calibrate_face_pivot`). A press with no face in
both cameras is reported and left out; a face seen in fewer than the pivot fit's minimum
of presses is reported as not calibrated.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from probescan.app.capture import pairs_at_presses
from probescan.app.flag import load_flag_model
from probescan.app.probe_files import write_probe_calibration
from probescan.app.rig import load_rig
from probescan.devices import open as devices
from probescan.devices.spec import parse_cameras, parse_trigger
from probescan.errors import EstimationError, InputError, ProbescanError
from probescan.flag.detect import detect_faces
from probescan.flag.model import FlagModel, nominal_flag
from probescan.geometry.pivot import MIN_POSES
from probescan.probe.pose import estimate_static_pose, match_detections
from probescan.probe.tip_calibration import (
    ProbeCalibration,
    calibrate_face_pivot,
    calibrate_probe,
)


@dataclass(frozen=True)
class PressReport:
    """One press: the faces seen in both cameras, or why none was used."""

    index: int
    faces: tuple[int, ...]
    reason: str = ""


@dataclass(frozen=True, eq=False)
class TipCalibrationResult:
    """A tip calibration and its figures.

    Attributes
    ----------
    calibration : ProbeCalibration
    faces : list of dict
        Per face: ``face``, and ``n_poses``, ``pivot_rms_mm``, ``tip_std_mm`` (sqrt of the
        trace of the tip's covariance), ``rotation_span_deg``, ``p_tip_flag_mm``; or
        ``error``.
    presses : list of PressReport
    """

    calibration: ProbeCalibration
    faces: list[dict[str, Any]]
    presses: list[PressReport] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": "pivot",
            "faces_calibrated": list(self.calibration.face_ids),
            "faces": self.faces,
            "presses": [{"press": p.index + 1, "faces": list(p.faces), "reason": p.reason}
                        for p in self.presses],  # fmt: skip
        }


def _check_size(image: np.ndarray, cam, side: str, rig_path) -> None:
    h, w = image.shape[:2]
    if (w, h) != tuple(cam.image_size):
        cw, ch = cam.image_size
        raise InputError(str(rig_path), f"the {side} camera gives {w}x{h} frames, the rig's "
                         f"{side} camera is {cw}x{ch}: not this rig's cameras")  # fmt: skip


def calibrate_pivot(
    rig_path: str | os.PathLike,
    cameras: str,
    trigger: str,
    presses: int,
    out: str | os.PathLike,
    *,
    flag_path: str | os.PathLike | None = None,
    min_poses: int = MIN_POSES,
    idle_timeout_s: float | None = None,
    on_press: Callable[[PressReport], None] | None = None,
) -> TipCalibrationResult:
    """Pivot calibration from ``presses`` presses; writes ``out`` (probe.json).

    Parameters
    ----------
    rig_path : path
        The calibrated rig.
    cameras, trigger : str
        ``--cameras`` and ``--trigger`` specs (the virtual operator pivots the probe).
    presses : int
    out : path
    flag_path : path, optional
        The flag model (default the nominal flag).
    min_poses : int
        Presses a face must be seen in to be calibrated.
    on_press : callable, optional
        Called with each :class:`PressReport`.

    Raises
    ------
    InputError
        A bad file or spec, frames of another size than the rig's cameras.
    HardwareError
        A device failed, or no press came.
    EstimationError
        No face could be calibrated (the message gives each face's reason).
    """
    rig = load_rig(rig_path)
    flag: FlagModel = nominal_flag() if flag_path is None else load_flag_model(flag_path)
    stereo = devices.open_cameras(parse_cameras(cameras), scene="pivot")
    trig = devices.open_trigger(parse_trigger(trigger), count=presses)
    poses: dict[int, list] = {}
    reports = []
    for k, pair in enumerate(pairs_at_presses(stereo, trig, presses,
                                              idle_timeout_s=idle_timeout_s)):  # fmt: skip
        _check_size(pair.left.image, rig.left, "left", rig_path)
        _check_size(pair.right.image, rig.right, "right", rig_path)
        obs = match_detections(detect_faces(pair.left.image, flag),
                               detect_faces(pair.right.image, flag))  # fmt: skip
        seen = []
        for o in obs:
            try:
                poses.setdefault(o.face_id, []).append(estimate_static_pose([[o]], rig, flag))
                seen.append(o.face_id)
            except ProbescanError:
                continue
        report = PressReport(k, tuple(seen), "" if seen else "no face of the flag in both "
                             "cameras: left out (take it again)")  # fmt: skip
        reports.append(report)
        if on_press is not None:
            on_press(report)
    faces, infos = [], []
    for face_id in sorted(poses):
        est = poses[face_id]
        info: dict[str, Any] = {"face": face_id, "n_poses": len(est)}
        infos.append(info)
        if len(est) < min_poses:
            info["error"] = f"seen in {len(est)} presses, {min_poses} needed"
            continue
        try:
            cal = calibrate_face_pivot(est, face_id=face_id, flag=flag, min_poses=min_poses)
        except ProbescanError as exc:
            info["error"] = str(exc)
            continue
        faces.append(cal)
        info.update(pivot_rms_mm=cal.rms_mm, tip_std_mm=float(np.sqrt(np.trace(cal.cov_flag))),
                    rotation_span_deg=cal.angle_deg,
                    p_tip_flag_mm=[float(v) for v in cal.p_tip_flag])  # fmt: skip
    if not faces:
        why = "; ".join(f"face {i['face']}: {i['error']}" for i in infos) or "no face seen"
        raise EstimationError(f"no face could be calibrated by pivoting: {why}")
    calibration = calibrate_probe(faces, flag)
    write_probe_calibration(Path(out), calibration)
    return TipCalibrationResult(calibration, infos, reports)
