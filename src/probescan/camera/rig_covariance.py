"""The covariance of a stereo calibration's parameters, from its bundle adjustment.

The stereo calibration (:func:`probescan.camera.calibration.calibrate_stereo`) is the
least-squares fit of both cameras' intrinsics and distortion, the right camera's pose
``T_right_left`` and one board pose per pair to the corners of both images. Linearised at
the solution, with independent Gaussian corner noise of variance ``s^2`` estimated from
the residuals (``|r|^2 / (N - P)``: N residual coordinates, P parameters), the rig's
parameters have the covariance ``s^2 (J^T J)^-1`` restricted to them: the board poses are
eliminated by the Schur complement of their blocks (each pose moves only its own pair's
residuals). The Jacobian is taken by central differences of the projection
(:meth:`~probescan.camera.model.Camera.project`).

Parameter vector (:func:`rig_parameter_names`), the order of
:class:`probescan.probe.pose.RigUncertainty`: left ``fx fy cx cy``, right ``fx fy cx cy``,
the rotation of ``T_right_left`` as a small rotation vector applied on the left
(``Exp(d) R``, rad), its translation (mm), then each camera's distortion coefficients
(OpenCV's order), left then right.

Left out: the board's printed geometry (the fit takes it as exact, or as the shape that
:mod:`~probescan.camera.board_shape` estimated) and any correlation of the corner noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.camera.model import Camera, StereoRig
from probescan.errors import EstimationError
from probescan.geometry.transform import RigidTransform

_STEP_PX = 1e-2  # focal lengths and principal points
_STEP_ROT = 1e-6  # rad
_STEP_MM = 1e-4
_STEP_DIST = 1e-6
_DIST_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4")


def rig_parameter_names(rig: StereoRig) -> tuple[str, ...]:
    """Names of the rig's parameters in the order of the covariance (module docstring)."""
    intr = ("fx", "fy", "cx", "cy")
    names = [f"left.{n}" for n in intr] + [f"right.{n}" for n in intr]
    names += [f"T_right_left.r{a}" for a in "xyz"] + [f"T_right_left.t{a}" for a in "xyz"]
    names += [f"left.{n}" for n in _DIST_NAMES[: rig.left.dist.size]]
    names += [f"right.{n}" for n in _DIST_NAMES[: rig.right.dist.size]]
    return tuple(names)


def perturb_rig(rig: StereoRig, theta: np.ndarray) -> StereoRig:
    """The rig with its parameters moved by ``theta`` (the order of
    :func:`rig_parameter_names`; 14 entries leave the distortion as it is)."""
    theta = np.asarray(theta, dtype=np.float64)
    n_l, n_r = rig.left.dist.size, rig.right.dist.size
    if theta.size not in (14, 14 + n_l + n_r):
        raise ValueError(f"{theta.size} rig parameters; expected 14 or {14 + n_l + n_r}")
    dist = theta[14:] if theta.size > 14 else np.zeros(n_l + n_r)

    def cam(c: Camera, d: np.ndarray, dd: np.ndarray) -> Camera:
        K = c.K.copy()
        K[0, 0] += d[0]
        K[1, 1] += d[1]
        K[0, 2] += d[2]
        K[1, 2] += d[3]
        return Camera(K, c.dist + dd, c.image_size)

    T = rig.T_right_left
    R = Rotation.from_rotvec(theta[8:11]).as_matrix() @ T.R
    return StereoRig(
        cam(rig.left, theta[:4], dist[:n_l]),
        cam(rig.right, theta[4:8], dist[n_l:]),
        RigidTransform(R, T.t + theta[11:14], T.dst, T.src),
    )


@dataclass(frozen=True, eq=False)
class RigCovariance:
    """The covariance of a rig calibration's parameters.

    Attributes
    ----------
    names : tuple of str
        The parameters, in the order of :func:`rig_parameter_names`.
    cov : ndarray of shape (P, P), float64
        Units: px^2, rad^2, mm^2 and their products (distortion coefficients unitless).
    sigma_px : float
        The corner noise the residuals show (per image coordinate), which scales ``cov``.
    n_residuals : int
        Residual coordinates of the fit (4 per corner seen in a pair).
    n_parameters : int
        Parameters of the fit (the rig's and 6 per board pose).
    """

    names: tuple[str, ...]
    cov: np.ndarray
    sigma_px: float
    n_residuals: int
    n_parameters: int

    @property
    def std(self) -> np.ndarray:
        """(P,) standard deviation of each parameter."""
        return np.sqrt(np.diag(self.cov))


def _project(rig: StereoRig, R: np.ndarray, t: np.ndarray, obj: np.ndarray) -> np.ndarray:
    """Pixels (M, 4) of board points ``obj`` (M, 3) posed by ``(R, t)`` in the left camera:
    left x, y, right x, y."""
    p_left = obj @ R.T + t
    p_right = rig.T_right_left.apply(p_left)
    return np.hstack([rig.left.project(p_left), rig.right.project(p_right)])


def rig_covariance(
    rig: StereoRig,
    obj: Sequence[np.ndarray],
    q_left: Sequence[np.ndarray],
    q_right: Sequence[np.ndarray],
    rvecs: Sequence[np.ndarray],
    tvecs: Sequence[np.ndarray],
) -> RigCovariance:
    """The covariance of ``rig``'s parameters from the stereo fit it is the solution of.

    Parameters
    ----------
    rig : StereoRig
        The calibrated rig (the least-squares solution).
    obj : sequence of ndarray of shape (M_i, 3), mm
        Board points of pair i (the board's frame).
    q_left, q_right : sequence of ndarray of shape (M_i, 2), pixels
        Where each camera saw them.
    rvecs, tvecs : sequence of ndarray of shape (3,)
        Pose of the board in the left camera per pair (rotation vector, mm), as the fit
        left it.

    Returns
    -------
    RigCovariance

    Raises
    ------
    EstimationError
        The corners do not determine the parameters (a singular normal matrix) or leave
        no redundancy.
    """
    names = rig_parameter_names(rig)
    n_rig = len(names)
    steps = np.r_[
        np.full(8, _STEP_PX),
        np.full(3, _STEP_ROT),
        np.full(3, _STEP_MM),
        np.full(n_rig - 14, _STEP_DIST),
    ]
    views = []
    for o, ql, qr, rv, tv in zip(obj, q_left, q_right, rvecs, tvecs, strict=True):
        R = Rotation.from_rotvec(np.asarray(rv, dtype=np.float64).reshape(3)).as_matrix()
        t = np.asarray(tv, dtype=np.float64).reshape(3)
        o = np.asarray(o, dtype=np.float64).reshape(-1, 3)
        q = np.hstack([np.asarray(ql).reshape(-1, 2), np.asarray(qr).reshape(-1, 2)])
        views.append((o, q, R, t))
    plus_minus = [perturb_rig(rig, s * np.eye(n_rig)[k] * steps[k]) for k in range(n_rig)
                  for s in (1.0, -1.0)]  # fmt: skip
    A = np.zeros((n_rig, n_rig))
    schur = np.zeros((n_rig, n_rig))
    sq = 0.0
    n_res = 0
    for o, q, R, t in views:
        r = (_project(rig, R, t, o) - q).reshape(-1)
        sq += float(r @ r)
        n_res += r.size
        J_rig = np.empty((r.size, n_rig))
        for k in range(n_rig):
            plus = _project(plus_minus[2 * k], R, t, o)
            minus = _project(plus_minus[2 * k + 1], R, t, o)
            J_rig[:, k] = (plus - minus).reshape(-1) / (2 * steps[k])
        J_pose = np.empty((r.size, 6))
        for k in range(6):
            d = np.zeros(6)
            d[k] = _STEP_ROT if k < 3 else _STEP_MM
            cols = []
            for s in (1.0, -1.0):
                Rp = Rotation.from_rotvec(s * d[:3]).as_matrix() @ R
                cols.append(_project(rig, Rp, t + s * d[3:], o))
            J_pose[:, k] = (cols[0] - cols[1]).reshape(-1) / (2 * d[k])
        A += J_rig.T @ J_rig
        B = J_rig.T @ J_pose
        D = J_pose.T @ J_pose
        try:
            schur += B @ np.linalg.solve(D, B.T)
        except np.linalg.LinAlgError:
            raise EstimationError("a board pose of the stereo fit is undetermined") from None
    n_par = n_rig + 6 * len(views)
    if n_res <= n_par or not np.all(np.isfinite(A)):
        raise EstimationError(
            f"the stereo fit has {n_res} residuals for {n_par} parameters: no covariance"
        )
    info = A - schur
    scale = np.sqrt(np.diag(info))
    if not np.all(scale > 0):
        raise EstimationError("the corners do not determine every rig parameter")
    normed = info / np.outer(scale, scale)
    if np.linalg.cond(normed) > 1e12:
        raise EstimationError("the corners do not determine every rig parameter")
    sigma2 = sq / (n_res - n_par)
    cov = sigma2 * np.linalg.inv(normed) / np.outer(scale, scale)
    cov = 0.5 * (cov + cov.T)
    return RigCovariance(names, cov, float(np.sqrt(sigma2)), n_res, n_par)
