"""Tip calibration: where the probe's tip is in each face's frame (and the flag's).

Two methods, each giving one :class:`FaceTipCalibration` per face:

- three planes (the paper's §3.2, :func:`calibrate_face_three_planes`): the probe held
  still, a reference plane touching the tip scanned in three orientations; the planes,
  fitted near the tip and robust to outliers, meet in the tip; the face's tracked pose
  carries it into the face frame;
- pivot (:func:`calibrate_face_pivot`): the tip in a conical seat while the probe is
  turned; :func:`probescan.geometry.pivot.pivot_calibration` of the face's poses.

:func:`calibrate_probe` gathers the faces into a :class:`ProbeCalibration`, bound to the
flag model (its fingerprint) the poses came from. With a nominal flag every face needs its
own calibration (the printed and assembled flag differs from the design). With a measured
flag (:mod:`probescan.probe.flag_bundle`) all faces share one flag frame, so the tip in
the flag frame from any calibrated face serves every face.

A ball tip of radius r: the three planes are moved by r towards the probe, so that they
meet in the ball's centre; pivoting in a cone also gives the centre. Measurements then
give the centre, and :func:`probescan.probe.measure.ball_contact_point` steps to the
surface along its normal.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from probescan.errors import EstimationError, InputError
from probescan.flag.model import FlagModel
from probescan.flag.records import FlagPose
from probescan.geometry.fitting import Plane, fit_plane_robust, intersect_planes
from probescan.geometry.pivot import MIN_POSES, MIN_ROTATION_DEG, pivot_calibration
from probescan.geometry.transform import RigidTransform
from probescan.probe.pose import PoseEstimate

TIP_KINDS = ("sharp", "ball")
METHODS = ("three_planes", "pivot")
RADIUS_MM = 20.0
MIN_PLANE_POINTS = 50
MIN_PLANE_ANGLE_DEG = 20.0


@dataclass(frozen=True)
class TipSpec:
    """The probe's tip.

    Parameters
    ----------
    kind : str
        ``"sharp"`` (a point) or ``"ball"`` (a sphere of ``radius_mm``).
    radius_mm : float
        Ball radius; 0 for a sharp tip.
    """

    kind: str = "sharp"
    radius_mm: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in TIP_KINDS:
            raise InputError("tip", f"kind must be one of {TIP_KINDS}, got {self.kind!r}")
        if self.kind == "sharp" and self.radius_mm != 0.0:
            raise InputError("tip", f"a sharp tip has no radius, got {self.radius_mm} mm")
        if self.kind == "ball" and not self.radius_mm > 0.0:
            raise InputError("tip", f"a ball tip needs a positive radius, got {self.radius_mm}")


@dataclass(frozen=True, eq=False)
class PlaneReport:
    """How one reference plane was fitted.

    Parameters
    ----------
    n_points : int
        Points in the scanned cloud.
    n_near : int
        Points within the selection radius of the tip (those fitted).
    n_inliers : int
        Inliers of the robust fit.
    rms_mm : float
        RMS distance of the inliers to the plane.
    normal_world : ndarray of shape (3,)
        Unit normal, pointing towards the probe.
    """

    n_points: int
    n_near: int
    n_inliers: int
    rms_mm: float
    normal_world: np.ndarray


@dataclass(frozen=True, eq=False)
class FaceTipCalibration:
    """The tip in one face's frame, with its quality.

    Parameters
    ----------
    face_id : int
    method : str
        ``"three_planes"`` or ``"pivot"``.
    p_tip_face : ndarray of shape (3,), mm
        The tip (a ball tip's centre) in frame ``face{face_id}``.
    cov_face : ndarray of shape (3, 3), mm^2
    p_tip_flag : ndarray of shape (3,), mm
        The same point in the flag frame, through the flag model's ``T_flag_face``.
    cov_flag : ndarray of shape (3, 3), mm^2
    rms_mm : float
        Three planes: the largest plane-fit RMS; pivot: the pivot RMS.
    planes : tuple of PlaneReport
        Three planes only (empty for pivot).
    angle_deg : float
        Three planes: the smallest angle between two plane normals; pivot: the largest
        rotation between two poses.
    n_used : int
        Points fitted (three planes) or poses (pivot).
    """

    face_id: int
    method: str
    p_tip_face: np.ndarray
    cov_face: np.ndarray
    p_tip_flag: np.ndarray
    cov_flag: np.ndarray
    rms_mm: float
    planes: tuple[PlaneReport, ...]
    angle_deg: float
    n_used: int

    @property
    def std_mm(self) -> float:
        """3-D standard deviation of the tip, ``sqrt(trace(cov))``, mm."""
        return float(np.sqrt(np.trace(self.cov_face)))


@dataclass(frozen=True, eq=False)
class ProbeCalibration:
    """The tip for the faces of one flag.

    Parameters
    ----------
    faces : tuple of FaceTipCalibration
        In face-id order, one per calibrated face.
    flag_fingerprint : str
        :attr:`FlagModel.fingerprint` of the model the poses were computed with.
    flag_measured : bool
        Whether that model is a measured one (one flag frame shared by all faces).
    tip : TipSpec
    """

    faces: tuple[FaceTipCalibration, ...]
    flag_fingerprint: str
    flag_measured: bool
    tip: TipSpec = TipSpec()

    @property
    def face_ids(self) -> tuple[int, ...]:
        return tuple(f.face_id for f in self.faces)

    @property
    def method(self) -> str:
        """The faces' method, or ``"mixed"``."""
        methods = {f.method for f in self.faces}
        return methods.pop() if len(methods) == 1 else "mixed"

    @property
    def rms_mm(self) -> float:
        """The worst face's fit RMS, mm."""
        return float(max(f.rms_mm for f in self.faces))

    def face(self, face_id: int) -> FaceTipCalibration:
        """The calibration of one face; EstimationError naming the calibrated faces."""
        for f in self.faces:
            if f.face_id == face_id:
                return f
        raise EstimationError(
            f"face {face_id} was never calibrated (calibrated faces: "
            f"{', '.join(map(str, self.face_ids))})"
        )

    def usable_faces(self, face_ids: Sequence[int]) -> tuple[int, ...]:
        """The faces among ``face_ids`` whose corners may carry the tip."""
        if self.flag_measured:
            return tuple(face_ids)
        return tuple(k for k in face_ids if k in self.face_ids)

    def tip_flag(self, face_ids: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The tip in the flag frame, ``(p (3,), cov (3, 3))``, for a pose from these faces.

        With a measured flag every calibrated face estimates the same point: their
        inverse-covariance weighted mean, whatever ``face_ids``. With a nominal flag, the
        weighted mean of the given faces' own calibrations (each must be calibrated).

        Raises
        ------
        EstimationError
            A face of a nominal flag that was never calibrated.
        """
        chosen = self._chosen(face_ids)
        info = sum(np.linalg.inv(f.cov_flag) for f in chosen)
        cov = np.linalg.inv(info)
        p = cov @ sum(np.linalg.solve(f.cov_flag, f.p_tip_flag) for f in chosen)
        return p, cov

    def tip_gains(self, face_ids: Sequence[int] | None = None) -> dict[int, np.ndarray]:
        """How :meth:`tip_flag`'s tip moves with each face's calibrated tip: per face
        whose calibration enters, ``d p / d p_tip_flag`` (3, 3), the inverse-covariance
        weight ``(sum_j cov_j^-1)^-1 cov_k^-1`` (the identity for one face). A face's
        calibration error is one error shared by every point measured with it.

        Raises
        ------
        EstimationError
            A face of a nominal flag that was never calibrated.
        """
        chosen = self._chosen(face_ids)
        info = [np.linalg.inv(f.cov_flag) for f in chosen]
        cov = np.linalg.inv(sum(info))
        return {f.face_id: cov @ W for f, W in zip(chosen, info, strict=True)}

    def _chosen(self, face_ids: Sequence[int] | None) -> tuple[FaceTipCalibration, ...]:
        if self.flag_measured or face_ids is None:
            return self.faces
        return tuple(self.face(k) for k in dict.fromkeys(face_ids))


def _face_pose(
    pose: RigidTransform | FlagPose | PoseEstimate, face_id: int, flag: FlagModel
) -> tuple[RigidTransform, np.ndarray | None]:
    """``T_world_flag`` and, where known, its covariance (6, 6) in the flag frame."""
    cov = None
    if isinstance(pose, PoseEstimate):
        T, cov = pose.T, pose.cov_rt
    elif isinstance(pose, FlagPose):
        T = pose.T_world_flag
    else:
        T = pose
    if T.src == f"face{face_id}":
        if cov is not None:
            # The face's motion in its frame is the flag's motion conjugated by T_flag_face.
            A = flag.face(face_id).T_flag_face
            Ad = np.zeros((6, 6))
            Ad[:3, :3] = A.R
            Ad[3:, 3:] = A.R
            skew_t = np.array([[0, -A.t[2], A.t[1]], [A.t[2], 0, -A.t[0]], [-A.t[1], A.t[0], 0]])
            Ad[3:, :3] = skew_t @ A.R
            cov = Ad @ cov @ Ad.T
        T = T @ flag.face(face_id).T_flag_face.inverse()
    if T.src != "flag" or T.dst != "world":
        raise InputError("pose", f"expected T_world_flag or T_world_face{face_id}, got {T.name}")
    return T, cov


def _to_face(
    p_world: np.ndarray,
    cov_world: np.ndarray,
    T_world_flag: RigidTransform,
    cov_rt: np.ndarray | None,
    face_id: int,
    flag: FlagModel,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    T_flag_world = T_world_flag.inverse()
    p_flag = T_flag_world.apply(p_world)
    R = T_flag_world.R
    cov_flag = R @ cov_world @ R.T
    if cov_rt is not None:
        # p_flag = Exp(-omega) (p0 - tau) to first order p0 + [p0]_x omega - tau
        skew = np.array(
            [[0, -p_flag[2], p_flag[1]], [p_flag[2], 0, -p_flag[0]], [-p_flag[1], p_flag[0], 0]]
        )
        J = np.hstack([skew, -np.eye(3)])
        cov_flag = cov_flag + J @ cov_rt @ J.T
    T_face_flag = flag.face(face_id).T_flag_face.inverse()
    p_face = T_face_flag.apply(p_flag)
    cov_face = T_face_flag.R @ cov_flag @ T_face_flag.R.T
    return p_face, cov_face, p_flag, cov_flag


def _oriented(plane: Plane, towards: np.ndarray, shift_mm: float) -> Plane:
    """The plane with its normal towards a point, moved by ``shift_mm`` along it."""
    sign = 1.0 if plane.signed_distance(towards) >= 0 else -1.0
    return dataclasses.replace(
        plane, normal=sign * plane.normal, offset_mm=sign * plane.offset_mm + shift_mm
    )


def _fit_planes(
    clouds: list[np.ndarray],
    centre: np.ndarray | None,
    radius_mm: float,
    min_points: int,
    face_id: int,
    rng: int,
) -> tuple[list[Plane], list[int]]:
    planes, n_near = [], []
    for i, p in enumerate(clouds):
        if centre is not None:
            p = p[np.linalg.norm(p - centre, axis=1) <= radius_mm]
            if p.shape[0] < min_points:
                raise EstimationError(
                    f"face {face_id}, plane {i + 1}: only {p.shape[0]} points within "
                    f"{radius_mm:g} mm of the tip (need at least {min_points}): scan the "
                    "plane around the tip"
                )
        planes.append(fit_plane_robust(p, rng=rng + i))
        n_near.append(p.shape[0])
    return planes, n_near


def calibrate_face_three_planes(
    clouds_world: Sequence[np.ndarray],
    pose: RigidTransform | FlagPose | PoseEstimate,
    *,
    face_id: int,
    flag: FlagModel,
    tip: TipSpec = TipSpec(),
    radius_mm: float = RADIUS_MM,
    min_points: int = MIN_PLANE_POINTS,
    min_angle_deg: float = MIN_PLANE_ANGLE_DEG,
    p_tip_guess_world: np.ndarray | None = None,
    rng: int = 0,
) -> FaceTipCalibration:
    """The tip in one face's frame from three (or more) scanned reference planes.

    Each cloud is fitted robustly (MSAC with refit, outliers such as the probe's own
    stylus left out); the planes meet in a first tip estimate (or ``p_tip_guess_world``);
    each cloud is then cut to the points within ``radius_mm`` of it and fitted again, and
    the new planes meet in the tip. A ball tip's planes are moved by its radius towards
    the probe (the side of the face's pose), so they meet in the ball's centre.

    Parameters
    ----------
    clouds_world : sequence of ndarray of shape (N_i, 3), float64, mm
        The reference plane's scans in its three (or more) orientations, world frame.
    pose : RigidTransform, FlagPose or PoseEstimate
        The flag's (``T_world_flag``) or the face's (``T_world_face{k}``) pose during the
        scans; a PoseEstimate adds its covariance to the tip's. With a measured flag the
        pose may come from every face seen (:func:`probescan.probe.pose.estimate_static_pose`).
    face_id : int
        The face calibrated (with a measured flag, any face seen: the tip in the flag frame
        then serves every face).
    flag : FlagModel
        The model the pose was computed with.
    tip : TipSpec
    radius_mm : float
        Points farther from the first tip estimate are left out of the final fits.
    min_points : int
        Least points per plane (whole cloud, then within the radius).
    min_angle_deg : float
        Least spread of the normals (:func:`intersect_planes`).
    p_tip_guess_world : ndarray of shape (3,), optional
        A first tip estimate instead of the whole-cloud intersection.
    rng : int
        Seed of the robust fits.

    Returns
    -------
    FaceTipCalibration

    Raises
    ------
    EstimationError
        Fewer than three clouds, a cloud with too few points (the message says which and
        how many).
    IllConditionedError
        Planes too close to parallel (the message gives the angle).
    """
    clouds = [np.asarray(c, dtype=np.float64) for c in clouds_world]
    if len(clouds) < 3:
        raise EstimationError(
            f"face {face_id}: a three-plane calibration needs at least 3 plane scans, "
            f"got {len(clouds)}"
        )
    for i, c in enumerate(clouds):
        if c.ndim != 2 or c.shape[1] != 3:
            raise InputError(f"plane {i + 1}", f"expected points of shape (N, 3), got {c.shape}")
        if c.shape[0] < min_points:
            raise EstimationError(
                f"face {face_id}, plane {i + 1}: the scan has {c.shape[0]} points "
                f"(need at least {min_points})"
            )
    T_world_flag, cov_rt = _face_pose(pose, face_id, flag)
    probe_side = (T_world_flag @ flag.face(face_id).T_flag_face).t
    shift = tip.radius_mm

    def meet(planes: list[Plane]):
        oriented = [_oriented(pl, probe_side, shift) for pl in planes]
        return oriented, intersect_planes(oriented, min_angle_deg=min_angle_deg)

    centre = None if p_tip_guess_world is None else np.asarray(p_tip_guess_world, float)
    if centre is None:
        planes, _ = _fit_planes(clouds, None, radius_mm, min_points, face_id, rng)
        centre = meet(planes)[1].p
    planes, n_near = _fit_planes(clouds, centre, radius_mm, min_points, face_id, rng)
    oriented, est = meet(planes)
    p_face, cov_face, p_flag, cov_flag = _to_face(
        est.p, est.cov, T_world_flag, cov_rt, face_id, flag
    )
    normals = np.stack([pl.normal for pl in oriented])
    cos = np.abs(normals @ normals.T)[np.triu_indices(len(planes), k=1)]
    angle_deg = float(np.degrees(np.arccos(np.clip(cos.max(), 0.0, 1.0))))
    reports = tuple(
        PlaneReport(c.shape[0], n, pl.n_inliers, pl.rms_mm, o.normal)
        for c, n, pl, o in zip(clouds, n_near, planes, oriented, strict=True)
    )
    return FaceTipCalibration(
        face_id=face_id,
        method="three_planes",
        p_tip_face=p_face,
        cov_face=cov_face,
        p_tip_flag=p_flag,
        cov_flag=cov_flag,
        rms_mm=float(max(pl.rms_mm for pl in planes)),
        planes=reports,
        angle_deg=angle_deg,
        n_used=int(sum(pl.n_inliers for pl in planes)),
    )


def calibrate_face_pivot(
    poses: Sequence[RigidTransform | FlagPose | PoseEstimate],
    *,
    face_id: int,
    flag: FlagModel,
    min_poses: int = MIN_POSES,
    min_rotation_deg: float = MIN_ROTATION_DEG,
) -> FaceTipCalibration:
    """The tip in one face's frame from poses of the probe turned about its seated tip.

    Parameters
    ----------
    poses : sequence of RigidTransform, FlagPose or PoseEstimate
        ``T_world_flag`` or ``T_world_face{k}`` of each pose (from face ``face_id``).
    face_id : int
    flag : FlagModel
    min_poses, min_rotation_deg : see :func:`probescan.geometry.pivot.pivot_calibration`.

    Returns
    -------
    FaceTipCalibration
        ``cov`` from the pivot fit's residual variance; ``angle_deg`` the rotation span.

    Raises
    ------
    EstimationError, IllConditionedError
        Too few poses, too little rotation.
    """
    T = [_face_pose(p, face_id, flag)[0] for p in poses]
    piv = pivot_calibration(T, min_poses=min_poses, min_rotation_deg=min_rotation_deg)
    T_face_flag = flag.face(face_id).T_flag_face.inverse()
    p_flag, cov_flag = piv.p_tip_local, piv.cov_tip
    return FaceTipCalibration(
        face_id=face_id,
        method="pivot",
        p_tip_face=T_face_flag.apply(p_flag),
        cov_face=T_face_flag.R @ cov_flag @ T_face_flag.R.T,
        p_tip_flag=np.array(p_flag),
        cov_flag=np.array(cov_flag),
        rms_mm=piv.rms_mm,
        planes=(),
        angle_deg=piv.rotation_span_deg,
        n_used=piv.n_poses,
    )


def calibrate_probe(
    faces: Sequence[FaceTipCalibration], flag: FlagModel, *, tip: TipSpec = TipSpec()
) -> ProbeCalibration:
    """The probe's calibration from its faces' (one calibration per face, any order).

    Raises
    ------
    EstimationError
        No face, or a face calibrated twice.
    """
    if not faces:
        raise EstimationError("no face was calibrated")
    ids = [f.face_id for f in faces]
    dup = sorted({k for k in ids if ids.count(k) > 1})
    if dup:
        raise EstimationError(f"faces calibrated more than once: {dup}")
    return ProbeCalibration(
        faces=tuple(sorted(faces, key=lambda f: f.face_id)),
        flag_fingerprint=flag.fingerprint,
        flag_measured=flag.measured,
        tip=tip,
    )
