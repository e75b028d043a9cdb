"""Stereo tracking of the flag: faces found in both images, triangulated, registered.

Faces accepted in both images are paired by id and their corners by grid index; the
pairs are triangulated (midpoint, then Levenberg-Marquardt on the reprojection error,
:func:`probescan.camera.stereo.triangulate_pixels`); the pose ``T_world_flag`` is the rigid
registration of all common faces' corners against the flag model at once
(:func:`probescan.geometry.registration.register_rigid`).

Two checks guard against a wrong answer. A corner pair whose reprojection residual
exceeds ``max_reprojection_px`` in either image (a corner matched to the wrong one, or off
its epipolar line) is dropped. A face that does not agree with the others is dropped: each
face in turn is predicted by the fit of the other faces, and the worst one goes when its
RMS deviation exceeds both ``outlier_factor`` times the others' own fit RMS and
``min_outlier_mm`` (a face given the wrong id, a grid shifted by one square). With only two
faces that disagree, the one with the lower quality score (then fewer corners) goes. Every
dropped face is reported with the figure that condemned it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from probescan.camera.model import StereoRig
from probescan.camera.stereo import triangulate_pixels
from probescan.errors import EstimationError
from probescan.flag.model import FlagModel
from probescan.flag.records import FaceDetection, FlagPose
from probescan.geometry.registration import register_rigid


@dataclass(frozen=True, eq=False)
class FacePair:
    """One face seen in both images, its corners paired.

    Attributes
    ----------
    face_id : int
    grid_ij : ndarray of shape (K, 2), int
        Grid indices of the corners found in both images.
    q_left_px, q_right_px : ndarray of shape (K, 2), float64, pixels
    p_flag : ndarray of shape (K, 3), float64, mm
        The model's corners.
    quality : float
        The lower of the two detections' quality scores.
    """

    face_id: int
    grid_ij: np.ndarray
    q_left_px: np.ndarray
    q_right_px: np.ndarray
    p_flag: np.ndarray
    quality: float


@dataclass(frozen=True, eq=False)
class Tracking:
    """A flag pose with the account of how it was reached.

    Attributes
    ----------
    pose : FlagPose
    left_ids, right_ids : tuple of int
        Faces accepted in each image.
    common_ids : tuple of int
        Faces accepted in both (before the consistency check).
    rejected : tuple of (int, str)
        Faces dropped from the fit and why.
    face_rms_mm : dict of int to float
        RMS registration residual of each face used.
    dropped_corners : int
        Corner pairs dropped for their reprojection residual.
    """

    pose: FlagPose
    left_ids: tuple[int, ...]
    right_ids: tuple[int, ...]
    common_ids: tuple[int, ...]
    rejected: tuple[tuple[int, str], ...]
    face_rms_mm: dict[int, float]
    dropped_corners: int


def _accepted(detections: Sequence[FaceDetection]) -> dict[int, FaceDetection]:
    """Accepted faces by id; an id accepted twice in one image is ambiguous and dropped."""
    seen: dict[int, list[FaceDetection]] = {}
    for d in detections:
        if d.accepted:
            seen.setdefault(int(d.face_id), []).append(d)
    return {k: v[0] for k, v in seen.items() if len(v) == 1}


def pair_faces(
    detections_left: Sequence[FaceDetection],
    detections_right: Sequence[FaceDetection],
    flag: FlagModel,
) -> list[FacePair]:
    """Faces accepted in both images, paired by id, corners paired by grid index.

    Parameters
    ----------
    detections_left, detections_right : sequence of FaceDetection
    flag : FlagModel

    Returns
    -------
    list of FacePair
        In face-id order; faces with fewer than 4 common corners known to the model are
        left out.
    """
    left, right = _accepted(detections_left), _accepted(detections_right)
    pairs = []
    for face_id in sorted(set(left) & set(right)):
        dl, dr = left[face_id], right[face_id]
        face = flag.face(face_id)
        key_r = {(int(i), int(j)): n for n, (i, j) in enumerate(np.asarray(dr.grid_ij))}
        il, ir = [], []
        for n, (i, j) in enumerate(np.asarray(dl.grid_ij)):
            m = key_r.get((int(i), int(j)))
            if m is not None:
                il.append(n)
                ir.append(m)
        il_a, ir_a = np.array(il, dtype=np.int64), np.array(ir, dtype=np.int64)
        grid = np.asarray(dl.grid_ij)[il_a].reshape(-1, 2)
        rows = face.corner_index(grid) if len(grid) else np.zeros(0, np.int64)
        known = rows >= 0
        if np.count_nonzero(known) < 4:
            continue
        pairs.append(
            FacePair(
                face_id,
                grid[known],
                np.asarray(dl.q_px, dtype=np.float64)[il_a[known]],
                np.asarray(dr.q_px, dtype=np.float64)[ir_a[known]],
                face.p_flag[rows[known]],
                float(min(dl.quality, dr.quality)),
            )
        )
    return pairs


NAME_TOLERANCE_SQUARES = 0.25
"""A grid whose bar was not read is named face k when each of its corners lies within this
many squares of where the flag's pose from the other faces puts face k's (a grid of
another face, a decoy or a grid one square off lies a square or more away)."""


def name_hidden_faces(
    detections_left: Sequence[FaceDetection],
    detections_right: Sequence[FaceDetection],
    rig: StereoRig,
    flag: FlagModel,
    T_world_flag,
) -> tuple[list[FaceDetection], list[FaceDetection]]:
    """Grids whose numbering bar was not read (``face_id`` 0, with ``candidates``: a
    thumb over the bar's end), named from the flag's pose from the other faces.

    A grid is named face k, and accepted, when k is one of its candidates, is not
    accepted elsewhere in that image, and every corner of the grid lies within
    :data:`NAME_TOLERANCE_SQUARES` of face k's model corner of the same index projected
    with ``T_world_flag``; exactly one candidate must fit. A decoy (a print of a face,
    its bar misprinted or hidden) lies elsewhere than the face it copies, which the pose
    puts where the real face is.

    Returns
    -------
    (list of FaceDetection, list of FaceDetection)
        The detections of each image, named grids replaced.
    """
    out = []
    for dets, camera, T_cam in (
        (detections_left, rig.left, None),
        (detections_right, rig.right, rig.T_right_left),
    ):
        taken = {d.face_id for d in dets if d.accepted}
        named_list = []
        for d in dets:
            named = _name(d, camera, T_cam, flag, T_world_flag, taken) if d.candidates else None
            if named is not None:
                taken.add(named)
                d = replace(d, face_id=named, accepted=True, reason="", candidates=())
            named_list.append(d)
        out.append(named_list)
    return out[0], out[1]


def _name(d: FaceDetection, camera, T_cam, flag: FlagModel, T_world_flag, taken) -> int | None:
    fits = []
    q = np.asarray(d.q_px, dtype=np.float64)
    for k in d.candidates:
        if k in taken:
            continue
        face = flag.face(k)
        rows = face.corner_index(d.grid_ij)
        if len(rows) == 0 or np.any(rows < 0):
            continue
        p = T_world_flag.apply(face.p_flag)
        if T_cam is not None:
            p = T_cam.apply(p)
        if np.any(p[:, 2] <= 0):
            continue
        pred = camera.project(p)  # every corner of the face, for its square size
        index = {(int(i), int(j)): n for n, (i, j) in enumerate(face.grid_ij)}
        step = [
            np.linalg.norm(pred[index[(i + 1, j)]] - pred[index[(i, j)]])
            for (i, j) in index
            if (i + 1, j) in index
        ] + [
            np.linalg.norm(pred[index[(i, j + 1)]] - pred[index[(i, j)]])
            for (i, j) in index
            if (i, j + 1) in index
        ]
        square_px = float(np.min(step)) if step else 0.0
        err = np.linalg.norm(pred[rows] - q, axis=1)
        if square_px > 0 and err.max() <= NAME_TOLERANCE_SQUARES * square_px:
            fits.append(k)
    return fits[0] if len(fits) == 1 else None


def _fit(p_flag: np.ndarray, p_world: np.ndarray):
    return register_rigid(p_flag, p_world, src="flag", dst="world")


def track_flag_details(
    detections_left: Sequence[FaceDetection],
    detections_right: Sequence[FaceDetection],
    rig: StereoRig,
    flag: FlagModel,
    *,
    max_reprojection_px: float = 2.0,
    outlier_factor: float = 5.0,
    min_outlier_mm: float = 0.15,
) -> Tracking:
    """The flag's pose from one stereo pair's detections, with the account of the fit;
    grids whose bar was not read are named from the pose of the other faces
    (:func:`name_hidden_faces`) and the pose fitted again with them.

    Parameters and errors as :func:`track_details_named`.
    """
    options = dict(
        max_reprojection_px=max_reprojection_px,
        outlier_factor=outlier_factor,
        min_outlier_mm=min_outlier_mm,
    )
    tracking = track_details_named(detections_left, detections_right, rig, flag, **options)
    if not any(d.candidates for d in (*detections_left, *detections_right)):
        return tracking
    left, right = name_hidden_faces(
        detections_left, detections_right, rig, flag, tracking.pose.T_world_flag
    )
    if [d.face_id for d in left + right] == [
        d.face_id for d in (*detections_left, *detections_right)
    ]:
        return tracking
    return track_details_named(left, right, rig, flag, **options)


def track_details_named(
    detections_left: Sequence[FaceDetection],
    detections_right: Sequence[FaceDetection],
    rig: StereoRig,
    flag: FlagModel,
    *,
    max_reprojection_px: float = 2.0,
    outlier_factor: float = 5.0,
    min_outlier_mm: float = 0.15,
) -> Tracking:
    """The flag's pose from the named faces of one stereo pair's detections, with the
    account of the fit.

    Parameters
    ----------
    detections_left, detections_right : sequence of FaceDetection
        The detector's faces in the left and right image (only accepted ones are used).
    rig : StereoRig
        The calibrated rig; the pose is in its ``world`` (the left camera's frame).
    flag : FlagModel
        Nominal or measured corners of the flag.
    max_reprojection_px : float
        Corner pairs whose reprojection residual exceeds this in either image are
        dropped.
    outlier_factor, min_outlier_mm : float
        A face is dropped when, predicted from the other faces' fit, its RMS deviation
        exceeds ``outlier_factor`` times their fit RMS and ``min_outlier_mm``.

    Returns
    -------
    Tracking

    Raises
    ------
    EstimationError
        No face is accepted in both images, or too few corners remain to fit a pose; the
        message names the faces seen in each image.
    """
    left_ids = tuple(sorted(_accepted(detections_left)))
    right_ids = tuple(sorted(_accepted(detections_right)))
    pairs = pair_faces(detections_left, detections_right, flag)
    common = tuple(p.face_id for p in pairs)
    seen = f"faces accepted: left {list(left_ids)}, right {list(right_ids)}"
    if not pairs:
        raise EstimationError(f"no face of the flag is accepted in both images ({seen})")
    ql = np.concatenate([p.q_left_px for p in pairs])
    qr = np.concatenate([p.q_right_px for p in pairs])
    tri = triangulate_pixels(rig, ql, qr)
    good = tri.valid & np.all(tri.reprojection_px <= max_reprojection_px, axis=1)
    dropped = int(len(good) - np.count_nonzero(good))
    face_of = np.concatenate([np.full(len(p.grid_ij), p.face_id) for p in pairs])
    p_flag_all = np.concatenate([p.p_flag for p in pairs])
    rejected: list[tuple[int, str]] = []
    faces = []
    for p in pairs:
        n_ok = int(np.count_nonzero(good[face_of == p.face_id]))
        if n_ok >= 4:
            faces.append(p.face_id)
        else:
            rejected.append(
                (p.face_id, f"only {n_ok} corners reproject within {max_reprojection_px} px")
            )
    quality = {p.face_id: (p.quality, len(p.grid_ij)) for p in pairs}

    def rows(ids) -> np.ndarray:
        return good & np.isin(face_of, list(ids))

    while len(faces) >= 2:
        worst, worst_excess, worst_msg = None, 1.0, ""
        for f in faces:
            others = [g for g in faces if g != f]
            m_others, m_f = rows(others), rows([f])
            if np.count_nonzero(m_others) < 3:
                continue
            try:
                fit = _fit(p_flag_all[m_others], tri.p[m_others])
            except EstimationError:
                continue
            pred = fit.T.apply(p_flag_all[m_f])
            rms_out = float(np.sqrt(np.mean(np.sum((pred - tri.p[m_f]) ** 2, axis=1))))
            limit = max(outlier_factor * fit.rms_mm, min_outlier_mm)
            if rms_out / limit > worst_excess:
                worst, worst_excess = f, rms_out / limit
                worst_msg = (
                    f"disagrees with faces {others}: {rms_out:.3f} mm RMS from their fit "
                    f"(limit {limit:.3f} mm)"
                )
        if worst is None:
            break
        if len(faces) == 2:
            # two faces that disagree: keep the better detected one
            worst = min(faces, key=lambda f: quality[f])
            other = [g for g in faces if g != worst][0]
            worst_msg = worst_msg.split(":", 1)[1].strip()
            worst_msg = f"disagrees with face {other} ({worst_msg}); kept the better grid"
        rejected.append((worst, worst_msg))
        faces.remove(worst)
    m = rows(faces)
    if np.count_nonzero(m) < 3 or not faces:
        raise EstimationError(
            f"too few consistent corners to fit the flag's pose ({seen}; rejected: "
            + "; ".join(f"face {f}: {why}" for f, why in rejected)
            + ")"
        )
    fit = _fit(p_flag_all[m], tri.p[m])
    residuals = fit.residuals_mm
    face_rms = {f: float(np.sqrt(np.mean(residuals[face_of[m] == f] ** 2))) for f in sorted(faces)}
    reproj = tri.reprojection_px[m]
    pose = FlagPose(
        T_world_flag=fit.T,
        face_ids=tuple(sorted(faces)),
        p_world=tri.p[m],
        p_flag=p_flag_all[m],
        residuals_mm=residuals,
        fit_rms_mm=float(np.sqrt(np.mean(residuals**2))),
        reprojection_rms_px=float(np.sqrt(np.mean(reproj**2))),
    )
    return Tracking(pose, left_ids, right_ids, common, tuple(rejected), face_rms, dropped)


def track_flag(
    detections_left: Sequence[FaceDetection],
    detections_right: Sequence[FaceDetection],
    rig: StereoRig,
    flag: FlagModel,
    **options,
) -> FlagPose:
    """The flag's pose from one stereo pair's detections.

    :func:`track_flag_details` without the account (same parameters and errors).

    Returns
    -------
    FlagPose
        ``T_world_flag`` with the triangulated and model corners used, their residuals,
        ``fit_rms_mm`` and ``reprojection_rms_px``.
    """
    return track_flag_details(detections_left, detections_right, rig, flag, **options).pose
