"""Pivot calibration: a tracked tool turned about a fixed point (its tip in a conical seat).

Every pose ``T_fixed_local`` (the tracked body's frame ``local`` in a fixed frame, e.g.
``T_world_flag``) maps the one tip point ``p_tip_local`` onto the one pivot point
``p_pivot_fixed``: ``R_i p_tip_local + t_i = p_pivot_fixed``. Stacked over the poses this
is a linear least-squares problem in the six unknowns. A rotation about a single axis
leaves the tip undetermined along that axis, so the poses must tilt the tool in two
directions, not only spin it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from probescan.errors import EstimationError, FrameMismatchError, IllConditionedError
from probescan.geometry.transform import RigidTransform

MIN_POSES = 10
MIN_ROTATION_DEG = 15.0
# The direction the poses turn least about must still tilt by this much (rms).
MIN_WEAK_TILT_DEG = 2.0


@dataclass(frozen=True, eq=False)
class PivotCalibration:
    """The tip in the tool's frame and the pivot in the fixed frame, with their quality.

    Parameters
    ----------
    p_tip_local : ndarray of shape (3,), float64, mm
        The tip in the tracked body's frame (``frame_local``).
    p_pivot_fixed : ndarray of shape (3,), float64, mm
        The pivot point in the fixed frame (``frame_fixed``).
    cov : ndarray of shape (6, 6), float64, mm^2
        First-order covariance of ``(p_tip_local, p_pivot_fixed)`` from the residual variance.
    residuals_mm : ndarray of shape (N, 3), float64, mm
        ``R_i p_tip_local + t_i - p_pivot_fixed`` for each pose.
    rms_mm : float, mm
        Root mean square of the residual vectors' lengths.
    rotation_span_deg : float
        Largest rotation between two poses.
    weak_tilt_deg : float
        Rms tilt of the tool's least-turned direction over the poses (0 for a pure spin
        about one axis): the tip's component along that direction is the worst determined.
    frame_local, frame_fixed : str
    """

    p_tip_local: np.ndarray
    p_pivot_fixed: np.ndarray
    cov: np.ndarray
    residuals_mm: np.ndarray
    rms_mm: float
    rotation_span_deg: float
    weak_tilt_deg: float
    frame_local: str
    frame_fixed: str

    @property
    def cov_tip(self) -> np.ndarray:
        """Covariance (3, 3) of ``p_tip_local``, mm^2."""
        return self.cov[:3, :3]

    @property
    def n_poses(self) -> int:
        return int(self.residuals_mm.shape[0])


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def pivot_calibration(
    T_fixed_local: Sequence[RigidTransform],
    *,
    min_poses: int = MIN_POSES,
    min_rotation_deg: float = MIN_ROTATION_DEG,
    min_weak_tilt_deg: float = MIN_WEAK_TILT_DEG,
) -> PivotCalibration:
    """The tip and pivot that best explain poses of a tool turned about its tip.

    Parameters
    ----------
    T_fixed_local : sequence of RigidTransform
        The tool's poses, all with the same ``dst`` and ``src`` frames.
    min_poses : int
        Refuse fewer poses.
    min_rotation_deg : float
        Refuse poses whose largest mutual rotation is smaller.
    min_weak_tilt_deg : float
        Refuse poses that tilt the tool's least-turned direction by less than this (rms):
        a spin about one axis leaves the tip undetermined along it.

    Returns
    -------
    PivotCalibration

    Raises
    ------
    EstimationError
        Too few poses.
    IllConditionedError
        Too little rotation, or rotation about a single axis only (the message gives the
        figures).
    FrameMismatchError
        Poses between different frames.
    """
    poses = list(T_fixed_local)
    if len(poses) < min_poses:
        raise EstimationError(
            f"a pivot calibration needs at least {min_poses} poses, got {len(poses)}"
        )
    dst, src = poses[0].dst, poses[0].src
    for T in poses:
        if (T.dst, T.src) != (dst, src):
            raise FrameMismatchError(f"pivot poses mix {poses[0].name} and {T.name}")
    R = np.stack([T.R for T in poses])
    t = np.stack([T.t for T in poses])
    n = len(poses)

    rel = np.einsum("aji,bjk->abik", R, R)  # R_a^T R_b
    cos = np.clip((np.trace(rel, axis1=2, axis2=3) - 1.0) / 2.0, -1.0, 1.0)
    span_deg = float(np.degrees(np.arccos(cos.min())))
    dR = R - R.mean(axis=0)
    scatter = np.einsum("nji,njk->ik", dR, dR) / n  # mean of dR^T dR
    weak_deg = float(np.degrees(np.sqrt(max(np.linalg.eigvalsh(scatter)[0], 0.0))))
    if span_deg < min_rotation_deg:
        raise IllConditionedError(
            f"the {n} poses turn the tool by at most {span_deg:.1f} deg "
            f"(need at least {min_rotation_deg:g} deg): tilt it further about its tip"
        )
    if weak_deg < min_weak_tilt_deg:
        raise IllConditionedError(
            f"the {n} poses turn the tool about one axis only (its least-turned direction "
            f"tilts {weak_deg:.2f} deg rms, need {min_weak_tilt_deg:g} deg): tilt it in two "
            "directions, not only spin it"
        )

    A = np.zeros((3 * n, 6))
    A[:, :3] = R.reshape(3 * n, 3)
    A[:, 3:] = -np.tile(np.eye(3), (n, 1))
    b = -t.reshape(3 * n)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = (A @ x - b).reshape(n, 3)
    sigma2 = float(np.sum(r**2)) / max(3 * n - 6, 1)
    cov = sigma2 * np.linalg.inv(A.T @ A)
    return PivotCalibration(
        p_tip_local=_frozen(x[:3].copy()),
        p_pivot_fixed=_frozen(x[3:].copy()),
        cov=_frozen(cov),
        residuals_mm=_frozen(r),
        rms_mm=float(np.sqrt(np.mean(np.sum(r**2, axis=1)))),
        rotation_span_deg=span_deg,
        weak_tilt_deg=weak_deg,
        frame_local=src,
        frame_fixed=dst,
    )
