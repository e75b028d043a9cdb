"""One probed point: the tip in the world frame from one stereo acquisition, with its covariance.

The chain is pixels -> ``T_world_flag`` -> ``p_tip_world``. Every face seen in both cameras
(and usable with the calibration) is used: with a measured flag all of them enter one pose
fit (:func:`probescan.probe.pose.fit_pose`, reprojection error in both cameras); with a
nominal flag, whose faces disagree by the assembly's errors, each face gives its own pose
and tip, and the tips are fused by their covariances. A pose's covariance, from the corner
noise, is carried to the tip through the lever arm:
``p_tip_world = R (Exp(omega) p_tip_flag + tau) + t`` moves by
``R (-[p_tip_flag]_x omega + tau)``. The tip calibration's own covariance adds
``R cov_flag R^T`` (a bias shared by every point measured with that calibration, kept apart
in ``cov_calibration``). The rig calibration's uncertainty (:class:`~probescan.probe.pose.
RigUncertainty`) and, for a measured flag, the flag model's (:class:`~probescan.probe.pose.
ModelUncertainty`) are propagated through the pose fit to the tip (``cov_rig``,
``cov_model``): biases too, shared by every point measured with that rig and that flag.

Each shared part is also kept as the tip's linear sensitivity to its source
(:attr:`TipMeasurement.shared_errors`, :class:`SharedError`): per face whose tip
calibration entered, the world tip's error per unit error of that face's calibrated tip
(flag frame, ``R`` weighted by the fusion's gains); the rig's per unit error of its
parameters; the flag model's per one-sigma error of each face's place. One draw of a
source's error, applied through every press's sensitivity, moves all the presses
measured with it together (:mod:`probescan.inspection.plan`'s Monte-Carlo).

An acquisition whose predicted tip uncertainty (all parts but the rig's, which is one
error shared by every point measured with that rig: no retake lowers it), fit residual or
corner count fails the limits is returned with ``accepted=False`` and the reason, naming the
faces used and the angle at which each camera saw them: the operator's live feedback.
One that cannot give a tip at all (no face in both cameras, only uncalibrated faces)
raises :class:`~probescan.errors.EstimationError` with the reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from probescan.camera.model import StereoRig
from probescan.errors import EstimationError, InputError
from probescan.flag.model import FlagModel
from probescan.flag.records import FaceDetection
from probescan.flag.tracking import name_hidden_faces, track_details_named
from probescan.probe.pose import (
    FaceObservation,
    ModelUncertainty,
    PoseEstimate,
    RigUncertainty,
    estimate_flag_pose,
    match_detections,
)
from probescan.probe.tip_calibration import ProbeCalibration, TipSpec

MODES = ("joint", "per_face")


@dataclass(frozen=True)
class MeasureLimits:
    """When an acquisition is rejected.

    Parameters
    ----------
    max_tip_std_mm : float
        Largest predicted 3-D standard deviation of the press,
        :attr:`TipMeasurement.std_press_mm` (corner noise, tip calibration, flag model:
        all but the rig's part, one error shared by every point measured with that rig,
        which no retake changes): 0.02 mm, the operator's limit. One face at 0.1 px of
        corner noise gives about 0.1 mm 160 mm from the flag, two faces about half; at
        the virtual rig's 0.025 px, one steep face about 0.03 mm.
    max_fit_rms_mm : float
        Largest RMS distance of the triangulated corners to the posed flag model (about
        0.06 mm at 0.1 px of corner noise on the paper's rig, mostly in depth: a larger
        figure means a bad corner or a wrong model).
    max_reprojection_rms_px : float
        Largest RMS reprojection residual per image coordinate.
    min_corners : int
        Fewest corners in the pose fit.
    """

    max_tip_std_mm: float = 0.02
    max_fit_rms_mm: float = 0.2
    max_reprojection_rms_px: float = 0.5
    min_corners: int = 12


@dataclass(frozen=True, eq=False)
class SharedError:
    """A tip's first-order sensitivity to one error source shared between presses.

    Parameters
    ----------
    sensitivity : ndarray of shape (3, P), float64
        The world tip's error (mm) per unit error of the source's P parameters.
    cov : ndarray of shape (P, P), float64
        The source's covariance: the tip's part from it is ``S cov S^T``.
    """

    sensitivity: np.ndarray
    cov: np.ndarray

    @property
    def tip_cov(self) -> np.ndarray:
        """The tip's covariance (3, 3) from this source, mm^2."""
        return self.sensitivity @ self.cov @ self.sensitivity.T


SHARED_TIP = "tip:face{}"
"""Name of the shared error of a face's tip calibration (:attr:`TipMeasurement.shared_errors`)."""
SHARED_RIG = "rig"
SHARED_MODEL = "model:face{}"


@dataclass(frozen=True, eq=False)
class TipMeasurement:
    """The tip (a ball tip's centre) in the world frame from one acquisition.

    Parameters
    ----------
    p_world : ndarray of shape (3,), float64, mm
    cov : ndarray of shape (3, 3), mm^2
        ``cov_tracking + cov_calibration + cov_rig + cov_model``.
    cov_tracking : ndarray of shape (3, 3), mm^2
        From the corner noise of this acquisition.
    cov_calibration : ndarray of shape (3, 3), mm^2
        From the tip calibration (the same for every point measured with it).
    cov_rig : ndarray of shape (3, 3), mm^2
        From the rig calibration's uncertainty (zeros when none was given).
    cov_model : ndarray of shape (3, 3), mm^2
        From the measured flag model's uncertainty (joint mode; zeros otherwise).
    poses : tuple of PoseEstimate
        ``T_world_flag`` and its covariance: one joint pose, or one per face.
    mode : str
        ``"joint"`` or ``"per_face"`` (:func:`measure_tip`).
    face_ids : tuple of int
        Faces used.
    faces_ignored : tuple of int
        Faces seen in both cameras but not calibrated (nominal flag only).
    accepted : bool
    reason : str
        Why it was rejected, with the figures ("" when accepted).
    tip : TipSpec
    view_angles_deg : dict of int to (float, float)
        Per face used, the angle between its outward normal and the line of sight of the
        left and of the right camera (0: seen square on).
    shared_errors : dict of str to SharedError
        The shared parts as sensitivities: ``tip:face{k}`` (3 x 3, per mm of face k's
        calibrated tip in the flag frame; its ``cov_flag``), ``rig`` (3 x P, per unit of
        the rig's parameters, with a rig uncertainty; its covariance), ``model:face{k}``
        (3 x 6, per one-sigma error of face k's place in a measured flag's model; the
        identity). Their ``tip_cov`` sum to ``cov_calibration + cov_rig + cov_model``.
    """

    p_world: np.ndarray
    cov: np.ndarray
    cov_tracking: np.ndarray
    cov_calibration: np.ndarray
    poses: tuple[PoseEstimate, ...]
    mode: str
    face_ids: tuple[int, ...]
    faces_ignored: tuple[int, ...]
    accepted: bool
    reason: str
    tip: TipSpec
    cov_rig: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    cov_model: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    view_angles_deg: dict[int, tuple[float, float]] = field(default_factory=dict)
    shared_errors: dict[str, SharedError] = field(default_factory=dict)

    @property
    def std_mm(self) -> float:
        """3-D standard deviation, ``sqrt(trace(cov))``, mm."""
        return float(np.sqrt(np.trace(self.cov)))

    @property
    def std_press_mm(self) -> float:
        """3-D standard deviation without the rig's part, ``sqrt(trace(cov - cov_rig))``,
        mm: what :class:`MeasureLimits` holds the press to."""
        return float(np.sqrt(np.trace(self.cov_tracking + self.cov_calibration + self.cov_model)))

    @property
    def std_rig_mm(self) -> float:
        """3-D standard deviation from the rig calibration alone, mm (0 without one)."""
        return float(np.sqrt(np.trace(self.cov_rig)))

    @property
    def std_tracking_mm(self) -> float:
        """3-D standard deviation from this acquisition's corner noise alone, mm."""
        return float(np.sqrt(np.trace(self.cov_tracking)))


def check_calibration(calibration: ProbeCalibration, flag: FlagModel) -> None:
    """InputError unless the calibration was made with this flag model."""
    if calibration.flag_fingerprint != flag.fingerprint:
        raise InputError(
            "probe calibration",
            f"made with flag {calibration.flag_fingerprint}, but the flag model in use is "
            f"{flag.fingerprint}{' (measured)' if flag.measured else ''}: calibrate the tip "
            "again with this flag, or load its own flag model",
        )


def measure_tip(
    observations: Sequence[FaceObservation],
    rig: StereoRig,
    flag: FlagModel,
    calibration: ProbeCalibration,
    *,
    sigma_px: float | None = None,
    limits: MeasureLimits = MeasureLimits(),
    mode: str | None = None,
    rig_uncertainty: RigUncertainty | None = None,
    model_uncertainty: ModelUncertainty | None = None,
) -> TipMeasurement:
    """The tip from the faces seen in both cameras of one acquisition.

    Parameters
    ----------
    observations : sequence of FaceObservation
        Matched corners of each face seen in both cameras (:func:`match_detections`).
        The faces of several frames of a probe held still may be given together (the
        same face more than once): the covariance shrinks with the number of frames.
    rig : StereoRig
    flag : FlagModel
        The model the calibration was made with (checked by fingerprint).
    calibration : ProbeCalibration
    sigma_px : float, optional
        Corner noise, pixels per coordinate, for the covariance; estimated from the pose
        fit's residuals when omitted.
    limits : MeasureLimits
    mode : str, optional
        ``"joint"``: one pose fit of all the faces' corners, the tip from the flag frame
        (right for a measured flag, whose faces agree); ``"per_face"``: one pose per face
        with that face's own calibration, the tips fused by their covariances (right for a
        nominal flag, whose faces disagree by the assembly's errors). Default: joint for a
        measured flag, per face otherwise.
    rig_uncertainty : RigUncertainty, optional
        The rig calibration's uncertainty (``cov_rig``).
    model_uncertainty : ModelUncertainty, optional
        The measured flag model's uncertainty (``cov_model``, joint mode: in per-face
        mode each face's tip calibration was made against that face's own corners, so
        the face's place in the model does not enter).

    Returns
    -------
    TipMeasurement
        ``accepted`` False, with ``reason``, when the limits are not met.

    Raises
    ------
    InputError
        A calibration from another flag model.
    EstimationError
        No face seen in both cameras, or none of them calibrated.

    Examples
    --------
    The paper's rig sees a nominal flag whose tip, 160 mm below it, touches (10, 20, 700) mm;
    its corners carry 0.02 px of noise, and every face is calibrated exactly:

    >>> import numpy as np
    >>> from probescan.flag import nominal_flag
    >>> from probescan.probe import (
    ...     FaceTipCalibration, calibrate_probe, measure_tip, observe_flag, pose_with_tip_at)
    >>> from probescan.sim.rig import paper_rig
    >>> rig, flag = paper_rig().stereo, nominal_flag()
    >>> p_tip_flag, cov = np.array([0.0, 0.0, -160.0]), np.eye(3) * 1e-8
    >>> calibration = calibrate_probe([
    ...     FaceTipCalibration(face.face_id, "three_planes",
    ...                        face.T_flag_face.inverse().apply(p_tip_flag), cov,
    ...                        p_tip_flag, cov, 0.0, (), 60.0, 0)
    ...     for face in flag.faces], flag)
    >>> p_true = np.array([10.0, 20.0, 700.0])
    >>> T_world_flag = pose_with_tip_at(p_true, p_tip_flag, np.array([0.0, -1.0, -1.3]), 2.0)
    >>> corners = observe_flag(rig, flag, T_world_flag, sigma_px=0.02, rng=np.random.default_rng(0))
    >>> tip = measure_tip(corners, rig, flag, calibration, sigma_px=0.02)
    >>> error_mm = np.linalg.norm(tip.p_world - p_true)
    >>> tip.accepted, len(tip.face_ids) >= 2, bool(error_mm < 4 * tip.std_mm < 0.05)
    (True, True, True)
    """
    check_calibration(calibration, flag)
    if not observations:
        raise EstimationError("no face of the flag is seen in both cameras: no tip")
    if mode is None:
        mode = "joint" if calibration.flag_measured else "per_face"
    if mode not in MODES:
        raise InputError("mode", f"must be one of {MODES}, got {mode!r}")
    seen = tuple(o.face_id for o in observations)
    usable = calibration.usable_faces(seen)
    if not usable:
        raise EstimationError(
            f"faces {', '.join(map(str, seen))} seen in both cameras, but none was calibrated "
            f"(calibrated faces: {', '.join(map(str, calibration.face_ids))})"
        )
    used = [o for o in observations if o.face_id in usable]
    if mode == "joint":
        poses = (
            estimate_flag_pose(
                used, rig, flag, sigma_px=sigma_px, rig_uncertainty=rig_uncertainty,
                model_uncertainty=model_uncertainty,
            ),
        )  # fmt: skip
        p_tip_flag, _ = calibration.tip_flag(usable)
        p_world = poses[0].T.apply(p_tip_flag)
        cov_tracking = poses[0].point_cov(p_tip_flag)
        R = poses[0].T.R
        cal_gains = {k: R @ G for k, G in calibration.tip_gains(usable).items()}
        J = poses[0].point_jacobian(p_tip_flag)
        S_rig, S_model = J @ poses[0].rig_sensitivity, J @ poses[0].model_sensitivity
        J_rig = J @ poses[0].rig_jacobian
    else:
        poses = tuple(
            estimate_flag_pose([o], rig, flag, sigma_px=sigma_px, rig_uncertainty=rig_uncertainty)
            for o in used
        )
        p_world, cov_tracking, cal_gains, S_rig, J_rig = _fuse_faces(poses, calibration)
        S_model = np.zeros((3, 0))
    shared = {
        SHARED_TIP.format(k): SharedError(G, calibration.face(k).cov_flag)
        for k, G in cal_gains.items()
    }
    cov_cal = sum((e.tip_cov for e in shared.values()), np.zeros((3, 3)))
    cov_cal = 0.5 * (cov_cal + cov_cal.T)
    if rig_uncertainty is not None and not rig_uncertainty.is_zero:
        C = rig_uncertainty.cov
        shared[SHARED_RIG] = SharedError(J_rig, np.diag(rig_uncertainty.stds() ** 2)
                                         if C is None else C)  # fmt: skip
    if S_model.shape[1]:
        distinct = tuple(dict.fromkeys(poses[0].face_ids))
        for j, k in enumerate(distinct):
            shared[SHARED_MODEL.format(k)] = SharedError(S_model[:, 6 * j : 6 * j + 6], np.eye(6))
    cov_rig, cov_model = S_rig @ S_rig.T, S_model @ S_model.T
    angles = _view_angles(poses[0].T if mode == "joint" else None, poses, rig, flag)
    n_corners = sum(p.n_corners for p in poses)
    fit_rms = max(p.fit_rms_mm for p in poses)
    reproj = float(np.sqrt(sum(p.reprojection_rms_px**2 * p.n_corners for p in poses) / n_corners))
    problems = []
    std = float(np.sqrt(np.trace(cov_tracking + cov_cal + cov_model)))  # the rig's is shared
    if n_corners < limits.min_corners:
        problems.append(f"{n_corners} corners (need {limits.min_corners})")
    if std > limits.max_tip_std_mm:
        seen_as = ", ".join(f"{k} at {a[0]:.0f}/{a[1]:.0f} deg" for k, a in sorted(angles.items()))
        problems.append(
            f"tip std {std:.3f} mm > {limits.max_tip_std_mm:g} mm "
            f"(faces {seen_as} from the left/right camera)"
        )
    if fit_rms > limits.max_fit_rms_mm:
        problems.append(f"flag fit rms {fit_rms:.3f} mm > {limits.max_fit_rms_mm:g} mm")
    if reproj > limits.max_reprojection_rms_px:
        problems.append(f"reprojection rms {reproj:.2f} px > {limits.max_reprojection_rms_px:g} px")
    cov = cov_tracking + cov_cal + cov_rig + cov_model
    for a in (p_world, cov_tracking, cov_cal, cov_rig, cov_model, cov):
        a.setflags(write=False)
    for e in shared.values():
        e.sensitivity.setflags(write=False)
    return TipMeasurement(
        p_world=p_world,
        cov=cov,
        cov_tracking=cov_tracking,
        cov_calibration=cov_cal,
        poses=poses,
        mode=mode,
        face_ids=tuple(dict.fromkeys(usable)),
        faces_ignored=tuple(dict.fromkeys(k for k in seen if k not in usable)),
        accepted=not problems,
        reason="; ".join(problems),
        tip=calibration.tip,
        cov_rig=cov_rig,
        cov_model=cov_model,
        view_angles_deg=angles,
        shared_errors=shared,
    )


def _view_angles(
    T_joint, poses: Sequence[PoseEstimate], rig: StereoRig, flag: FlagModel
) -> dict[int, tuple[float, float]]:
    """Per face used: the angles (deg) between its outward normal and the lines of sight
    of the left and the right camera, at the face's centre."""
    T = rig.T_right_left
    centres = (np.zeros(3), -T.R.T @ T.t)
    out: dict[int, tuple[float, float]] = {}
    for pose in poses:
        T_world_flag = T_joint if T_joint is not None else pose.T
        for k in dict.fromkeys(pose.face_ids):
            face = flag.face(k)
            c = T_world_flag.apply(face.p_flag.mean(axis=0))
            n = T_world_flag.rotate(face.normal_flag)
            cos = [float(n @ (o - c) / np.linalg.norm(o - c)) for o in centres]
            out[k] = tuple(float(np.degrees(np.arccos(np.clip(x, -1.0, 1.0)))) for x in cos)
    return out


def _fuse_faces(
    poses: Sequence[PoseEstimate], calibration: ProbeCalibration
) -> tuple[np.ndarray, np.ndarray, dict[int, np.ndarray], np.ndarray, np.ndarray]:
    """Tip and tracking covariance fused over per-face poses, and the fused tip's
    sensitivities: (3, 3) per face's calibrated tip (flag frame), (3, P) per one-sigma
    error of the rig and (3, P) per unit error of its parameters.

    With a nominal flag each face's tip calibration is its own (independent) error: a
    pose's tip is weighted by the inverse of its tracking covariance plus its face's
    calibration covariance (weights from the tracking alone let two faces seen steeply
    from different sides amplify their calibrations' errors). With a measured flag the
    calibration is one tip shared by every face (the weighted mean of every calibrated
    face's) and the weights are the tracking's. Every part is then propagated with the
    weights used: the corner noise independent per pose, the calibration one error per
    face (shared by that face's frames), the rig one error for all.
    """
    tips, weights, parts = [], [], []
    for pose in poses:
        (k,) = pose.face_ids
        if calibration.flag_measured:
            p_flag, cov_flag = calibration.tip_flag()
            gains = calibration.tip_gains()
        else:
            face = calibration.face(k)
            p_flag, cov_flag = face.p_tip_flag, face.cov_flag
            gains = {k: np.eye(3)}
        track = pose.point_cov(p_flag)
        cal = pose.T.R @ cov_flag @ pose.T.R.T
        W = np.linalg.inv(track if calibration.flag_measured else track + cal)
        J = pose.point_jacobian(p_flag)
        tips.append(pose.T.apply(p_flag))
        weights.append(W)
        parts.append((gains, pose.T.R, track, J @ pose.rig_sensitivity, J @ pose.rig_jacobian))
    S = np.linalg.inv(sum(weights))
    p = S @ sum(W @ t for W, t in zip(weights, tips, strict=True))
    fused = [S @ W for W in weights]
    cov_tracking = sum(A @ part[2] @ A.T for A, part in zip(fused, parts, strict=True))
    cal_gains: dict[int, np.ndarray] = {}
    for A, (gains, R, *_) in zip(fused, parts, strict=True):
        for k, G in gains.items():
            cal_gains[k] = cal_gains.get(k, 0) + A @ R @ G
    rig = sum(A @ part[3] for A, part in zip(fused, parts, strict=True))
    rig_j = sum(A @ part[4] for A, part in zip(fused, parts, strict=True))
    return p, cov_tracking, cal_gains, rig, rig_j


def measure_tip_from_detections(
    detections_left: Sequence[FaceDetection],
    detections_right: Sequence[FaceDetection],
    rig: StereoRig,
    flag: FlagModel,
    calibration: ProbeCalibration,
    *,
    sigma_px: float | None = None,
    limits: MeasureLimits = MeasureLimits(),
    mode: str | None = None,
    rig_uncertainty: RigUncertainty | None = None,
    model_uncertainty: ModelUncertainty | None = None,
) -> TipMeasurement:
    """:func:`measure_tip` from the detector's faces in each image; grids whose bar was
    not read are named first from the pose of the other faces
    (:func:`~probescan.flag.tracking.name_hidden_faces`).

    Raises
    ------
    EstimationError
        No face accepted in both images; the message says which faces each camera saw.
    """
    if any(d.candidates for d in (*detections_left, *detections_right)):
        # grids whose bar was not read, named from the pose of the other faces
        try:
            T = track_details_named(detections_left, detections_right, rig, flag).pose
            detections_left, detections_right = name_hidden_faces(
                detections_left, detections_right, rig, flag, T.T_world_flag
            )
        except EstimationError:
            pass  # no named face in both images: nothing to name them from
    observations = match_detections(detections_left, detections_right)
    if not observations:

        def names(dets: Sequence[FaceDetection]) -> str:
            ids = sorted(d.face_id for d in dets if d.accepted)
            return ", ".join(map(str, ids)) if ids else "none"

        raise EstimationError(
            "no face of the flag is seen in both cameras (left: faces "
            f"{names(detections_left)}; right: faces {names(detections_right)}): turn the "
            "probe so that a face faces both cameras"
        )
    return measure_tip(
        observations, rig, flag, calibration, sigma_px=sigma_px, limits=limits, mode=mode,
        rig_uncertainty=rig_uncertainty, model_uncertainty=model_uncertainty,
    )  # fmt: skip


def ball_contact_point(
    p_centre_world: np.ndarray, normal_world: np.ndarray, radius_mm: float
) -> np.ndarray:
    """Where a ball tip touches the surface: its centre moved by the radius against the normal.

    Parameters
    ----------
    p_centre_world : ndarray of shape (3,) or (N, 3), mm
        Ball centre(s).
    normal_world : ndarray of shape (3,) or (N, 3)
        The surface's outward normal at the contact (pointing out of the material,
        towards the ball); normalised here.
    radius_mm : float

    Returns
    -------
    ndarray of the same shape as ``p_centre_world``, mm
    """
    n = np.asarray(normal_world, dtype=np.float64)
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    if np.any(~(length > 0)):
        raise InputError("normal_world", "a surface normal of zero length")
    return np.asarray(p_centre_world, dtype=np.float64) - radius_mm * n / length
