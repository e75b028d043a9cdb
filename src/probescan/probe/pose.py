"""The flag's pose from corners seen in both cameras, with its covariance.

The pose minimises the reprojection error of the model's corners in both images (the
maximum-likelihood estimate for independent Gaussian corner noise); it starts from the
triangulated corners registered onto the model (Kabsch). Its covariance is
``sigma_px^2 (J^T J)^-1`` with ``J`` the Jacobian of the pixel residuals at the solution,
taken with respect to a small motion of the flag in its own frame: the pose
``T (Exp(omega), tau)``, i.e. ``p_world = R (Exp(omega) p_flag + tau) + t``. In that
parametrisation a point ``p_flag`` on the flag moves by ``R (-[p_flag]_x omega + tau)``,
so the lever arm from the flag to a point (the tip) appears explicitly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.camera.model import StereoRig
from probescan.camera.rig_covariance import perturb_rig
from probescan.camera.stereo import triangulate_pixels
from probescan.errors import EstimationError, IllConditionedError
from probescan.flag.model import FlagModel
from probescan.flag.records import FaceDetection
from probescan.geometry.registration import register_rigid
from probescan.geometry.transform import RigidTransform

# Central-difference steps of the Jacobian: rad for the rotation, mm for the translation.
_H_ROT = 1e-6
_H_TRANS = 1e-4
MIN_CORNERS = 6
_MAX_ITERATIONS = 20
# Central-difference steps of the rig's parameters: px for the intrinsics, and the
# distortion coefficients'.
_H_PX = 1e-3
_H_DIST = 1e-6


@dataclass(frozen=True, eq=False)
class RigUncertainty:
    """The uncertainty of the rig calibration's parameters: independent standard
    deviations (1 sigma), or the calibration's full covariance.

    The rig's error is one draw shared by every acquisition measured with it (a bias, as
    the tip calibration's); its effect on a pose is propagated through the pose fit
    (:func:`fit_pose`). The parameters are those of
    :func:`probescan.camera.rig_covariance.rig_parameter_names`: each camera's fx, fy,
    cx, cy, the rotation and translation of ``T_right_left``, then (with a covariance)
    each camera's distortion coefficients.

    Parameters
    ----------
    focal_px : float
        Of fx and fy of each camera.
    principal_px : float
        Of cx and cy of each camera.
    rotation_rad : float
        Of each component of ``T_right_left``'s rotation (a small rotation vector).
    translation_mm : float
        Of each component of ``T_right_left``'s translation.
    cov : ndarray of shape (P, P), optional
        The calibration's covariance of all P parameters (14, or 14 plus both cameras'
        distortion terms; :class:`~probescan.camera.rig_covariance.RigCovariance`),
        correlations included; it replaces the four stds. :meth:`from_covariance`.
    """

    focal_px: float = 0.0
    principal_px: float = 0.0
    rotation_rad: float = 0.0
    translation_mm: float = 0.0
    cov: np.ndarray | None = None

    @classmethod
    def from_covariance(cls, cov: np.ndarray) -> RigUncertainty:
        """The uncertainty of a calibration's covariance (P, P), P = 14 or more."""
        cov = np.array(cov, dtype=np.float64)
        if cov.ndim != 2 or cov.shape[0] != cov.shape[1] or cov.shape[0] < 14:
            raise ValueError(f"a rig covariance is P x P with P >= 14, got {cov.shape}")
        cov = 0.5 * (cov + cov.T)
        cov.setflags(write=False)
        return cls(cov=cov)

    def stds(self) -> np.ndarray:
        """(P,): left fx fy cx cy, right fx fy cx cy, rotation (3), translation (3), then
        with a covariance the distortion terms."""
        if self.cov is not None:
            return np.sqrt(np.clip(np.diag(self.cov), 0.0, None))
        intr = [self.focal_px, self.focal_px, self.principal_px, self.principal_px]
        return np.array(
            intr + intr + [self.rotation_rad] * 3 + [self.translation_mm] * 3, dtype=np.float64
        )

    def factor(self) -> np.ndarray:
        """(P, P) ``L`` with ``L L^T`` the parameters' covariance: one column per
        independent one-sigma error (diagonal for independent stds)."""
        if self.cov is None:
            return np.diag(self.stds())
        w, U = np.linalg.eigh(self.cov)
        return U * np.sqrt(np.clip(w, 0.0, None))

    def perturbed(self, rig: StereoRig, theta: np.ndarray) -> StereoRig:
        """The rig with its parameters moved by ``theta`` (14 or P, in the order of
        :meth:`stds`; the rotation as ``Exp(theta[8:11]) R``)."""
        return perturb_rig(rig, theta)

    @property
    def is_zero(self) -> bool:
        return not np.any(self.stds() > 0)


@dataclass(frozen=True)
class ModelUncertainty:
    """Standard deviations (1 sigma, independent between faces) of where each face of a
    measured flag lies in the flag frame: a small rigid motion of the face about its own
    centre, the same for all of its corners (the flag bundle's per-face covariances,
    :func:`probescan.probe.flag_bundle.measure_flag`, give their size).

    Parameters
    ----------
    rotation_rad : float
        Of each component of a face's small rotation about its centre.
    translation_mm : float
        Of each component of its centre's position.
    """

    rotation_rad: float = 0.0
    translation_mm: float = 0.0

    @property
    def is_zero(self) -> bool:
        return not (self.rotation_rad > 0 or self.translation_mm > 0)


@dataclass(frozen=True, eq=False)
class FaceObservation:
    """The corners of one face matched between the left and right images.

    Parameters
    ----------
    face_id : int
    grid_ij : ndarray of shape (M, 2), int
    q_left_px, q_right_px : ndarray of shape (M, 2), float64, pixels
        The same corners as seen (distorted) by the two cameras.
    """

    face_id: int
    grid_ij: np.ndarray
    q_left_px: np.ndarray
    q_right_px: np.ndarray

    @property
    def n_corners(self) -> int:
        return int(self.grid_ij.shape[0])


def match_detections(
    detections_left: Sequence[FaceDetection],
    detections_right: Sequence[FaceDetection],
    *,
    min_corners: int = 4,
) -> tuple[FaceObservation, ...]:
    """The faces accepted in both images, their corners matched by grid index.

    Parameters
    ----------
    detections_left, detections_right : sequence of FaceDetection
    min_corners : int
        Faces with fewer common corners are left out.

    Returns
    -------
    tuple of FaceObservation
        In face-id order; empty when no face is accepted in both images.
    """
    right = {d.face_id: d for d in detections_right if d.accepted}
    out = []
    for dl in sorted((d for d in detections_left if d.accepted), key=lambda d: d.face_id):
        dr = right.get(dl.face_id)
        if dr is None:
            continue
        index_r = {(int(i), int(j)): n for n, (i, j) in enumerate(dr.grid_ij)}
        pairs = [
            (n, index_r[(int(i), int(j))])
            for n, (i, j) in enumerate(dl.grid_ij)
            if (int(i), int(j)) in index_r
        ]
        if len(pairs) < min_corners:
            continue
        il, ir = np.array(pairs).T
        out.append(
            FaceObservation(
                dl.face_id,
                np.asarray(dl.grid_ij)[il].astype(np.int64),
                np.asarray(dl.q_px, dtype=np.float64)[il],
                np.asarray(dr.q_px, dtype=np.float64)[ir],
            )
        )
    return tuple(out)


@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """A pose from corner pixels, with its first-order covariance.

    Parameters
    ----------
    T : RigidTransform
        ``T_world_flag`` (or ``T_world_face{k}`` when fitted to one face's own corners).
    cov_rt : ndarray of shape (6, 6), float64
        Covariance of the small motion ``(omega (rad), tau (mm))`` in the body's frame
        (module docstring), from ``sigma_px``.
    face_ids : tuple of int
        Faces whose corners were used.
    n_corners : int
    residuals_px : ndarray of shape (M, 4), float64, pixels
        Reprojection residuals (left x, y, right x, y) of each corner.
    reprojection_rms_px : float
        RMS of the residuals per image coordinate.
    fit_rms_mm : float
        RMS distance of the triangulated corners to the posed model corners.
    sigma_px : float
        The corner noise the covariance was scaled with.
    sigma_px_estimated : float
        The corner noise the residuals show, ``sqrt(|r|^2 / (4 M - 6))``.
    rig_sensitivity : ndarray of shape (6, P), float64
        The pose's small motion ``(omega, tau)`` per independent one-sigma error of the
        rig (the columns of :meth:`RigUncertainty.factor`, P = 14 for independent
        stds): its covariance from the rig is ``S S^T``. Zeros without a rig
        uncertainty.
    rig_jacobian : ndarray of shape (6, P), float64
        The same per unit error of each of the rig's parameters (px, rad, mm, the
        distortion coefficients'; the order of :meth:`RigUncertainty.stds`): with the
        parameters' covariance ``C``, the pose's from the rig is ``J C J^T``
        (``rig_sensitivity = rig_jacobian @ factor()``). Zero columns for parameters
        of zero std.
    model_sensitivity : ndarray of shape (6, 6 F), float64
        The same per one-sigma error of each face's place in the flag model
        (:class:`ModelUncertainty`; rotation then translation of each of the F
        distinct faces, in the order they first appear in ``face_ids``). Empty without
        a model uncertainty.
    """

    T: RigidTransform
    cov_rt: np.ndarray
    face_ids: tuple[int, ...]
    n_corners: int
    residuals_px: np.ndarray
    reprojection_rms_px: float
    fit_rms_mm: float
    sigma_px: float
    sigma_px_estimated: float
    rig_sensitivity: np.ndarray = field(default_factory=lambda: np.zeros((6, 14)))
    rig_jacobian: np.ndarray = field(default_factory=lambda: np.zeros((6, 14)))
    model_sensitivity: np.ndarray = field(default_factory=lambda: np.zeros((6, 0)))

    @property
    def cov_bias_rt(self) -> np.ndarray:
        """Covariance (6, 6) of the pose from the rig's and the flag model's errors."""
        S = np.hstack([self.rig_sensitivity, self.model_sensitivity])
        return S @ S.T

    def point_jacobian(self, p_local: np.ndarray) -> np.ndarray:
        """d p_world / d (omega, tau) for a point fixed in the body, shape (3, 6)."""
        p = np.asarray(p_local, dtype=np.float64).reshape(3)
        skew = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
        return np.hstack([-self.T.R @ skew, self.T.R])

    def point_cov(self, p_local: np.ndarray) -> np.ndarray:
        """Covariance (3, 3), mm^2, of ``T.apply(p_local)`` from the pose's uncertainty."""
        J = self.point_jacobian(p_local)
        return J @ self.cov_rt @ J.T


def _perturbed(R0: np.ndarray, t0: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R0, t0) (Exp(omega), tau)`` for ``x = (omega, tau)``, as (R, t)."""
    return R0 @ Rotation.from_rotvec(x[:3]).as_matrix(), R0 @ x[3:] + t0


def _project_both(rig: StereoRig, R: np.ndarray, t: np.ndarray, p_local: np.ndarray) -> np.ndarray:
    p_left = p_local @ R.T + t
    q_l = rig.left.project(p_left)
    q_r = rig.right.project(p_left @ rig.T_right_left.R.T + rig.T_right_left.t)
    return np.hstack([q_l, q_r])


def _jacobian(rig: StereoRig, R: np.ndarray, t: np.ndarray, p_local: np.ndarray) -> np.ndarray:
    """d (residuals flattened, 4 M) / d (omega, tau) by central differences, (4 M, 6).

    The twelve perturbed copies of the points are projected in one call per camera.
    """
    h = np.r_[np.full(3, _H_ROT), np.full(3, _H_TRANS)]
    steps = np.concatenate([np.diag(h), -np.diag(h)])  # (12, 6)
    Rs = R @ Rotation.from_rotvec(steps[:, :3]).as_matrix()  # (12, 3, 3)
    ts = steps[:, 3:] @ R.T + t  # (12, 3)
    p_left = np.einsum("kij,mj->kmi", Rs, p_local) + ts[:, None, :]  # (12, M, 3)
    q = _project_both(rig, np.eye(3), np.zeros(3), p_left.reshape(-1, 3))
    q = q.reshape(12, -1)
    return ((q[:6] - q[6:]) / (2 * h[:, None])).T


def fit_pose(
    rig: StereoRig,
    p_local: np.ndarray,
    q_left_px: np.ndarray,
    q_right_px: np.ndarray,
    *,
    dst: str = "world",
    src: str = "flag",
    sigma_px: float | None = None,
    face_ids: tuple[int, ...] = (),
    rig_uncertainty: RigUncertainty | None = None,
    model_uncertainty: ModelUncertainty | None = None,
    point_face: np.ndarray | None = None,
    face_centres: np.ndarray | None = None,
) -> PoseEstimate:
    """The pose of a rigid set of model points seen in both cameras.

    Parameters
    ----------
    rig : StereoRig
        World frame = left camera frame.
    p_local : ndarray of shape (M, 3), float64, mm
        Model points in the body's frame ``src``; at least :data:`MIN_CORNERS`, not
        collinear.
    q_left_px, q_right_px : ndarray of shape (M, 2), float64, pixels
        Where the two cameras see them (distorted pixels).
    dst, src : str
        Frame names of the result ``T_dst_src``.
    sigma_px : float, optional
        Corner noise (pixels, per coordinate) to scale the covariance with; the value the
        residuals show when omitted.
    face_ids : tuple of int
        Recorded in the result.
    rig_uncertainty : RigUncertainty, optional
        The rig calibration's uncertainty, propagated to the pose
        (``PoseEstimate.rig_sensitivity``).
    model_uncertainty : ModelUncertainty, optional
        The model's uncertainty, each face moving rigidly about its centre; needs
        ``point_face`` (M,), the index of each point's face in ``face_ids``, and
        ``face_centres`` (F, 3) mm in the body's frame.

    Returns
    -------
    PoseEstimate

    Raises
    ------
    EstimationError
        Too few points, or points that do not triangulate.
    IllConditionedError
        A pose that the points do not determine.
    """
    p_local = np.asarray(p_local, dtype=np.float64)
    m = p_local.shape[0]
    if m < MIN_CORNERS:
        raise EstimationError(f"a pose from corners needs at least {MIN_CORNERS} corners, got {m}")
    tri = triangulate_pixels(rig, q_left_px, q_right_px)
    if tri.n_valid < MIN_CORNERS:
        raise EstimationError(
            f"only {tri.n_valid} of {m} corners triangulate (in front of both cameras)"
        )
    v = tri.valid
    T0 = register_rigid(p_local[v], tri.p[v], src=src, dst=dst).T
    q_obs = np.hstack([q_left_px, q_right_px])

    R, t = T0.R, T0.t
    r = _project_both(rig, R, t, p_local) - q_obs
    cost = float(np.sum(r**2))
    # Gauss-Newton from the Kabsch pose (already close): a step is kept only if it lowers
    # the cost, else halved; a few iterations reach the minimum.
    for _ in range(_MAX_ITERATIONS):
        J = _jacobian(rig, R, t, p_local)
        step = np.linalg.lstsq(J, -r.reshape(-1), rcond=None)[0]
        for _ in range(10):
            R_new, t_new = _perturbed(R, t, step)
            r_new = _project_both(rig, R_new, t_new, p_local) - q_obs
            cost_new = float(np.sum(r_new**2))
            if cost_new <= cost:
                break
            step = 0.5 * step
        else:
            break
        gain = cost - cost_new
        R, t, r, cost = R_new, t_new, r_new, cost_new
        if gain <= 1e-12 * max(cost, 1e-30) or np.abs(step).max() < 1e-12:
            break
    if not np.isfinite(cost):
        raise EstimationError("the pose fit left corners behind a camera")
    T = RigidTransform(R, t, dst, src)
    r = _project_both(rig, R, t, p_local) - q_obs
    J = _jacobian(rig, R, t, p_local)
    JtJ = J.T @ J
    s = np.linalg.svd(JtJ, compute_uv=False)
    if s[-1] <= 1e-12 * s[0]:
        raise IllConditionedError(
            f"the {m} corners do not determine the pose (condition number {s[0] / s[-1]:.2g})"
        )
    dof = max(r.size - 6, 1)
    sigma_est = float(np.sqrt(np.sum(r**2) / dof))
    sigma = sigma_est if sigma_px is None else float(sigma_px)
    cov = sigma**2 * np.linalg.inv(JtJ)
    cov = 0.5 * (cov + cov.T)
    fit = np.linalg.norm(tri.p[v] - T.apply(p_local[v]), axis=1)
    # A parameter's error dtheta moves the residuals by B dtheta and the solution by
    # G dtheta = -(J^T J)^-1 J^T B dtheta (first order).
    gain = -np.linalg.solve(JtJ, J.T)  # (6, 4 M)
    rig_j = np.zeros((6, 14 if rig_uncertainty is None else rig_uncertainty.stds().size))
    rig_s = rig_j
    if rig_uncertainty is not None and not rig_uncertainty.is_zero:
        rig_j = gain @ _rig_residual_jacobian(rig, rig_uncertainty, R, t, p_local)
        rig_s = rig_j @ rig_uncertainty.factor()
    model_s = np.zeros((6, 0))
    if model_uncertainty is not None and not model_uncertainty.is_zero:
        if point_face is None or face_centres is None:
            raise ValueError("a model uncertainty needs point_face and face_centres")
        model_s = gain @ _model_residual_sensitivity(
            rig, model_uncertainty, R, t, p_local, np.asarray(point_face),
            np.asarray(face_centres, dtype=np.float64),
        )  # fmt: skip
    for a in (r, cov, rig_s, rig_j, model_s):
        a.setflags(write=False)
    return PoseEstimate(
        T=T,
        cov_rt=cov,
        face_ids=tuple(face_ids),
        n_corners=m,
        residuals_px=r,
        reprojection_rms_px=float(np.sqrt(np.mean(r**2))),
        fit_rms_mm=float(np.sqrt(np.mean(fit**2))),
        sigma_px=sigma,
        sigma_px_estimated=sigma_est,
        rig_sensitivity=rig_s,
        rig_jacobian=rig_j,
        model_sensitivity=model_s,
    )


def _rig_residual_jacobian(
    rig: StereoRig, unc: RigUncertainty, R: np.ndarray, t: np.ndarray, p_local: np.ndarray
) -> np.ndarray:
    """d (residuals, 4 M) per unit error of each of the rig's parameters, (4 M, P), by
    central differences (parameters of zero std give zero columns)."""
    std = unc.stds()
    n = std.size
    steps = np.r_[np.full(8, _H_PX), np.full(3, _H_ROT), np.full(3, _H_TRANS),
                  np.full(n - 14, _H_DIST)]  # fmt: skip
    d_res = np.zeros((4 * p_local.shape[0], n))
    for k in np.flatnonzero(std > 0):
        d = np.zeros(n)
        d[k] = steps[k]
        plus = _project_both(unc.perturbed(rig, d), R, t, p_local)
        minus = _project_both(unc.perturbed(rig, -d), R, t, p_local)
        d_res[:, k] = (plus - minus).reshape(-1) / (2 * steps[k])
    return d_res


def _model_residual_sensitivity(
    rig: StereoRig,
    unc: ModelUncertainty,
    R: np.ndarray,
    t: np.ndarray,
    p_local: np.ndarray,
    point_face: np.ndarray,
    face_centres: np.ndarray,
) -> np.ndarray:
    """d (residuals, 4 M) per one-sigma error of each face's rigid place in the model,
    (4 M, 6 F): a face's rotation omega about its centre c and translation tau move
    its points by ``omega x (p - c) + tau``."""
    m = p_local.shape[0]
    # d q / d p_local for every point: (4, 3) each, by central differences
    dq = np.zeros((m, 4, 3))
    for axis in range(3):
        d = np.zeros(3)
        d[axis] = _H_TRANS
        dq[:, :, axis] = (
            _project_both(rig, R, t, p_local + d) - _project_both(rig, R, t, p_local - d)
        ) / (2 * _H_TRANS)
    n_faces = face_centres.shape[0]
    out = np.zeros((m, 4, 6 * n_faces))
    arm = p_local - face_centres[point_face]
    skew = np.zeros((m, 3, 3))  # d (omega x arm) / d omega = -[arm]_x
    skew[:, 0, 1], skew[:, 0, 2] = arm[:, 2], -arm[:, 1]
    skew[:, 1, 0], skew[:, 1, 2] = -arm[:, 2], arm[:, 0]
    skew[:, 2, 0], skew[:, 2, 1] = arm[:, 1], -arm[:, 0]
    rows = np.arange(m)
    for j in range(3):
        out[rows, :, 6 * point_face + j] = (dq @ skew[:, :, j : j + 1])[:, :, 0] * unc.rotation_rad
        out[rows, :, 6 * point_face + 3 + j] = dq[:, :, j] * unc.translation_mm
    return out.reshape(4 * m, 6 * n_faces)


def stack_corners(
    observations: Sequence[FaceObservation], flag: FlagModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Model corners in the flag frame and their pixels, all faces stacked.

    Returns
    -------
    p_flag : ndarray of shape (M, 3), mm
    q_left_px, q_right_px : ndarray of shape (M, 2), pixels

    Raises
    ------
    EstimationError
        A grid index the face's model does not have.
    """
    p, ql, qr = [], [], []
    for obs in observations:
        face = flag.face(obs.face_id)
        idx = face.corner_index(obs.grid_ij)
        if np.any(idx < 0):
            raise EstimationError(
                f"face {obs.face_id}: {np.count_nonzero(idx < 0)} corners have grid indices "
                "the flag model does not have"
            )
        p.append(face.p_flag[idx])
        ql.append(obs.q_left_px)
        qr.append(obs.q_right_px)
    return np.concatenate(p), np.concatenate(ql), np.concatenate(qr)


def estimate_flag_pose(
    observations: Sequence[FaceObservation],
    rig: StereoRig,
    flag: FlagModel,
    *,
    sigma_px: float | None = None,
    rig_uncertainty: RigUncertainty | None = None,
    model_uncertainty: ModelUncertainty | None = None,
) -> PoseEstimate:
    """``T_world_flag`` from all the given faces' corners together.

    Parameters
    ----------
    observations : sequence of FaceObservation
        Faces seen in both cameras (:func:`match_detections`).
    rig : StereoRig
    flag : FlagModel
        Nominal or measured; its ``p_flag`` corners are the model.
    sigma_px : float, optional
        Corner noise for the covariance (estimated from the residuals when omitted).
    rig_uncertainty, model_uncertainty : optional
        Propagated to the pose (:func:`fit_pose`); the model's per face seen (a face
        seen in several frames is one face, one error).

    Raises
    ------
    EstimationError
        No face, or too few corners.
    """
    if not observations:
        raise EstimationError("no face of the flag is seen in both cameras")
    p_flag, ql, qr = stack_corners(observations, flag)
    ids = tuple(o.face_id for o in observations)
    distinct = tuple(dict.fromkeys(ids))
    point_face = np.concatenate(
        [np.full(o.n_corners, distinct.index(o.face_id)) for o in observations]
    )
    centres = np.array([flag.face(k).p_flag.mean(axis=0) for k in distinct])
    return fit_pose(
        rig,
        p_flag,
        ql,
        qr,
        dst="world",
        src="flag",
        sigma_px=sigma_px,
        face_ids=ids,
        rig_uncertainty=rig_uncertainty,
        model_uncertainty=model_uncertainty,
        point_face=point_face,
        face_centres=centres,
    )


def estimate_static_pose(
    frames: Sequence[Sequence[FaceObservation]],
    rig: StereoRig,
    flag: FlagModel,
    *,
    sigma_px: float | None = None,
) -> PoseEstimate:
    """``T_world_flag`` of a flag held still, from several acquisitions together.

    The corners of every frame enter one fit (the same model points observed again), so
    the covariance shrinks with the number of frames; use it where the probe is fixed
    (tip calibration by three planes).

    Raises
    ------
    EstimationError
        No frame with a face seen in both cameras.
    """
    observations = [o for frame in frames for o in frame]
    if not observations:
        raise EstimationError(
            f"no face of the flag is seen in both cameras in any of the {len(frames)} frames"
        )
    return estimate_flag_pose(observations, rig, flag, sigma_px=sigma_px)
