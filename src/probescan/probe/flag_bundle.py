"""One model for the whole flag: the real layout of its faces, from free-hand stereo views.

A printed and assembled flag differs from its design by tenths of a millimetre and of a
degree per face. From views in which two or more faces are seen together, a bundle
adjustment estimates every face's pose ``T_flag_face`` in one flag frame, together with the
flag's pose in each view, minimising the reprojection error of all corners in both
cameras. The gauge is fixed by the reference face (face 1 by default), held at its design
pose: the measured flag frame is the one that face defines. Each face's printed grid
(``FaceModel.p_face``) is taken as exact: the bundle measures where the faces are, not
how they were printed.

With the measured model one tip calibration serves every face
(:class:`~probescan.probe.tip_calibration.ProbeCalibration` with ``flag_measured``), and
the flag's pose uses all faces seen together without the errors of assembly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial.transform import Rotation

from probescan.camera.model import StereoRig
from probescan.errors import EstimationError
from probescan.flag.model import FaceModel, FlagModel
from probescan.geometry.transform import RigidTransform
from probescan.probe.pose import FaceObservation, estimate_flag_pose

REFERENCE_FACE = 1


@dataclass(frozen=True, eq=False)
class FacePoseEstimate:
    """One face's measured pose in the flag frame.

    Parameters
    ----------
    face_id : int
    T_flag_face : RigidTransform
    cov_rt : ndarray of shape (6, 6)
        Covariance of the face's small motion ``(omega (rad), tau (mm))`` in its own frame;
        zero for the reference face (the gauge).
    corner_std_mm : float
        Largest 3-D standard deviation (root of the trace) of the face's corners in the flag
        frame.
    n_views : int
        Views in which the face was seen (with another).
    """

    face_id: int
    T_flag_face: RigidTransform
    cov_rt: np.ndarray
    corner_std_mm: float
    n_views: int

    @property
    def rotation_std_deg(self) -> np.ndarray:
        """Standard deviation of the rotation about the face's x, y, z axes, deg, (3,)."""
        return np.degrees(np.sqrt(np.diag(self.cov_rt)[:3]))

    @property
    def translation_std_mm(self) -> np.ndarray:
        """Standard deviation of the translation along the face's axes, mm, (3,)."""
        return np.sqrt(np.diag(self.cov_rt)[3:])


@dataclass(frozen=True, eq=False)
class FlagBundle:
    """The measured flag and how well the views determined it.

    Parameters
    ----------
    flag : FlagModel
        ``measured=True``; corners ``T_flag_face @ p_face`` of the design's printed grids.
    faces : tuple of FacePoseEstimate
        In face-id order.
    reference_face : int
    T_world_flag : tuple of RigidTransform
        The flag's pose in each view used.
    reprojection_rms_px : float
        RMS residual per image coordinate over all corners.
    sigma_px : float
        Corner noise estimated from the residuals, the covariances' scale.
    n_views : int
        Views used (those with two or more faces).
    n_corners : int
        Corner observations (each seen in both cameras).
    """

    flag: FlagModel
    faces: tuple[FacePoseEstimate, ...]
    reference_face: int
    T_world_flag: tuple[RigidTransform, ...]
    reprojection_rms_px: float
    sigma_px: float
    n_views: int
    n_corners: int

    def face(self, face_id: int) -> FacePoseEstimate:
        for f in self.faces:
            if f.face_id == face_id:
                return f
        raise KeyError(f"no face {face_id} in the bundle")


def _exp(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return Rotation.from_rotvec(x[:3]).as_matrix(), x[3:]


def _compose(R0: np.ndarray, t0: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R0, t0) (Exp(omega), tau)``."""
    dR, tau = _exp(x)
    return R0 @ dR, R0 @ tau + t0


def _check_connected(views: list[tuple[FaceObservation, ...]], flag: FlagModel, ref: int) -> None:
    seen = {o.face_id for v in views for o in v}
    never = [f.face_id for f in flag.faces if f.face_id not in seen]
    if never:
        raise EstimationError(
            f"faces {', '.join(map(str, never))} are never seen together with another face: "
            "take views that show each of them beside a neighbour"
        )
    linked, frontier = {ref}, [ref]
    while frontier:
        k = frontier.pop()
        for v in views:
            ids = {o.face_id for o in v}
            if k in ids:
                for j in ids - linked:
                    linked.add(j)
                    frontier.append(j)
    apart = sorted(seen - linked)
    if apart:
        raise EstimationError(
            f"faces {', '.join(map(str, apart))} are never linked to face {ref} through views "
            "showing two faces together: their place on the flag is undetermined"
        )


def measure_flag(
    views: Sequence[Sequence[FaceObservation]],
    rig: StereoRig,
    flag: FlagModel,
    *,
    reference_face: int = REFERENCE_FACE,
    name: str | None = None,
) -> FlagBundle:
    """The real layout of all faces of a flag, by bundle adjustment of free-hand views.

    Parameters
    ----------
    views : sequence of sequence of FaceObservation
        The faces seen in both cameras in each view; views with fewer than two faces are
        left out (they say nothing about the layout).
    rig : StereoRig
        The calibrated scanner.
    flag : FlagModel
        The design (or an earlier measurement): the printed grids, the starting layout and
        the reference face's pose.
    reference_face : int
        The face held at its pose in ``flag`` (the gauge).
    name : str, optional
        Name of the measured model (default the design's).

    Returns
    -------
    FlagBundle

    Raises
    ------
    EstimationError
        A face never seen beside another, or not linked to the reference face; no view
        with two faces.
    """
    views = [tuple(v) for v in views if len(v) >= 2]
    if not views:
        raise EstimationError("no view shows two faces of the flag together")
    _check_connected(views, flag, reference_face)
    free = [f.face_id for f in flag.faces if f.face_id != reference_face]
    col_face = {k: 6 * len(views) + 6 * i for i, k in enumerate(free)}
    T_view0 = [estimate_flag_pose(v, rig, flag).T for v in views]
    p_face = {f.face_id: f.p_face for f in flag.faces}
    T_face0 = {f.face_id: (f.T_flag_face.R, f.T_flag_face.t) for f in flag.faces}

    blocks = []  # (view, face_id, corner points in face frame, observed pixels (M, 4))
    for iv, v in enumerate(views):
        for o in v:
            idx = flag.face(o.face_id).corner_index(o.grid_ij)
            if np.any(idx < 0):
                raise EstimationError(
                    f"view {iv + 1}, face {o.face_id}: grid indices the flag model lacks"
                )
            blocks.append(
                (iv, o.face_id, p_face[o.face_id][idx], np.hstack([o.q_left_px, o.q_right_px]))
            )
    n_res = sum(4 * b[2].shape[0] for b in blocks)
    n_par = 6 * len(views) + 6 * len(free)

    sparsity = lil_matrix((n_res, n_par), dtype=int)
    row = 0
    for iv, k, p, _ in blocks:
        rows = slice(row, row + 4 * p.shape[0])
        sparsity[rows, 6 * iv : 6 * iv + 6] = 1
        if k in col_face:
            sparsity[rows, col_face[k] : col_face[k] + 6] = 1
        row += 4 * p.shape[0]

    # every corner observation in one array, with its view and face, for one projection
    pt_view = np.concatenate([np.full(b[2].shape[0], b[0]) for b in blocks])
    pt_face = np.concatenate([np.full(b[2].shape[0], b[1]) for b in blocks])
    pt_p = np.concatenate([b[2] for b in blocks])
    pt_q = np.concatenate([b[3] for b in blocks])
    face_slot = {k: i for i, k in enumerate(sorted(T_face0))}
    pt_slot = np.array([face_slot[k] for k in pt_face])
    R_face0 = np.stack([T_face0[k][0] for k in sorted(T_face0)])
    t_face0 = np.stack([T_face0[k][1] for k in sorted(T_face0)])
    R_view0 = np.stack([T.R for T in T_view0])
    t_view0 = np.stack([T.t for T in T_view0])
    free_slots = np.array([face_slot[k] for k in free])

    def poses(x: np.ndarray):
        xv = x[: 6 * len(views)].reshape(-1, 6)
        Rv = R_view0 @ Rotation.from_rotvec(xv[:, :3]).as_matrix()
        tv = np.einsum("vij,vj->vi", R_view0, xv[:, 3:]) + t_view0
        Rf, tf = R_face0.copy(), t_face0.copy()
        xf = x[6 * len(views) :].reshape(-1, 6)
        Rf[free_slots] = R_face0[free_slots] @ Rotation.from_rotvec(xf[:, :3]).as_matrix()
        tf[free_slots] = (
            np.einsum("fij,fj->fi", R_face0[free_slots], xf[:, 3:]) + t_face0[free_slots]
        )
        return Rv, tv, Rf, tf

    def residuals(x: np.ndarray) -> np.ndarray:
        Rv, tv, Rf, tf = poses(x)
        p_flag = np.einsum("nij,nj->ni", Rf[pt_slot], pt_p) + tf[pt_slot]
        p_left = np.einsum("nij,nj->ni", Rv[pt_view], p_flag) + tv[pt_view]
        ql = rig.left.project(p_left)
        qr = rig.right.project(rig.T_right_left.apply(p_left))
        return (np.hstack([ql, qr]) - pt_q).reshape(-1)

    sol = least_squares(
        residuals, np.zeros(n_par), jac_sparsity=sparsity, method="trf", x_scale="jac"
    )
    if not np.all(np.isfinite(sol.fun)):
        raise EstimationError("the flag bundle left corners behind a camera")
    r = sol.fun
    sigma = float(np.sqrt(r @ r / max(n_res - n_par, 1)))
    J = sol.jac
    JtJ = (J.T @ J).toarray() if hasattr(J, "toarray") else J.T @ J
    cov_all = sigma**2 * np.linalg.inv(JtJ)

    n_views_of = {k: sum(any(o.face_id == k for o in v) for v in views) for k in T_face0}
    estimates, models = [], []
    for f in flag.faces:
        k = f.face_id
        if k in col_face:
            c = col_face[k]
            R, t = _compose(*T_face0[k], sol.x[c : c + 6])
            cov = cov_all[c : c + 6, c : c + 6].copy()
        else:
            R, t = T_face0[k]
            cov = np.zeros((6, 6))
        T = RigidTransform(R, t, "flag", f.frame)
        corner_var = []
        for p in f.p_face:
            skew = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
            Jc = np.hstack([-R @ skew, R])
            corner_var.append(np.trace(Jc @ cov @ Jc.T))
        cov.setflags(write=False)
        estimates.append(
            FacePoseEstimate(k, T, cov, float(np.sqrt(max(corner_var))), n_views_of[k])
        )
        models.append(FaceModel(k, T, f.grid_ij, T.apply(f.p_face)))
    measured = FlagModel(
        tuple(models),
        flag.layout,
        flag.side_mm,
        flag.height_mm,
        name=flag.name if name is None else name,
        measured=True,
    )
    view_poses = tuple(
        RigidTransform(*_compose(T.R, T.t, sol.x[6 * i : 6 * i + 6]), "world", "flag")
        for i, T in enumerate(T_view0)
    )
    return FlagBundle(
        flag=measured,
        faces=tuple(estimates),
        reference_face=reference_face,
        T_world_flag=view_poses,
        reprojection_rms_px=float(np.sqrt(np.mean(r**2))),
        sigma_px=sigma,
        n_views=len(views),
        n_corners=n_res // 4,
    )
