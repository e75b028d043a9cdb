"""The probe's calibrations over the devices: its tip (by pivoting or by three planes) and
its flag's measured model.

``flag`` (:func:`calibrate_flag`): the probe held free-hand in front of the cameras, a
press per pose; the faces seen in both cameras at each press enter one bundle adjustment
of the flag's faces (:func:`probescan.probe.flag_bundle.measure_flag`), written as the
measured flag model (``flag.json``).

``planes`` (:func:`calibrate_planes`), the paper's §3.2, face by face: the probe is
clamped with the face turned to the cameras and a stereo pair of it gives the face's pose
(detected, matched, fitted); a reference plate is put against the tip in three
orientations and each is scanned, through a region of interest of each camera around where
the tracked flag and the probe's drawing put the tip; the planes, fitted robustly near the
tip, meet in it (:func:`probescan.probe.tip_calibration.calibrate_face_three_planes`).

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
from probescan.app.scan import capture_cloud, scanner_sequence
from probescan.camera.model import Camera, StereoRig
from probescan.devices import open as devices
from probescan.devices.spec import parse_cameras, parse_projector, parse_trigger
from probescan.errors import EstimationError, InputError, ProbescanError
from probescan.flag.detect import detect_faces
from probescan.flag.model import FlagModel, nominal_flag
from probescan.geometry.pivot import MIN_POSES
from probescan.geometry.transform import RigidTransform
from probescan.io.flag import load_flag_model, save_flag_model
from probescan.io.probe import write_probe_calibration
from probescan.io.rig import load_rig
from probescan.probe.flag_bundle import FlagBundle, measure_flag
from probescan.probe.pose import estimate_static_pose, match_detections
from probescan.probe.tip_calibration import (
    ProbeCalibration,
    calibrate_face_pivot,
    calibrate_face_three_planes,
    calibrate_probe,
)

NOMINAL_TIP_FLAG_MM = np.array([14.0 * np.sin(np.radians(35.0)), 0.0,
                                -138.0 - 14.0 * np.cos(np.radians(35.0))])  # fmt: skip
"""Where the probe's drawing puts the tip in the flag frame, mm (the stylus ends 138 mm
below the top face, bent 35 deg over its last 14 mm): the centre of the regions of
interest of the plate scans, never the calibration's answer."""
NOMINAL_TIP_FLAG_MM.setflags(write=False)

ROI_RADIUS_MM = 28.0
"""Half-size of the region of interest read out around the tip in a plate scan."""

PLATES = 3

Step = Callable[[str], None]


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

    method: str = "pivot"

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "faces_calibrated": list(self.calibration.face_ids),
            "faces": self.faces,
            "presses": [{"press": p.index + 1, "faces": list(p.faces), "reason": p.reason}
                        for p in self.presses],  # fmt: skip
        }


def _truth(cameras, compare_truth: bool):
    if not compare_truth:
        return None
    truth = devices.virtual_truth(cameras)
    if truth is None:
        raise InputError("--compare-truth", "the truth is known on the virtual devices only")
    return truth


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
    compare_truth: bool = False,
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
    compare_truth : bool
        Add each face's ``tip_error_mm`` against the virtual probe's true tip.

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
    cam_spec = parse_cameras(cameras)
    truth = _truth(cam_spec, compare_truth)
    stereo = devices.open_cameras(cam_spec, scene="pivot")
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
        if truth is not None:
            info["tip_error_mm"] = float(np.linalg.norm(cal.p_tip_flag - truth.p_tip_flag))
    if not faces:
        why = "; ".join(f"face {i['face']}: {i['error']}" for i in infos) or "no face seen"
        raise EstimationError(f"no face could be calibrated by pivoting: {why}")
    calibration = calibrate_probe(faces, flag)
    write_probe_calibration(Path(out), calibration)
    return TipCalibrationResult(calibration, infos, reports)


def _roi(camera: Camera, T_cam_world: RigidTransform, p_world: np.ndarray, radius: float):
    """Pixel window (x0, y0, x1, y1) of a ball of ``radius`` around a point."""
    d = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3, indexing="ij")).reshape(3, -1).T * radius
    q = camera.project(T_cam_world.apply(p_world + d))
    w, h = camera.image_size
    lo = np.clip(np.floor(q.min(axis=0)) - 4, 0, [w - 1, h - 1]).astype(int)
    hi = np.clip(np.ceil(q.max(axis=0)) + 5, 1, [w, h]).astype(int)
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def regions_of_interest(rig: StereoRig, p_world: np.ndarray, radius_mm: float = ROI_RADIUS_MM):
    """Both cameras' windows (x0, y0, x1, y1) around a point of the rig's world."""
    T = (RigidTransform.identity("cam_left", "world"),
         rig.T_right_left.relabel("cam_right", "world"))  # fmt: skip
    return tuple(_roi(c, t, p_world, radius_mm)
                 for c, t in zip((rig.left, rig.right), T, strict=True))  # fmt: skip


def calibrate_planes(
    rig_path: str | os.PathLike,
    cameras: str,
    projector: str,
    trigger: str,
    out: str | os.PathLike,
    *,
    faces: tuple[int, ...] | None = None,
    flag_path: str | os.PathLike | None = None,
    roi_radius_mm: float | None = ROI_RADIUS_MM,
    latency_s: float | None = None,
    exposure_s: float | None = None,
    on_step: Step | None = None,
    timeout_s: float | None = None,
    compare_truth: bool = False,
    binning: float = 1.0,
) -> TipCalibrationResult:
    """The three-plane tip calibration, face by face; writes ``out`` (probe.json).

    Parameters
    ----------
    rig_path : path
    cameras, projector, trigger : str
        ``--cameras``, ``--projector`` and ``--trigger`` specs. Before each step the
        operator is told what to do (``on_step``) and presses the trigger when done (the
        virtual world's operator does it at once).
    out : path
    faces : tuple of int, optional
        The faces to calibrate (default every face of the flag).
    flag_path : path, optional
    roi_radius_mm : float or None
        Half-size of the regions of interest of the plate scans (None: whole frames).
    latency_s, exposure_s : float, optional
        As :func:`probescan.app.scan.scan`.
    on_step : callable, optional
        ``on_step(text)``: the step the operator is asked to do, or what it gave.
    compare_truth : bool
        Add each face's ``tip_error_mm`` against the virtual probe's true tip (virtual
        devices only).
    binning : float
        The cameras read out binned by this factor in the plate scans (as
        :func:`probescan.app.scan.scan`); the flag's views are full-size.

    Raises
    ------
    InputError
        A bad file or spec, frames of another size than the rig's cameras.
    HardwareError
        A device failed.
    EstimationError
        No face could be calibrated (each face's reason in the message).
    """
    rig = load_rig(rig_path)
    flag: FlagModel = nominal_flag() if flag_path is None else load_flag_model(flag_path)
    faces = tuple(f.face_id for f in flag.faces) if faces is None else tuple(faces)
    unknown = sorted(set(faces) - {f.face_id for f in flag.faces})
    if unknown:
        raise InputError("--faces", f"the flag has no face {unknown}")
    cam_spec, proj_spec = parse_cameras(cameras), parse_projector(projector)
    truth = _truth(cam_spec, compare_truth)
    confirm = devices.open_confirm(parse_trigger(trigger), timeout_s=timeout_s)
    tell = on_step or (lambda text: None)
    sequence = scanner_sequence(*_projector_geometry(cam_spec, proj_spec))
    calibrated, infos = [], []
    for face_id in faces:
        info: dict[str, Any] = {"face": face_id}
        infos.append(info)
        tell(f"face {face_id}: clamp the probe with face {face_id} towards the cameras")
        confirm()
        stereo = devices.open_cameras(cam_spec, scene=f"tip:{face_id}")
        try:
            stereo.open()
            pair = stereo.grab_latest()
        finally:
            stereo.close()
        _check_size(pair.left.image, rig.left, "left", rig_path)
        _check_size(pair.right.image, rig.right, "right", rig_path)
        obs = [o for o in match_detections(detect_faces(pair.left.image, flag),
                                           detect_faces(pair.right.image, flag))
               if o.face_id == face_id]  # fmt: skip
        if not obs:
            info["error"] = f"face {face_id} not found in both cameras"
            tell(f"face {face_id}: FAILED: {info['error']}")
            continue
        est = estimate_static_pose([obs], rig, flag)
        guess = est.T.apply(NOMINAL_TIP_FLAG_MM)
        rig_plate = rig.binned(binning)
        windows = (None if roi_radius_mm is None
                   else regions_of_interest(rig_plate, guess, roi_radius_mm))  # fmt: skip
        rig_scan = rig_plate if windows is None else rig_plate.cropped(windows)
        clouds = []
        for i in range(1, PLATES + 1):
            tell(f"face {face_id}: put the plate against the tip, orientation {i} of {PLATES}")
            confirm()
            scanner = devices.open_scanner(cam_spec, proj_spec, scene=f"plate:{face_id}:{i}",
                                           windows=windows)  # fmt: skip
            rec = capture_cloud(rig_scan, scanner, sequence, latency_s=latency_s,
                                exposure_s=exposure_s, source=str(rig_path))  # fmt: skip
            clouds.append(rec.cloud.p)
        info["plane_points"] = [len(c) for c in clouds]
        if windows is not None:
            info["roi_px"] = [list(w) for w in windows]
        try:
            cal = calibrate_face_three_planes(clouds, est, face_id=face_id, flag=flag)
        except ProbescanError as exc:
            info["error"] = str(exc)
            tell(f"face {face_id}: FAILED: {exc}")
            continue
        calibrated.append(cal)
        info.update(rms_mm=cal.rms_mm, std_mm=cal.std_mm, angle_deg=cal.angle_deg,
                    plane_rms_mm=[pl.rms_mm for pl in cal.planes],
                    p_tip_flag_mm=[float(v) for v in cal.p_tip_flag])  # fmt: skip
        if truth is not None:
            info["tip_error_mm"] = float(np.linalg.norm(cal.p_tip_flag - truth.p_tip_flag))
        tell(f"face {face_id}: planes RMS {', '.join(f'{r:.4f}' for r in info['plane_rms_mm'])} "
             f"mm, tip std {cal.std_mm:.4f} mm")  # fmt: skip
    if not calibrated:
        why = "; ".join(f"face {i['face']}: {i['error']}" for i in infos)
        raise EstimationError(f"no face could be calibrated by three planes: {why}")
    calibration = calibrate_probe(calibrated, flag)
    write_probe_calibration(Path(out), calibration)
    return TipCalibrationResult(calibration, infos, [], "three_planes")


def _projector_geometry(cameras, projector) -> tuple[tuple[int, int], float | None]:
    """The projector's size and the camera pixels a projector pixel spans (when known)."""
    scanner = devices.open_scanner(cameras, projector)
    try:
        return scanner.projector.size, scanner.camera_px_per_projector_px
    finally:
        scanner.projector.close()


def calibrate_flag(
    rig_path: str | os.PathLike,
    cameras: str,
    trigger: str,
    presses: int,
    out: str | os.PathLike,
    *,
    flag_path: str | os.PathLike | None = None,
    idle_timeout_s: float | None = None,
    on_press: Callable[[PressReport], None] | None = None,
) -> tuple[FlagBundle, list[PressReport]]:
    """The flag's measured model from ``presses`` free-hand views; writes ``out``
    (flag.json, ``measured`` true).

    Raises
    ------
    InputError
        A bad file or spec, frames of another size than the rig's cameras.
    HardwareError
        A device failed, or no press came.
    EstimationError
        Too few views with two faces, or a face never seen beside another (the bundle's
        message).
    """
    rig = load_rig(rig_path)
    flag: FlagModel = nominal_flag() if flag_path is None else load_flag_model(flag_path)
    stereo = devices.open_cameras(parse_cameras(cameras), scene="probe")
    trig = devices.open_trigger(parse_trigger(trigger), count=presses)
    views, reports = [], []
    for k, pair in enumerate(pairs_at_presses(stereo, trig, presses,
                                              idle_timeout_s=idle_timeout_s)):  # fmt: skip
        _check_size(pair.left.image, rig.left, "left", rig_path)
        _check_size(pair.right.image, rig.right, "right", rig_path)
        obs = match_detections(detect_faces(pair.left.image, flag),
                               detect_faces(pair.right.image, flag))  # fmt: skip
        ids = tuple(o.face_id for o in obs)
        reason = "" if len(obs) >= 2 else ("one face only: says nothing of the layout" if obs
                                           else "no face of the flag in both cameras")  # fmt: skip
        if len(obs) >= 2:
            views.append(obs)
        report = PressReport(k, ids, reason)
        reports.append(report)
        if on_press is not None:
            on_press(report)
    bundle = measure_flag(views, rig, flag)
    save_flag_model(out, bundle.flag)
    return bundle, reports
