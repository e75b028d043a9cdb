"""The tracking campaign: the paper's 100 acquisitions, done on the virtual rig with truth.

Random hand-held poses of the probe (:func:`probescan.sim.flag_probe.probe_poses`) are rendered
in cluttered rooms with decoys (:func:`probescan.sim.flag_room.flag_room`), the flag detector
runs on both images and the tracker on its faces; every answer is scored against the
renders' truth. The same renders serve OpenCV's corner finders as peers:

- ``cornerSubPix`` on the corners our detector accepted (the same set), seeded at the
  true corner rounded to the nearest pixel (so up to 0.5 px off per axis, as a coarse
  detector leaves it), window half-size 0.4 of the local square (its shortest side in the
  image; 2 to 7 px), 40 iterations to 0.001 px;
- ``findChessboardCornersSB`` (``EXHAUSTIVE | ACCURACY``) on a crop of each accepted face
  whose inner corners (5 x 6) are all visible (the crop spans the corners plus 1.2 local
  squares); its corners are matched to the truth by nearest neighbour. Its speed is
  timed on whole images (``opencv_sb_ms_per_image``), the first pose of every room.

Every acquisition is also measured as a press (:func:`~probescan.probe.measure.
measure_tip_from_detections`, the operator's default limits) with a rig and a tip
calibration that are off the truth by one draw of their stated uncertainty
(:data:`RIG_UNCERTAINTY`, :data:`TIP_CALIBRATION_STD_MM`; a fresh draw per acquisition),
so the tip's error holds every source its predicted covariance claims: the tip error
over accepted presses, the squared Mahalanobis distance of the error (3 dof) and the
share of refused presses. Faces are scored against what each image allows
(:mod:`probescan.app.campaign_faces`): the recall of findable faces and the misses by
cause.

``ms_per_stereo_pair`` times our detection of both images and the tracking as the live
probing loop runs them (:class:`~probescan.flag.stereo.StereoDetector`: the right image
in a worker process), wall clock, on :data:`TIMED_PAIRS` acquisitions once the
rendering is over (both cores free), not the rendering; ``ms_per_stereo_pair_in_worker``
and ``cpu_ms_per_stereo_pair_in_worker`` are the same one image after the other inside
the rendering workers (beside the other workers' rendering). False positives are
counted on as many further frames of the rooms with no probe in them.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from probescan.app.campaign_faces import CAUSES, camera_centre, face_truths
from probescan.app.campaign_renders import CampaignRenders, CampaignView
from probescan.errors import EstimationError, InputError
from probescan.flag.detect import detect_faces
from probescan.flag.model import FlagModel, flag_from_dict, flag_to_dict, nominal_flag
from probescan.flag.stereo import StereoDetector
from probescan.flag.tracking import name_hidden_faces, track_flag_details
from probescan.io.files import write_text_atomic
from probescan.probe.measure import measure_tip_from_detections
from probescan.probe.pose import RigUncertainty
from probescan.probe.tip_calibration import FaceTipCalibration, ProbeCalibration, calibrate_probe
from probescan.sim import flag as simflag
from probescan.sim import flag_probe, flag_room
from probescan.sim.probe_geometry import P_TIP_FLAG
from probescan.sim.rig import SimRig, paper_rig

POSES_PER_ROOM = 15
"""Poses rendered in one room (a room is rendered once; its clutter and light then stay)."""

TIMED_PAIRS = 20
"""Acquisitions (the first of each of the first rooms) on which the live detector is timed
once the campaign's rendering is over, with both cores free."""

TIMED_REPEATS = 3
"""Runs per timed pair; the least is kept (the machine's other jobs only add)."""

WRONG_INDEX_SQUARES = 0.5
"""A corner farther than this many local squares from the truth of the face and index it
was given is a wrong id or index (its neighbours lie one square away)."""

RIG_UNCERTAINTY = RigUncertainty(
    focal_px=0.1, principal_px=0.01, rotation_rad=2e-6, translation_mm=0.002
)
"""The rig calibration the presses are measured with: off the true rig by one draw of
this, independent per parameter (it moves the tip 700 mm away by about 0.01 mm; a
principal point 0.01 px off alone moves it by 0.007 mm, through the disparity)."""

TIP_CALIBRATION_STD_MM = 0.004
"""The tip calibration's std per axis (a three-plane calibration, docs/probe.md)."""


@dataclass
class _PoseScore:
    """What one acquisition gives."""

    index: int
    usable: bool = False
    detected: int = 0
    accepted: int = 0
    wrong: int = 0
    wrong_notes: list[str] = field(default_factory=list)
    hidden_reported: int = 0
    corner_err: list[np.ndarray] = field(default_factory=list)
    subpix_err: list[np.ndarray] = field(default_factory=list)
    sb_err: list[np.ndarray] = field(default_factory=list)
    sb_tried: int = 0
    sb_found: int = 0
    pose_err_mm: float = float("nan")
    pose_err_deg: float = float("nan")
    tip_err_mm: float = float("nan")
    ms: float = 0.0
    cpu_ms: float = 0.0
    render_s: float = 0.0
    visible_faces: tuple[int, int] = (0, 0)
    usable_by_truth: bool = False
    note: str = ""
    findable: int = 0
    found: int = 0
    misses: dict[str, int] = field(default_factory=dict)
    press: str = "failed"  # ok, rejected, failed
    press_err_mm: float = float("nan")
    press_d2: float = float("nan")
    press_note: str = ""


@dataclass
class _RoomResult:
    """What one room's task gives: its poses' scores, the accepted faces in each
    clutter-only pair, OpenCV SB's times on whole images, the room's render time, and
    its first acquisition's images when the parent times the live detector on it."""

    scores: list[_PoseScore]
    false_positives: list[int]
    sb_ms: list[float]
    room_s: float
    timed_pair: tuple[np.ndarray, np.ndarray] | None


def _square_px(q: np.ndarray, grid_ij: np.ndarray) -> np.ndarray:
    """Local square size (px) at each corner: the shortest distance to its grid neighbours
    (a foreshortened face's squares are narrow one way)."""
    lookup = {(int(i), int(j)): n for n, (i, j) in enumerate(grid_ij)}
    out = np.empty(len(q))
    for n, (i, j) in enumerate(grid_ij):
        d = [
            np.linalg.norm(q[m] - q[n])
            for m in (lookup.get((i + di, j + dj)) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)))
            if m is not None
        ]
        out[n] = np.min(d) if d else np.nan
    return out


def _subpix(image: np.ndarray, q_true: np.ndarray, square_px: np.ndarray) -> np.ndarray:
    out = np.empty_like(q_true)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 40, 0.001)
    half = np.clip(np.round(0.4 * np.nan_to_num(square_px, nan=10.0)), 2, 7).astype(int)
    for hw in np.unique(half):
        m = half == hw
        seed = np.round(q_true[m]).astype(np.float32).reshape(-1, 1, 2)
        out[m] = cv2.cornerSubPix(image, seed, (int(hw), int(hw)), (-1, -1), crit).reshape(-1, 2)
    return out


def _sb_on_crop(image: np.ndarray, q_true: np.ndarray, square_px: float, shape: tuple[int, int]):
    """OpenCV's SB finder on a crop around a face's corners; errors matched to the truth
    (None when it finds no board or its corners do not match the truth one to one)."""
    h, w = image.shape
    pad = 1.2 * square_px
    x0, y0 = np.maximum(np.floor(q_true.min(axis=0) - pad), 0).astype(int)
    x1, y1 = np.minimum(np.ceil(q_true.max(axis=0) + pad) + 1, [w, h]).astype(int)
    crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    for size in (shape, shape[::-1]):
        found, corners = cv2.findChessboardCornersSB(crop, size, flags=flags)
        if found:
            q = corners.reshape(-1, 2).astype(np.float64) + [x0, y0]
            d = np.linalg.norm(q[:, None, :] - q_true[None, :, :], axis=2)
            nearest = d.argmin(axis=1)
            if len(set(nearest.tolist())) != len(q_true) or d.min(axis=1).max() > 1.5:
                return None
            return q - q_true[nearest]
    return None


def _score_pose(
    sim_rig: SimRig,
    flag: FlagModel,
    view: CampaignView,
    index: int,
    *,
    time_sb: bool,
    sb_times: list[float],
) -> _PoseScore:
    score = _PoseScore(index)
    grid = view.grid_ij
    t0, c0 = time.perf_counter(), time.process_time()
    detections = (detect_faces(view.left, flag), detect_faces(view.right, flag))
    try:
        tracking = track_flag_details(detections[0], detections[1], sim_rig.stereo, flag)
        # grids whose bar was not read, named as the tracker named them, scored as faces
        detections = name_hidden_faces(
            *detections, sim_rig.stereo, flag, tracking.pose.T_world_flag
        )
    except EstimationError as exc:
        tracking = None
        score.note = str(exc)
    score.ms = 1000.0 * (time.perf_counter() - t0)
    score.cpu_ms = 1000.0 * (time.process_time() - c0)
    visible = [
        {view.face_ids[k] for k in range(7) if view.visible[c, k].sum() >= 12} for c in (0, 1)
    ]
    score.visible_faces = (len(visible[0]), len(visible[1]))
    score.usable_by_truth = bool(visible[0] & visible[1])
    _score_press(score, sim_rig, flag, view, detections, index)
    for which in (0, 1):
        image = view.image(which)
        image_f = image.astype(np.float32)
        right_ids: set[int] = set()
        for det in detections[which]:
            if det.face_id == 0:  # a grid whose bar was not read, left unnamed: no face
                continue
            score.detected += 1
            if not det.accepted:
                continue
            score.accepted += 1
            k = view.face_ids.index(det.face_id)
            rows = flag.face(det.face_id).corner_index(det.grid_ij)
            truth = view.q_px[which, k][rows]
            vis = view.visible[which, k][rows]
            sq = _square_px(view.q_px[which, k], grid)[rows]
            err = det.q_px - truth
            dist = np.linalg.norm(err, axis=1)
            bad = ~(dist <= WRONG_INDEX_SQUARES * np.nan_to_num(sq, nan=10.0))
            if np.any(bad):
                score.wrong += 1
                score.wrong_notes.append(
                    f"camera {which}: face {det.face_id}, {int(bad.sum())} of {len(bad)} corners "
                    f"more than {WRONG_INDEX_SQUARES} squares from their truth "
                    f"(max {np.nanmax(dist):.1f} px)"
                )
                continue
            right_ids.add(det.face_id)
            score.hidden_reported += int(np.count_nonzero(~vis))
            good = vis
            score.corner_err.append(err[good])
            score.subpix_err.append(_subpix(image_f, truth[good], sq[good]) - truth[good])
            if view.visible[which, k].all():
                score.sb_tried += 1
                nx, ny = flag.layout.grid_shape
                e = _sb_on_crop(image, view.q_px[which, k], float(np.nanmedian(sq)), (nx, ny))
                if e is not None:
                    score.sb_found += 1
                    score.sb_err.append(e)
        centre = camera_centre(None if which == 0 else sim_rig.stereo.T_right_left)
        truths = face_truths(
            image, flag, view.T_world_flag, centre, view.face_ids, view.q_px[which],
            view.visible[which],
        )  # fmt: skip
        for truth in truths:
            if not truth.findable:
                continue
            score.findable += 1
            if truth.face_id in right_ids:
                score.found += 1
            else:
                cause = truth.miss_cause()
                score.misses[cause] = score.misses.get(cause, 0) + 1
        if time_sb:
            nx, ny = flag.layout.grid_shape
            t = time.perf_counter()
            cv2.findChessboardCornersSB(
                image, (nx, ny), flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
            )
            sb_times.append(1000.0 * (time.perf_counter() - t))
    if tracking is not None:
        score.usable = True
        T = tracking.pose.T_world_flag
        truth = view.T_world_flag
        score.pose_err_mm = float(np.linalg.norm(T.t - truth.t))
        c = np.clip((np.trace(T.R @ truth.R.T) - 1) / 2, -1.0, 1.0)
        score.pose_err_deg = float(np.degrees(np.arccos(c)))
        score.tip_err_mm = float(np.linalg.norm(T.apply(P_TIP_FLAG) - truth.apply(P_TIP_FLAG)))
    return score


def _drawn_calibration(flag: FlagModel, rng: np.random.Generator) -> ProbeCalibration:
    """The virtual probe's tip calibration, off the true tip by one draw of its std."""
    p_tip = P_TIP_FLAG + rng.normal(0.0, TIP_CALIBRATION_STD_MM, 3)
    cov = np.eye(3) * TIP_CALIBRATION_STD_MM**2
    faces = []
    for face in flag.faces:
        R = face.T_flag_face.R
        faces.append(
            FaceTipCalibration(
                face.face_id, "three_planes", face.T_flag_face.inverse().apply(p_tip),
                R.T @ cov @ R, p_tip, cov, 0.0, (), 0.0, 0,
            )
        )  # fmt: skip
    return calibrate_probe(faces, flag)


def _score_press(
    score: _PoseScore,
    sim_rig: SimRig,
    flag: FlagModel,
    view: CampaignView,
    detections: tuple[list, list],
    index: int,
) -> None:
    """The acquisition measured as a press, with a rig and a tip calibration drawn off the
    truth by their uncertainty (the draw seeded by the acquisition)."""
    rng = np.random.default_rng([index, 19])
    rig = RIG_UNCERTAINTY.perturbed(
        sim_rig.stereo, rng.normal(0.0, 1.0, 14) * RIG_UNCERTAINTY.stds()
    )
    try:
        m = measure_tip_from_detections(
            detections[0], detections[1], rig, flag, _drawn_calibration(flag, rng),
            rig_uncertainty=RIG_UNCERTAINTY,
        )  # fmt: skip
    except (EstimationError, InputError) as exc:
        score.press, score.press_note = "failed", str(exc)
        return
    e = m.p_world - view.T_world_flag.apply(P_TIP_FLAG)
    score.press = "ok" if m.accepted else "rejected"
    score.press_note = m.reason
    score.press_err_mm = float(np.linalg.norm(e))
    score.press_d2 = float(e @ np.linalg.solve(m.cov, e))


def _room_task(args) -> _RoomResult:
    (
        binning,
        realism,
        room_seed,
        jobs,
        n_clutter,
        flag_dict,
        time_sb,
        failure_dir,
        threads,
        renders,
        keep_pair,
    ) = args
    flag = flag_from_dict(flag_dict)
    sim_rig = paper_rig(binning=binning)
    room_s = 0.0
    room = None

    def the_room() -> flag_room.FlagRoom:
        nonlocal room, room_s
        if room is None:
            t_room = time.perf_counter()
            room = flag_room.flag_room(sim_rig, flag, room_seed, realism=realism)
            room_s = time.perf_counter() - t_room
        return room

    scores, sb_times, timed_pair = [], [], None
    for n, (index, pose, noise_seed) in enumerate(jobs):
        t = time.perf_counter()
        view = None if renders is None else renders.load_view(index)
        if view is None:
            view = CampaignView.of(
                simflag.render_flag_view(
                    sim_rig,
                    flag,
                    pose,
                    the_room(),
                    seed=noise_seed,
                    realism=realism,
                    threads=threads,
                )
            )
            if renders is not None:
                renders.save_view(index, view)
        render_s = time.perf_counter() - t
        score = _score_pose(
            sim_rig, flag, view, index, time_sb=time_sb and n == 0, sb_times=sb_times
        )
        score.render_s = render_s
        if keep_pair and n == 0:
            timed_pair = (view.left, view.right)
        if failure_dir is not None and (
            score.wrong or (score.usable_by_truth and not score.usable)
        ):
            for which in (0, 1):
                cv2.imwrite(
                    str(Path(failure_dir) / f"pose{index:04d}_{'LR'[which]}.png"), view.image(which)
                )
        scores.append(score)
    false_pos = []
    for m in range(n_clutter):
        frames = None if renders is None else renders.load_clutter(room_seed, m)
        if frames is None:
            frames = simflag.render_room_view(sim_rig, the_room(), seed=10_000 + 97 * room_seed + m)
            if renders is not None:
                renders.save_clutter(room_seed, m, *frames)
        count = 0
        for image in frames:
            count += sum(d.accepted for d in detect_faces(image, flag))
        false_pos.append(count)
    return _RoomResult(scores, false_pos, sb_times, room_s, timed_pair)


def finite(value: Any) -> Any:
    """``value`` with every non-finite float (in dicts and lists too) replaced by None:
    what strict JSON can hold."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [finite(v) for v in value]
    return value


def _median(parts: list[np.ndarray]) -> float:
    e = np.concatenate(parts) if parts else np.zeros((0, 2))
    return float(np.median(np.linalg.norm(e, axis=1))) if len(e) else float("nan")


def _rms(parts: list[np.ndarray]) -> float:
    if not parts:
        return float("nan")
    e = np.concatenate(parts)
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if len(e) else float("nan")


def run_tracking_bench(
    n_poses: int,
    *,
    seed: int = 0,
    binning: float = 1.0,
    quick: bool = False,
    workers: int = 1,
    flag: FlagModel | None = None,
    failure_dir: str | os.PathLike | None = None,
    progress: Callable[[int, int], None] | None = None,
    checkpoint: str | os.PathLike | None = None,
    renders: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Render ``n_poses`` random acquisitions of the probe and score detection and tracking.

    Parameters
    ----------
    n_poses : int
        Acquisitions (stereo pairs with the probe); as many clutter-only pairs again are
        searched for false positives.
    seed : int
        Poses, rooms and noise follow from it.
    binning : float
        Render with the paper rig binned by this factor (1: 1600 x 1200).
    quick : bool
        :data:`probescan.sim.flag_probe.QUICK` realism instead of
        :data:`~probescan.sim.flag_probe.REALISTIC`.
    workers : int
        Processes rendering rooms in parallel (one room, :data:`POSES_PER_ROOM` poses, per
        task).
    flag : FlagModel, optional
        Default the nominal flag.
    failure_dir : path, optional
        Where to save the images of acquisitions that went wrong (a wrong id, or no
        common face where the truth has one).
    progress : callable, optional
        Called with (poses done, poses) after each room.
    checkpoint : path, optional
        After each room, write the figures of the rooms done so far there (JSON, with
        ``"partial": true`` until the end): a long campaign cut short still has its
        figures, over the poses it rendered.
    renders : path, optional
        Keep every render there (:class:`~probescan.app.campaign_renders.CampaignRenders`)
        and take the ones already there instead of rendering them again: the same
        campaign scored again after a change to the detector costs no rendering.

    Returns
    -------
    dict
        The campaign's figures (see docs/benchmarks.md), JSON-ready.
    """
    if n_poses < 1:
        raise InputError("--poses", f"must be at least 1, got {n_poses}")
    flag = flag or nominal_flag()
    realism = flag_probe.QUICK if quick else flag_probe.REALISTIC
    sim_rig = paper_rig(binning=binning)
    poses = flag_probe.probe_poses(sim_rig, flag, n_poses, seed=seed)
    n_rooms = max(1, -(-n_poses // POSES_PER_ROOM))
    room_seeds = [1000 * seed + r for r in range(n_rooms)]
    if failure_dir is not None:
        Path(failure_dir).mkdir(parents=True, exist_ok=True)
    kept = None
    if renders is not None:
        flag_json = json.dumps(flag_to_dict(flag), sort_keys=True).encode()
        kept = CampaignRenders(
            renders,
            {
                "poses": n_poses,
                "seed": seed,
                "binning": binning,
                "realism": "quick" if quick else "realistic",
                "flag": hashlib.sha256(flag_json).hexdigest()[:16],
            },
        )
    tasks = []
    for r in range(n_rooms):
        idx = list(range(r, n_poses, n_rooms))
        jobs = [(i, poses[i], 7919 * seed + i) for i in idx]
        n_clutter = len(idx)
        tasks.append(
            (
                binning,
                realism,
                room_seeds[r],
                jobs,
                n_clutter,
                flag_to_dict(flag),
                True,
                None if failure_dir is None else str(failure_dir),
                workers == 1,  # the two cameras in threads when one process renders
                kept,
                r < TIMED_PAIRS,
            )
        )
    meta = {
        "seed": seed,
        "binning": binning,
        "realism": "quick" if quick else "realistic",
        "rooms": n_rooms,
    }
    results: list = []

    def room_done(res) -> None:
        results.append(res)
        done = sum(len(r.scores) for r in results)
        if progress:
            progress(done, n_poses)
        if checkpoint is not None:
            summary = _summarise(results, meta)
            summary["partial"] = done < n_poses
            write_text_atomic(checkpoint, json.dumps(finite(summary), indent=2) + "\n")

    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for future in as_completed([pool.submit(_room_task, t) for t in tasks]):
                room_done(future.result())
    else:
        for task in tasks:
            room_done(_room_task(task))
    summary = _summarise(results, meta)
    pairs = [r.timed_pair for r in results if r.timed_pair is not None]
    return {**summary, **_time_live_detector(pairs, sim_rig, flag)}


def _time_live_detector(
    pairs: list[tuple[np.ndarray, np.ndarray]], sim_rig: SimRig, flag: FlagModel
) -> dict[str, Any]:
    """Detection of both images and the tracking as the live probing loop runs them
    (:class:`~probescan.flag.stereo.StereoDetector`), timed here once the rendering is
    over: wall clock, the least of :data:`TIMED_REPEATS` runs per pair."""
    times = []
    with StereoDetector(flag) as detector:
        for left, right in pairs:
            best = np.inf
            for _ in range(TIMED_REPEATS):
                t = time.perf_counter()
                try:
                    track_flag_details(*detector.detect(left, right), sim_rig.stereo, flag)
                except EstimationError:
                    pass  # no common face: the pair still cost its detection
                best = min(best, time.perf_counter() - t)
            times.append(1000.0 * best)
        parallel = detector.parallel
    return {
        "ms_per_stereo_pair": float(np.mean(times)) if times else float("nan"),
        "ms_per_stereo_pair_p95": float(np.percentile(times, 95)) if times else float("nan"),
        "timed_pairs": len(times),
        "stereo_detector": "two processes" if parallel else "one process",
    }


def _summarise(results: list, meta: dict[str, Any]) -> dict[str, Any]:
    """The campaign's figures over the rooms in ``results``."""
    scores = sorted((s for res in results for s in res.scores), key=lambda s: s.index)
    false_pos = [c for res in results for c in res.false_positives]
    sb_times = [t for res in results for t in res.sb_ms]
    detected = sum(s.detected for s in scores)
    accepted = sum(s.accepted for s in scores)
    usable = [s for s in scores if s.usable]
    corner = _rms([e for s in scores for e in s.corner_err])
    subpix = _rms([e for s in scores for e in s.subpix_err])
    sb = _rms([e for s in scores for e in s.sb_err])
    corner_all = (
        np.concatenate([e for s in scores for e in s.corner_err])
        if any(s.corner_err for s in scores)
        else np.zeros((0, 2))
    )
    failures = [
        {
            "pose": s.index,
            "usable": s.usable,
            "visible_faces": list(s.visible_faces),
            "wrong": s.wrong_notes,
            "note": s.note,
        }
        for s in scores
        if s.wrong or (s.usable_by_truth and not s.usable)
    ]
    n_poses = len(scores)
    findable = sum(s.findable for s in scores)
    pressed = [s for s in scores if s.press != "failed"]
    accepted_err = [s.press_err_mm for s in scores if s.press == "ok"]
    d2 = [s.press_d2 for s in pressed]
    return {
        "poses": n_poses,
        **meta,
        "rooms_done": len(results),
        "usable_rate": len(usable) / n_poses,
        "usable_by_truth_rate": sum(s.usable_by_truth for s in scores) / n_poses,
        "good_grid_rate": accepted / detected if detected else float("nan"),
        "faces_detected": detected,
        "faces_accepted": accepted,
        "wrong_id": sum(s.wrong for s in scores),
        "hidden_corners_reported": sum(s.hidden_reported for s in scores),
        "false_positive_faces": int(sum(false_pos)),
        "false_positive_frames": len(false_pos),
        "corner_rms_px": corner,
        "corner_median_px": float(np.median(np.linalg.norm(corner_all, axis=1)))
        if len(corner_all)
        else float("nan"),
        "corner_p99_px": float(np.percentile(np.linalg.norm(corner_all, axis=1), 99))
        if len(corner_all)
        else float("nan"),
        "corners_scored": int(len(corner_all)),
        "opencv_cornersubpix_rms_px": subpix,
        "opencv_cornersubpix_median_px": _median([e for s in scores for e in s.subpix_err]),
        "opencv_sb_rms_px": sb,
        "opencv_sb_median_px": _median([e for s in scores for e in s.sb_err]),
        "opencv_sb_found_rate": (
            sum(s.sb_found for s in scores) / sum(s.sb_tried for s in scores)
            if sum(s.sb_tried for s in scores)
            else float("nan")
        ),
        "pose_rms_mm": float(np.sqrt(np.mean([s.pose_err_mm**2 for s in usable])))
        if usable
        else float("nan"),
        "pose_rms_deg": float(np.sqrt(np.mean([s.pose_err_deg**2 for s in usable])))
        if usable
        else float("nan"),
        "tip_rms_mm": float(np.sqrt(np.mean([s.tip_err_mm**2 for s in usable])))
        if usable
        else float("nan"),
        "ms_per_stereo_pair_in_worker": float(np.mean([s.ms for s in scores])),
        "cpu_ms_per_stereo_pair_in_worker": float(np.mean([s.cpu_ms for s in scores])),
        "opencv_sb_ms_per_image": float(np.mean(sb_times)) if sb_times else float("nan"),
        "face_recall": sum(s.found for s in scores) / findable if findable else float("nan"),
        "faces_findable": findable,
        "face_misses": {c: sum(s.misses.get(c, 0) for s in scores) for c in CAUSES},
        "presses_measured": len(pressed),
        "refused_rate": (
            sum(s.press == "rejected" for s in pressed) / len(pressed) if pressed else float("nan")
        ),
        "tip_error_rms_mm": float(np.sqrt(np.mean(np.square(accepted_err))))
        if accepted_err
        else float("nan"),
        "tip_error_p99_mm": float(np.percentile(accepted_err, 99))
        if accepted_err
        else float("nan"),
        "tip_error_max_mm": float(np.max(accepted_err)) if accepted_err else float("nan"),
        "tip_mahalanobis_p95": float(np.percentile(d2, 95)) if d2 else float("nan"),
        "tip_mahalanobis_mean": float(np.mean(d2)) if d2 else float("nan"),
        "refusals": [
            {"pose": s.index, "reason": s.press_note, "tip_error_mm": s.press_err_mm}
            for s in scores
            if s.press == "rejected"
        ],
        "render_s_per_pair": float(np.mean([s.render_s for s in scores])),
        "room_render_s": float(np.mean([res.room_s for res in results])),
        "failures": failures,
    }
