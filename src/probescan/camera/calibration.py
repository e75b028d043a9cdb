"""Camera and stereo-rig calibration from images of a board, with per-view quality.

Pipeline of :func:`calibrate_stereo`: find the board in every image
(:func:`probescan.camera.detection.detect_board`, over a thread pool: OpenCV and numpy
release the GIL), pair the detections (ChArUco: the corners both images see), calibrate
each camera (``cv2.calibrateCameraExtended``), reject outlier views one at a time with
the figures that condemned them, check that every pair's left and right board poses
agree with the others (this catches a grid read in a different order on the two sides,
and fixes it where the board's symmetry allows), estimate the board's bow and twist from
all views of both cameras (:mod:`probescan.camera.board_shape`: a printed board is not
flat, and a flat model bends the focal lengths and the baseline to absorb its shape),
re-calibrating each camera on the shaped board, then ``cv2.stereoCalibrate`` twice:
with the intrinsics fixed, and jointly (intrinsics, distortion and the rig refined
together from the mono values). The kept solution's parameter covariance comes from the
joint fit's Jacobian and residual variance (:mod:`probescan.camera.rig_covariance`;
for the fixed-intrinsics solution it is the joint fit's information at that solution).

The joint solution is the one kept: it is the maximum-likelihood estimate of the whole
rig (one board pose per pair, seen by both cameras, instead of one per image), so it
uses the rigid link the mono calibrations ignore. It is refused, and the fixed one kept,
when it moves a focal length or principal point by more than ``_JOINT_MAX_DRIFT_STD``
of that camera's mono standard deviations: a sign of unsynchronised images or a rig
that moved, where the joint fit would bend the intrinsics to absorb the motion. The
mono reports (RMS, per-view tables, standard deviations) are those of the mono
calibrations, whichever stereo solution is kept.

All RMS figures are OpenCV's: the square root of the mean, over all corners, of the
squared length of the 2-D reprojection residual, in pixels.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from probescan.camera.board_shape import FLAT, BoardShape, ShapeView, refine_board_shape
from probescan.camera.boards import BoardSpec, ChessboardSpec
from probescan.camera.calibration_report import CameraReport, StereoCalibration, camera_report
from probescan.camera.detection import BoardDetection, _grid_symmetries, detect_board
from probescan.camera.model import Camera, StereoRig
from probescan.camera.rig_covariance import rig_covariance
from probescan.errors import EstimationError, IllConditionedError, InputError
from probescan.geometry.transform import RigidTransform

Progress = Callable[[str, int, int], None]
"""``progress(stage, done, total)``: ``"detecting"`` once per image (total: all images),
then ``"calibrating"`` at 0 of 1 and at 1 of 1 (the solver runs take well under a
second, and outlier rejection makes their number unknown beforehand)."""

DISTORTION_MODELS = {"standard": 0, "rational": cv2.CALIB_RATIONAL_MODEL}
_DISTORTION_TERMS = {0: 5, cv2.CALIB_RATIONAL_MODEL: 8}
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
_MIN_VIEWS = 3
_MIN_CORNERS = 6
# Outlier views: RMS above max(3 x median, median + 5 MAD) and above an absolute floor
# (a view at 0.3 px among views at 0.1 px is not worth losing).
_OUTLIER_MEDIAN_FACTOR = 3.0
_OUTLIER_MAD_FACTOR = 5.0
_OUTLIER_FLOOR_PX = 0.5
_MAD_TO_STD = 1.4826
# A median and MAD of fewer views say nothing about the spread.
_MIN_VIEWS_FOR_SPREAD = 5
# Pair consistency: each pair's T_right_left from the two mono board poses.
_PAIR_MAX_ANGLE_DEG = 10.0
_PAIR_MAX_SHIFT_FRACTION = 0.25
_JOINT_MAX_DRIFT_STD = 5.0
# Focal lengths known to worse than this (relative std) mean the views do not
# determine the camera (too few corners, too small in the image).
_MAX_FOCAL_REL_STD = 0.05
# Boards all in parallel planes do not determine the focal length (Zhang's method
# degenerates), whatever OpenCV's standard deviations say then.
_MIN_TILT_SPREAD_DEG = 5.0
# Board shape: alternate shape steps and re-calibrations until a step changes the shape by
# less than a micrometre peak to valley.
_SHAPE_MAX_ITERATIONS = 5
_SHAPE_TOLERANCE_MM = 0.001


# public entry points ------------------------------------------------------------------
def calibrate_camera(
    images: Sequence[np.ndarray],
    spec: BoardSpec,
    *,
    names: Sequence[str],
    distortion_model: str = "standard",
    max_view_rms_px: float | None = None,
    progress: Progress | None = None,
) -> tuple[Camera, CameraReport]:
    """Calibrate one camera from images of a board.

    Parameters
    ----------
    images : sequence of ndarray (H, W) uint8/uint16 or (H, W, 3) uint8
        Views of the board, all of one size; not modified.
    spec : ChessboardSpec or CharucoSpec
    names : sequence of str
        One name per image, used in the report and in error messages.
    distortion_model : str
        ``"standard"`` (k1 k2 p1 p2 k3) or ``"rational"`` (adds k4 k5 k6).
    max_view_rms_px : float, optional
        Also reject views whose RMS exceeds this (worst first, recalibrating each time).
    progress : callable, optional
        ``progress(stage, done, total)``.

    Returns
    -------
    camera : Camera
    report : CameraReport

    Raises
    ------
    EstimationError
        Fewer than 3 usable views remain; the message names every rejected view and why.
    IllConditionedError
        The views do not determine the focal lengths.
    """
    _check_names(names, len(images), "images")
    flags = _distortion_flags(distortion_model)
    image_size = _common_size(images, names)
    n = len(images)
    with _executor() as pool:
        detections = _detect_all(images, spec, pool, progress, 0, n)
    reasons: dict[int, str] = {}
    views: dict[int, BoardDetection] = {}
    for i, det in enumerate(detections):
        if det is None:
            reasons[i] = "board not found"
        elif det.n_corners < _MIN_CORNERS:
            reasons[i] = f"only {det.n_corners} corners found ({_MIN_CORNERS} needed)"
        else:
            views[i] = det
    _report(progress, "calibrating", 0, 1)
    last_rms: dict[int, float] = {}
    while True:
        active = sorted(views)
        _require_views(active, reasons, names, "views")
        fit = _fit_mono(spec, [views[i] for i in active], image_size, flags)
        last_rms.update(zip(active, fit.per_view_rms, strict=True))
        worst = _worst_outlier(fit.per_view_rms, max_view_rms_px)
        if worst is None:
            break
        k, why = worst
        reasons[active[k]] = f"view RMS {fit.per_view_rms[k]:.3f} px {why}"
        del views[active[k]]
    _check_conditioning(fit, "camera")
    report = camera_report(
        fit.camera, fit.std, fit.rms, detections, views, reasons, last_rms, names, image_size
    )
    _report(progress, "calibrating", 1, 1)
    return fit.camera, report


def calibrate_stereo(
    left_images: Sequence[np.ndarray],
    right_images: Sequence[np.ndarray],
    spec: BoardSpec,
    *,
    names: Sequence[str],
    max_view_rms_px: float | None = None,
    distortion_model: str = "standard",
    estimate_board_shape: bool = True,
    progress: Progress | None = None,
) -> StereoCalibration:
    """Calibrate a stereo rig from synchronised image pairs of a board.

    Parameters
    ----------
    left_images, right_images : sequence of ndarray (H, W) uint8/uint16 or (H, W, 3) uint8
        Pair ``i`` is ``(left_images[i], right_images[i])``; each side of one size; not
        modified.
    spec : ChessboardSpec or CharucoSpec
        The board; its square size in mm makes the baseline mm.
    names : sequence of str
        One name per pair (e.g. ``"left01.jpg|right01.jpg"``), used in the reports and in
        error messages.
    max_view_rms_px : float, optional
        Also reject pairs where either view's RMS exceeds this.
    distortion_model : str
        ``"standard"`` (5 terms) or ``"rational"`` (8 terms).
    estimate_board_shape : bool
        Estimate the board's bow and twist from the views (:mod:`probescan.camera.board_shape`)
        and calibrate on the shaped board; False trusts the board to be flat.
    progress : callable, optional
        ``progress(stage, done, total)``.

    Returns
    -------
    StereoCalibration

    Raises
    ------
    EstimationError
        Fewer than 3 usable pairs remain; the message names every rejected pair and why.
    IllConditionedError
        The pairs do not determine a camera's focal lengths.
    """
    n = len(left_images)
    if len(right_images) != n:
        raise ValueError(f"{n} left images but {len(right_images)} right images")
    _check_names(names, n, "pairs")
    flags = _distortion_flags(distortion_model)
    size_left = _common_size(left_images, names)
    size_right = _common_size(right_images, names)
    with _executor() as pool:
        found = _detect_all([*left_images, *right_images], spec, pool, progress, 0, 2 * n)
    dets = {"left": found[:n], "right": found[n:]}

    reasons: dict[int, str] = {}
    pairs: dict[int, dict[str, BoardDetection]] = {}
    for i in range(n):
        missing = [side for side in ("left", "right") if dets[side][i] is None]
        if missing:
            where = "either image" if len(missing) == 2 else f"{missing[0]} image"
            reasons[i] = f"board not found in {where}"
            continue
        left, right = _common_corners(dets["left"][i], dets["right"][i])
        if left.n_corners < _MIN_CORNERS:
            reasons[i] = (
                f"only {left.n_corners} corners seen in both images ({_MIN_CORNERS} needed)"
            )
            continue
        pairs[i] = {"left": left, "right": right}

    sizes = {"left": size_left, "right": size_right}
    _report(progress, "calibrating", 0, 1)
    last_rms: dict[str, dict[int, float]] = {"left": {}, "right": {}}
    reread: set[int] = set()
    while True:
        active = sorted(pairs)
        _require_views(active, reasons, names, "stereo pairs")
        fits = {
            side: _fit_mono(spec, [pairs[i][side] for i in active], sizes[side], flags)
            for side in ("left", "right")
        }
        for side in ("left", "right"):
            last_rms[side].update(zip(active, fits[side].per_view_rms, strict=True))
        worst = _worst_pair_outlier(fits, max_view_rms_px)
        if worst is not None:
            k, why = worst
            reasons[active[k]] = why
            del pairs[active[k]]
            continue
        changed = _check_pair_poses(spec, pairs, active, fits, reasons, reread)
        if not changed:
            break
    for side in ("left", "right"):
        _check_conditioning(fits[side], f"{side} camera")

    active = sorted(pairs)
    shape = FLAT
    if estimate_board_shape:
        shape, fits = _fit_board_shape(spec, pairs, active, fits, sizes, flags)
    obj = [_object_points(spec, pairs[i]["left"], shape) for i in active]
    q_left = [pairs[i]["left"].q_px.astype(np.float32) for i in active]
    q_right = [pairs[i]["right"].q_px.astype(np.float32) for i in active]
    cam_l, cam_r = fits["left"].camera, fits["right"].camera
    fixed = _stereo(obj, q_left, q_right, cam_l, cam_r, size_left, flags | cv2.CALIB_FIX_INTRINSIC)
    joint = _stereo(
        obj, q_left, q_right, cam_l, cam_r, size_left, flags | cv2.CALIB_USE_INTRINSIC_GUESS
    )
    drift = max(
        _intrinsic_drift(fits["left"], joint.left),
        _intrinsic_drift(fits["right"], joint.right),
    )
    chosen, mode = (
        (joint, "joint") if drift <= _JOINT_MAX_DRIFT_STD else (fixed, "fixed_intrinsics")
    )

    reports = {}
    for side in ("left", "right"):
        used = {i: pairs[i][side] for i in active}
        fit = fits[side]
        reports[side] = camera_report(
            fit.camera,
            fit.std,
            fit.rms,
            dets[side],
            used,
            reasons,
            last_rms[side],
            names,
            sizes[side],
        )
    rig = StereoRig(
        chosen.left,
        chosen.right,
        RigidTransform(chosen.R, chosen.t, "cam_right", "cam_left"),
    )
    try:
        covariance = rig_covariance(rig, obj, q_left, q_right, chosen.rvecs, chosen.tvecs)
    except EstimationError:
        covariance = None
    _report(progress, "calibrating", 1, 1)
    return StereoCalibration(
        rig=rig,
        left=reports["left"],
        right=reports["right"],
        rms_stereo_px=chosen.rms,
        per_pair_rms_px={names[i]: float(r) for i, r in zip(active, chosen.per_pair, strict=True)},
        rejected=tuple((names[i], reasons[i]) for i in sorted(reasons)),
        n_pairs_used=len(active),
        rms_stereo_fixed_px=fixed.rms,
        rms_stereo_joint_px=joint.rms,
        stereo_mode=mode,
        board_shape=shape,
        board_flatness_pv_mm=shape.peak_to_valley_mm(spec),
        rig_covariance=covariance,
    )


def _fit_board_shape(
    spec: BoardSpec,
    pairs: dict[int, dict[str, BoardDetection]],
    active: list[int],
    fits: dict[str, _MonoFit],
    sizes: dict[str, tuple[int, int]],
    flags: int,
) -> tuple[BoardShape, dict[str, _MonoFit]]:
    """Alternate board-shape steps and mono re-calibrations on the shaped board."""
    shape = FLAT
    for _ in range(_SHAPE_MAX_ITERATIONS):
        views = [
            ShapeView(
                fits[side].camera,
                fits[side].rvecs[k],
                fits[side].tvecs[k],
                pairs[i][side].corner_ids,
                pairs[i][side].q_px.astype(np.float64),
            )
            for side in ("left", "right")
            for k, i in enumerate(active)
        ]
        new = refine_board_shape(spec, views, shape)
        step = BoardShape(new.coefficients_mm - shape.coefficients_mm).peak_to_valley_mm(spec)
        shape = new
        fits = {
            side: _fit_mono(
                spec,
                [pairs[i][side] for i in active],
                sizes[side],
                flags,
                shape=shape,
                guess=fits[side].camera,
            )
            for side in ("left", "right")
        }
        if step < _SHAPE_TOLERANCE_MM:
            break
    return shape, fits


# detection ----------------------------------------------------------------------------
def _executor() -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=max(1, min(8, os.cpu_count() or 1)))


def _detect_all(
    images: Sequence[np.ndarray],
    spec: BoardSpec,
    pool: ThreadPoolExecutor,
    progress: Progress | None,
    done: int,
    total: int,
) -> list[BoardDetection | None]:
    futures = [pool.submit(detect_board, image, spec) for image in images]
    out = []
    for k, fut in enumerate(futures):
        out.append(fut.result())
        _report(progress, "detecting", done + k + 1, total)
    return out


def _common_corners(
    left: BoardDetection, right: BoardDetection
) -> tuple[BoardDetection, BoardDetection]:
    if np.array_equal(left.corner_ids, right.corner_ids):
        return left, right
    ids, il, ir = np.intersect1d(left.corner_ids, right.corner_ids, return_indices=True)
    return (
        BoardDetection(left.q_px[il], ids, left.image_size),
        BoardDetection(right.q_px[ir], ids, right.image_size),
    )


# mono calibration ---------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _MonoFit:
    camera: Camera
    rms: float
    per_view_rms: np.ndarray  # (V,)
    rvecs: np.ndarray  # (V, 3) board -> camera
    tvecs: np.ndarray  # (V, 3) mm
    std: np.ndarray  # (18,) OpenCV's order


def _object_points(spec: BoardSpec, det: BoardDetection, shape: BoardShape = FLAT) -> np.ndarray:
    return shape.object_points(spec, det.corner_ids).astype(np.float32)


def _fit_mono(
    spec: BoardSpec,
    views: list[BoardDetection],
    image_size: tuple[int, int],
    flags: int,
    *,
    shape: BoardShape = FLAT,
    guess: Camera | None = None,
) -> _MonoFit:
    """Calibrate one camera; a shaped (non-planar) board needs the ``guess`` to start from."""
    obj = [_object_points(spec, d, shape) for d in views]
    q = [d.q_px.astype(np.float32) for d in views]
    K0, dist0 = (None, None) if guess is None else (guess.K.copy(), guess.dist.copy())
    if guess is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    try:
        rms, K, dist, rvecs, tvecs, std, _, per_view = cv2.calibrateCameraExtended(
            obj, q, image_size, K0, dist0, flags=flags, criteria=_CRITERIA
        )
    except cv2.error as exc:
        raise EstimationError(f"camera calibration failed in OpenCV: {exc.msg}") from exc
    return _MonoFit(
        camera=Camera(
            K, dist.reshape(-1)[: _DISTORTION_TERMS[flags & cv2.CALIB_RATIONAL_MODEL]], image_size
        ),
        rms=float(rms),
        per_view_rms=np.asarray(per_view, dtype=np.float64).reshape(-1),
        rvecs=np.asarray(rvecs, dtype=np.float64).reshape(-1, 3),
        tvecs=np.asarray(tvecs, dtype=np.float64).reshape(-1, 3),
        std=np.asarray(std, dtype=np.float64).reshape(-1),
    )


def _worst_outlier(rms: np.ndarray, max_view_rms_px: float | None) -> tuple[int, str] | None:
    """The worst view if it is an outlier: (index, why), else None."""
    k = int(np.argmax(rms))
    worst = float(rms[k])
    if max_view_rms_px is not None and worst > max_view_rms_px:
        return k, f"is above the limit max_view_rms_px = {max_view_rms_px:.3f} px"
    if rms.size < _MIN_VIEWS_FOR_SPREAD:
        return None
    median = float(np.median(rms))
    mad = _MAD_TO_STD * float(np.median(np.abs(rms - median)))
    limit = max(_OUTLIER_MEDIAN_FACTOR * median, median + _OUTLIER_MAD_FACTOR * mad)
    if worst > limit and worst > _OUTLIER_FLOOR_PX:
        return k, (
            f"is an outlier: above max(3 x median {median:.3f}, median + 5 MAD "
            f"{median + _OUTLIER_MAD_FACTOR * mad:.3f}) = {limit:.3f} px and the "
            f"{_OUTLIER_FLOOR_PX} px floor"
        )
    return None


def _worst_pair_outlier(
    fits: dict[str, _MonoFit], max_view_rms_px: float | None
) -> tuple[int, str] | None:
    """The pair to drop first, judged by each camera's own spread."""
    found = []
    for side in ("left", "right"):
        rms = fits[side].per_view_rms
        worst = _worst_outlier(rms, max_view_rms_px)
        if worst is not None:
            k, why = worst
            found.append((rms[k] / np.median(rms), k, f"{side} view RMS {rms[k]:.3f} px {why}"))
    if not found:
        return None
    _, k, why = max(found)
    return k, why


def _check_conditioning(fit: _MonoFit, what: str) -> None:
    normals = np.stack([cv2.Rodrigues(r)[0][:, 2] for r in fit.rvecs])  # board z, camera frame
    spread = np.degrees(np.arccos(np.clip((normals @ normals.T).min(), -1.0, 1.0)))
    if spread < _MIN_TILT_SPREAD_DEG:
        raise IllConditionedError(
            f"the board lies in nearly parallel planes in all views of the {what} (normals "
            f"within {spread:.1f} deg): its focal length is undetermined; add views with "
            f"the board tilted by at least {_MIN_TILT_SPREAD_DEG:.0f} deg from the others"
        )
    rel = fit.std[:2] / np.array([fit.camera.fx, fit.camera.fy])
    if not np.all(np.isfinite(rel)) or rel.max() > _MAX_FOCAL_REL_STD:
        raise IllConditionedError(
            f"the views do not determine the {what}'s focal length (relative std "
            f"{100 * np.nanmax(rel):.1f} %): add views with the board tilted and covering "
            "more of the image"
        )


# stereo -------------------------------------------------------------------------------
def _pose(rvec: np.ndarray, tvec: np.ndarray, cam: str) -> RigidTransform:
    return RigidTransform.from_rt(np.concatenate([rvec, tvec]), cam, "board")


def _check_pair_poses(
    spec: BoardSpec,
    pairs: dict[int, dict[str, BoardDetection]],
    active: list[int],
    fits: dict[str, _MonoFit],
    reasons: dict[int, str],
    reread: set[int],
) -> bool:
    """Check every pair's T_right_left (from its two board poses) against the consensus.

    Each pair offers one candidate rig per reading of its right grid: as detected, and,
    for a chessboard, turned by each symmetry of the grid (for a board whose colours are
    symmetric too, the two cameras may start the grid at opposite corners; with one
    camera mounted upside down they always do). The rig that most pairs can agree with
    is the consensus (ties: the one most pairs agree with as detected); each pair takes
    the reading that agrees with it (once: ``reread`` holds the pairs already re-read),
    or is rejected. Returns whether anything changed.
    """
    perms = [np.arange(spec.n_corners)]
    if isinstance(spec, ChessboardSpec):
        perms += [m.reshape(-1) for m in _grid_symmetries(spec.rows, spec.cols)[1:]]
    P = spec.object_points()
    moves = [_rigid_fit(P, P[perm]) for perm in perms]  # reading perm[j] as j: P[j] -> P[perm[j]]
    n_read = len(perms)
    cands = []  # pair k, reading s at k * n_read + s: T_right_left
    for k in range(len(active)):
        T_left = _pose(fits["left"].rvecs[k], fits["left"].tvecs[k], "cam_left")
        T_right = _pose(fits["right"].rvecs[k], fits["right"].tvecs[k], "cam_right")
        cands += [T_right @ S @ T_left.inverse() for S in moves]
    agree = _agreement(cands).reshape(len(cands), len(active), n_read)
    score = agree.any(axis=2).sum(axis=1) * (len(active) + 1) + agree[:, :, 0].sum(axis=1)
    ref = int(np.argmax(score))
    changed = False
    for k, i in enumerate(active):
        if agree[ref, k, 0]:
            continue
        readings = np.nonzero(agree[ref, k])[0]
        if readings.size and i not in reread:
            reread.add(i)
            right = _reread(pairs[i]["right"], perms[readings[0]])
            left, right = _common_corners(pairs[i]["left"], right)
            pairs[i] = {"left": left, "right": right}
        else:
            angle, shift = cands[k * n_read].distance_to(cands[ref])
            reasons[i] = (
                f"left and right board poses disagree with the other pairs' rig by "
                f"{np.degrees(angle):.1f} deg and {shift:.1f} mm (not the same board "
                "corners, or not synchronised)"
            )
            del pairs[i]
        changed = True
    return changed


def _reread(det: BoardDetection, perm: np.ndarray) -> BoardDetection:
    """The detection with corner ``perm[j]`` read as corner ``j``."""
    new_id = np.empty_like(perm)
    new_id[perm] = np.arange(perm.size)
    ids = new_id[det.corner_ids]
    order = np.argsort(ids)
    return BoardDetection(det.q_px[order], ids[order], det.image_size)


def _agreement(transforms: list[RigidTransform]) -> np.ndarray:
    """(M, M) bool: whether two same-frame transforms agree within the pair tolerances."""
    R = np.stack([T.R for T in transforms])
    t = np.stack([T.t for T in transforms])
    cos = (np.einsum("aij,bij->ab", R, R) - 1.0) / 2.0  # trace(Ra^T Rb)
    angle_deg = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    shift = np.linalg.norm(t[:, None] - t[None], axis=2)
    norm = np.linalg.norm(t, axis=1)
    scale = np.maximum(norm[:, None], norm[None])
    return (angle_deg <= _PAIR_MAX_ANGLE_DEG) & (shift <= _PAIR_MAX_SHIFT_FRACTION * scale)


def _rigid_fit(src: np.ndarray, dst: np.ndarray) -> RigidTransform:
    """The rotation and translation mapping src (N, 3) onto dst (N, 3) (Kabsch)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    U, _, Vt = np.linalg.svd((src - cs).T @ (dst - cd))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return RigidTransform(R, cd - R @ cs, "board", "board")


@dataclass(frozen=True, eq=False)
class _StereoFit:
    left: Camera
    right: Camera
    R: np.ndarray
    t: np.ndarray
    rms: float
    per_pair: np.ndarray  # (V,)
    rvecs: tuple[np.ndarray, ...]  # (V,) board poses in the left camera
    tvecs: tuple[np.ndarray, ...]


def _stereo(obj, q_left, q_right, cam_l: Camera, cam_r: Camera, size, flags) -> _StereoFit:
    try:
        out = cv2.stereoCalibrateExtended(
            obj, q_left, q_right,
            cam_l.K.copy(), cam_l.dist.copy(), cam_r.K.copy(), cam_r.dist.copy(),
            size, None, None, flags=flags, criteria=_CRITERIA,
        )  # fmt: skip
    except cv2.error as exc:
        raise EstimationError(f"stereo calibration failed in OpenCV: {exc.msg}") from exc
    rms, K1, d1, K2, d2, R, t, _, _, rvecs, tvecs, per_view = out
    per_view = np.asarray(per_view, dtype=np.float64).reshape(-1, 2)
    return _StereoFit(
        left=Camera(K1, d1.reshape(-1)[: cam_l.dist.size], cam_l.image_size),
        right=Camera(K2, d2.reshape(-1)[: cam_r.dist.size], cam_r.image_size),
        R=R,
        t=t.reshape(3),
        rms=float(rms),
        per_pair=np.sqrt(np.mean(per_view**2, axis=1)),
        rvecs=tuple(np.asarray(v, dtype=np.float64).reshape(3) for v in rvecs),
        tvecs=tuple(np.asarray(v, dtype=np.float64).reshape(3) for v in tvecs),
    )


def _intrinsic_drift(mono: _MonoFit, joint: Camera) -> float:
    """Largest move of fx, fy, cx, cy from mono to joint, in mono standard deviations."""
    a = np.array([mono.camera.fx, mono.camera.fy, mono.camera.cx, mono.camera.cy])
    b = np.array([joint.fx, joint.fy, joint.cx, joint.cy])
    return float(np.max(np.abs(b - a) / np.maximum(mono.std[:4], 1e-12)))


# checks and helpers ----------------------------------------------------------------------
def _report(progress: Progress | None, stage: str, done: int, total: int) -> None:
    if progress is not None:
        progress(stage, done, total)


def _check_names(names: Sequence[str], n: int, what: str) -> None:
    if len(names) != n:
        raise ValueError(f"{len(names)} names for {n} {what}")


def _distortion_flags(model: str) -> int:
    if model not in DISTORTION_MODELS:
        raise ValueError(
            f"distortion_model must be one of {sorted(DISTORTION_MODELS)}, got {model!r}"
        )
    return DISTORTION_MODELS[model]


def _common_size(images: Sequence[np.ndarray], names: Sequence[str]) -> tuple[int, int]:
    if len(images) == 0:
        raise EstimationError("no images given")
    h, w = np.asarray(images[0]).shape[:2]
    for name, image in zip(names, images, strict=True):
        if np.asarray(image).shape[:2] != (h, w):
            hi, wi = np.asarray(image).shape[:2]
            raise InputError(name, f"image is {wi}x{hi}, the first is {w}x{h}")
    return int(w), int(h)


def _require_views(
    active: list[int], reasons: dict[int, str], names: Sequence[str], what: str
) -> None:
    if len(active) >= _MIN_VIEWS:
        return
    listed = "; ".join(f"{names[i]}: {r}" for i, r in sorted(reasons.items()))
    raise EstimationError(
        f"only {len(active)} usable {what} of {len(names)} ({_MIN_VIEWS} needed); "
        f"rejected: {listed}"
    )
