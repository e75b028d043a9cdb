"""The paper's case study (§4) end to end on the virtual rig, after the rig's calibration.

Every step consumes rendered images (sensor noise, blur, distortion) through the code a
user runs on real ones, with the rig *as calibrated* from board views (not the true one):

1. scan: the blade on its fixture (:mod:`probescan.sim.case_study`) scanned with our
   sequence, decoded and reconstructed (``cloud.ply``);
2. tip calibration, the paper's §3.2: for each of the 7 faces the probe is fixed with the
   face towards the rig; a stereo pair of the flag gives the face's pose (detected,
   matched, fitted); a reference plate touching the tip is scanned in three orientations.
   Each scan reads out only a region of interest of both cameras around the tip (where
   the tracked flag and the probe's drawing put it): 56 mm across, more than the fit's
   20 mm radius needs. The planes meet in the tip (``probe.json``);
3. probing: 27 points on the blade's face the scanner sees and 32 on the fixture's
   undercut, each a stereo pair of the probe in the hand with its tip on the point,
   detected, tracked and measured with its covariance;
4. inspection: the seen points against local fits of the scanned cloud; every point
   against the true surface after a best fit of the true part to the scan (the scan's
   world is the calibrated left camera, which differs from the true one by a small
   rigid motion); ``probe_points.csv`` and ``report.html``.

An acquisition that fails (no face in both cameras, a face never calibrated, limits not
met) is reported with its reason and the run goes on.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from probescan.app.scan import scanner_sequence
from probescan.camera.model import Camera, StereoRig
from probescan.devices.case_study import CaseStudyBench
from probescan.errors import EstimationError, InputError, ProbescanError
from probescan.flag.detect import detect_faces
from probescan.flag.model import FlagModel, nominal_flag
from probescan.geometry.transform import RigidTransform
from probescan.inspection.probed import MeshIndex, align_mesh, inspect_points
from probescan.inspection.report import render_report
from probescan.io.ply import write_ply
from probescan.io.points_csv import write_probe_points
from probescan.io.probe import write_probe_calibration
from probescan.io.report import write_report
from probescan.probe.measure import TipMeasurement, measure_tip_from_detections
from probescan.probe.pose import estimate_static_pose, match_detections
from probescan.probe.tip_calibration import (
    ProbeCalibration,
    calibrate_face_three_planes,
    calibrate_probe,
)
from probescan.structured_light.decode import decode
from probescan.structured_light.patterns import render_patterns
from probescan.structured_light.reconstruct import reconstruct

Progress = Callable[[str, int, int], None]

PAPER = {
    "mean_distance_mm": 0.2,
    "std_distance_mm": 0.114,
    "faces_found_pct": 100.0,
    "good_grids_pct": 93.0,
    "n_visible": 27,
    "n_hidden": 32,
}
"""The paper's figures (§3.1 and §4)."""

TARGETS = {"mean_abs_distance_mm": 0.05, "std_distance_mm": 0.03, "hidden_error_rms_mm": 0.05}
"""The case study's targets with the default realistic noise."""

ROI_RADIUS_MM = 28.0
"""Half-size of the region of interest read out around the tip in a plane scan."""



@dataclass(frozen=True)
class CaseStudyConfig:
    """What the case study renders.

    Parameters
    ----------
    n_visible, n_hidden : int
        Points probed on the seen blade and on the undercut.
    seed : int
    noise_scale : float
        Scales the sensor noise of every render (1 realistic).
    scan_binning : float
        Binning of the blade scan's cameras (1: full 1600x1200).
    realism : str
        Of the hand-held acquisitions' renders: ``realistic`` (2x2 rays a pixel, 6x6 on
        edges, tremor blur) or ``quick`` (1 ray, 3x3 on edges, no tremor blur).
    static_realism : str
        Of the clamped probe's views in the tip calibration: ``static`` (no hand, no
        tremor, 2x2 / 6x6 rays) or ``static-quick`` (1 ray, 3x3 on edges).
    plate_binning : float
        Binning of the cameras in the plate scans of the tip calibration.
    retries : int
        An acquisition that fails or is refused is taken again with the probe held
        another way until it is accepted, at most this many times (the operator's live
        feedback: one flag face in both cameras gives a tip std above the limit, a pose
        showing two faces is accepted); what is still refused after them is reported.
    clutter : bool
        Put the probing in a cluttered room (posters, decoys on the wall, tools).
    workers : int
        Threads rendering acquisitions at once.
    """

    n_visible: int = 27
    n_hidden: int = 32
    seed: int = 0
    noise_scale: float = 1.0
    scan_binning: float = 1.0
    realism: str = "realistic"
    clutter: bool = True
    static_realism: str = "static"
    plate_binning: float = 1.0
    retries: int = 6
    workers: int = max(1, min(2, os.cpu_count() or 1))


QUICK_CASE = CaseStudyConfig(
    n_hidden=16,
    scan_binning=2.0,
    realism="quick",
    clutter=False,
    static_realism="static-quick",
    plate_binning=2.0,
)
"""The quick pass: all 27 points on the seen blade (spread over it by farthest-point
sampling, whose first picks lie on the rim: fewer would be mostly rim points, where the
scan comparison extrapolates) and half the undercut's (16), the blade and the tip
calibration's plates scanned at 800x600, cheaper sub-pixel sampling in every flag view
and no tremor blur, a room without clutter; every face calibrated."""


@dataclass(frozen=True, eq=False)
class CaseStudyResult:
    """Figures and per-point records of the case study.

    Parameters
    ----------
    metrics : dict
        Flat figures, units in the key names.
    points : list of dict
        One per target: ``index``, ``hidden``, ``status``, ``faces``, ``std_mm``,
        ``distance_scan_mm``, ``error_true_mm`` (to the true surface), ``error_3d_mm``
        (to the true contact point).
    faces : list of dict
        One per flag face: tip calibration figures or the failure.
    timings_s : dict
    """

    metrics: dict[str, Any]
    points: list[dict[str, Any]]
    faces: list[dict[str, Any]]
    timings_s: dict[str, float] = field(default_factory=dict)


def _tick(progress: Progress | None, step: str, done: int, total: int) -> None:
    if progress is not None:
        progress(step, done, total)


def _reconstruct(rig: StereoRig, left, right, sequence):
    """Decode and reconstruct: the cloud (N, 3) in the rig's world, and the reconstruction."""
    maps = [decode(im, sequence) for im in (left, right)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = reconstruct(maps[0], maps[1], rig)
    return rec.cloud.p, rec


def _sequence(bench: CaseStudyBench, binning: float):
    return scanner_sequence(*bench.sequence_geometry(binning))


def _roi(camera: Camera, T_world_cam: RigidTransform, p_world: np.ndarray, radius: float):
    """Pixel window (x0, y0, x1, y1) of a ball of ``radius`` around a point."""
    d = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3, indexing="ij")).reshape(3, -1).T * radius
    q = camera.project(T_world_cam.inverse().apply(p_world + d))
    w, h = camera.image_size
    lo = np.clip(np.floor(q.min(axis=0)) - 4, 0, [w - 1, h - 1]).astype(int)
    hi = np.clip(np.ceil(q.max(axis=0)) + 5, 1, [w, h]).astype(int)
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def _flag_pose(bench: CaseStudyBench, rig, flag, k: int):
    """The clamped probe's stereo pair (taken before the plate is put against the tip),
    detected: the face's pose and the cameras' regions of interest around the tip; (None,
    None, reason) when the face is not seen in both cameras."""
    face_id = bench.tip_faces[k]
    left, right = bench.clamped_pair(k)
    dl, dr = detect_faces(left, flag), detect_faces(right, flag)
    obs = [o for o in match_detections(dl, dr) if o.face_id == face_id]
    if not obs:
        return (
            None,
            None,
            (
                f"face {face_id} not found in both cameras (left: faces "
                f"{sorted(d.face_id for d in dl if d.accepted)}, right: faces "
                f"{sorted(d.face_id for d in dr if d.accepted)})"
            ),
        )
    est = estimate_static_pose([obs], rig, flag)
    # where the probe's drawing puts the tip: the centre of the regions of interest
    return est, est.T.apply(bench.p_tip_flag), ""


def _rois(rig: StereoRig, p_world: np.ndarray) -> tuple:
    """Both cameras' regions of interest around a point (:data:`ROI_RADIUS_MM`)."""
    cams = (rig.left, rig.right)
    T_cams = (RigidTransform.identity("world", "cam_left"), rig.T_right_left.inverse())
    return tuple(_roi(c, T, p_world, ROI_RADIUS_MM) for c, T in zip(cams, T_cams, strict=True))


def calibrate_tip(
    bench: CaseStudyBench,
    rig: StereoRig,
    flag: FlagModel,
    config: CaseStudyConfig,
    *,
    progress: Progress | None = None,
) -> tuple[ProbeCalibration, list[dict[str, Any]]]:
    """All faces' three-plane tip calibrations (faces that fail are reported, not fatal).

    The flag pairs of all faces are taken first, then the plane scans (the renderer
    caches each camera's rays; the regions of interest are cameras of their own).

    Raises
    ------
    EstimationError
        No face could be calibrated.
    """
    faces_ids = bench.tip_faces
    b = config.plate_binning
    rig_plate = rig.binned(b)
    sequence = _sequence(bench, b)
    patterns = render_patterns(sequence)
    n = len(faces_ids)
    done = [0]

    def pose_of(k: int):
        r = _flag_pose(bench, rig, flag, k)
        done[0] += 1
        _tick(progress, "tip calibration: the clamped probe's flag", done[0], n)
        return r

    with ThreadPoolExecutor(max_workers=config.workers) as pool:
        poses = list(pool.map(pose_of, range(n)))
    jobs = [(k, i) for k in range(n) if poses[k][0] is not None for i in range(3)]
    done[0] = 0

    def scan_of(job):
        k, i = job
        windows = _rois(rig_plate, poses[k][1])
        left, right = bench.plate_images(k, i, patterns, windows, binning=b)
        p, _ = _reconstruct(rig_plate.cropped(windows), left, right, sequence)
        done[0] += 1
        _tick(progress, "tip calibration: scanning the plate", done[0], len(jobs))
        return p

    with ThreadPoolExecutor(max_workers=config.workers) as pool:
        clouds = dict(zip(jobs, pool.map(scan_of, jobs), strict=True))
    faces, infos = [], []
    for k, face_id in enumerate(faces_ids):
        est, guess, reason = poses[k]
        info: dict[str, Any] = {"face": face_id}
        infos.append(info)
        if est is None:
            info["error"] = reason
            continue
        planes = [clouds[(k, i)] for i in range(3)]
        info["plane_points"] = [len(c) for c in planes]
        info["roi_px"] = [list(w) for w in _rois(rig_plate, guess)]
        try:
            cal = calibrate_face_three_planes(planes, est, face_id=face_id, flag=flag)
        except ProbescanError as exc:
            info["error"] = str(exc)
            continue
        faces.append(cal)
        info.update(
            rms_mm=cal.rms_mm,
            std_mm=cal.std_mm,
            angle_deg=cal.angle_deg,
            tip_error_mm=float(np.linalg.norm(cal.p_tip_flag - bench.p_tip_flag)),
            plane_rms_mm=[pl.rms_mm for pl in cal.planes],
        )
    if not faces:
        reasons = "; ".join(info.get("error", "") for info in infos)
        raise EstimationError(f"no face of the flag could be calibrated: {reasons}")
    return calibrate_probe(faces, flag), infos


def measure_pair(
    left: np.ndarray, right: np.ndarray, rig: StereoRig, flag: FlagModel, cal: ProbeCalibration
) -> tuple[TipMeasurement | None, str, list[int], list[int], tuple[int, int]]:
    """Detect and measure one acquisition: (measurement or None, status, faces accepted
    left, right, (grids found, good))."""
    dl, dr = detect_faces(left, flag), detect_faces(right, flag)
    grids = (len(dl) + len(dr), sum(d.accepted for d in dl) + sum(d.accepted for d in dr))
    ids_l = sorted(d.face_id for d in dl if d.accepted)
    ids_r = sorted(d.face_id for d in dr if d.accepted)
    try:
        m = measure_tip_from_detections(dl, dr, rig, flag, cal)
    except ProbescanError as exc:
        return None, str(exc), ids_l, ids_r, grids
    return m, ("ok" if m.accepted else f"rejected: {m.reason}"), ids_l, ids_r, grids


def take_until_accepted(
    plan: list,
    take: Callable[[Any], tuple],
    hold_again: Callable[[Any, int], Any],
    renumbered: Callable[[Any, int], Any],
    *,
    retries: int,
    workers: int = 1,
) -> tuple[list, list[tuple], list[int], list[list[str]]]:
    """Take every target's acquisition, then take each failed or refused one again with
    the probe held another way until it is accepted, at most ``retries`` times (the
    operator on the live feedback; the limits are not loosened).

    Parameters
    ----------
    plan : list of Target
    take : callable
        ``take(target)``: the result of :func:`measure_pair` for one acquisition.
    hold_again : callable
        ``hold_again(target, index)``: the same point held another way, numbered
        ``index`` (a retake's renders are seeded by it).
    renumbered : callable
        ``renumbered(target, index)``: the target numbered ``index`` again.
    retries : int
        Retakes allowed per target (0: none).
    workers : int
        Acquisitions taken at once.

    Returns
    -------
    plan : list of Target
        The targets as last held, numbered as planned.
    measured : list of tuple
        The last result of each.
    tries : list of int
        Acquisitions taken of each (1: no retake).
    failures : list of list of str
        The statuses of each target's refused takes, in order.
    """
    plan = list(plan)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        measured = list(pool.map(take, plan))
    tries = [1] * len(plan)
    failures: list[list[str]] = [[] for _ in plan]
    for _round in range(retries):
        again = [i for i, r in enumerate(measured) if r[0] is None or not r[0].accepted]
        if not again:
            break
        for i in again:
            failures[i].append(measured[i][1])
            plan[i] = hold_again(plan[i], plan[i].index + 1000 * tries[i])
            tries[i] += 1
        with ThreadPoolExecutor(max_workers=workers) as pool:
            for i, r in zip(again, pool.map(take, [plan[i] for i in again]), strict=True):
                measured[i] = r
        plan = [renumbered(p, p.index % 1000) for p in plan]
    return plan, measured, tries, failures


def run_case_study(
    out_dir: str | os.PathLike,
    rig: StereoRig,
    config: CaseStudyConfig = CaseStudyConfig(),
    *,
    flag: FlagModel | None = None,
    progress: Progress | None = None,
) -> CaseStudyResult:
    """Scan, calibrate the tip, probe and inspect; write cloud.ply, probe.json,
    probe_points.csv and report.html into ``out_dir``.

    Parameters
    ----------
    out_dir : path
    rig : StereoRig
        The calibrated rig (full-size cameras), as the board calibration gave it.
    config : CaseStudyConfig
    flag : FlagModel, optional
        Default the nominal flag (the one the virtual probe carries).
    progress : callable, optional

    Returns
    -------
    CaseStudyResult

    Raises
    ------
    EstimationError
        The scan gives no cloud or no face can be calibrated.
    InputError
        ``out_dir`` cannot be written.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(str(out), f"cannot write the output folder ({exc.strerror})") from None
    flag = flag or nominal_flag()
    bench = CaseStudyBench(flag, seed=config.seed, noise_scale=config.noise_scale,
                           realism=config.realism, static_realism=config.static_realism,
                           clutter=config.clutter)  # fmt: skip
    timings: dict[str, float] = {}
    metrics: dict[str, Any] = {}
    # The probing plan and its room depend on the true scene alone: made in the
    # background while the scan and the tip calibration render (the same plan either way).
    planned = bench.plan_later(config.n_visible, config.n_hidden)

    # 1. the blade scan
    t0 = time.perf_counter()
    _tick(progress, "scanning the blade", 0, 1)
    b = config.scan_binning
    rig_scan = rig.binned(b)
    sequence = _sequence(bench, b)
    left, right = bench.scan_images(render_patterns(sequence), binning=b,
                                    seed=config.seed * 7919 + 1)  # fmt: skip
    cloud, rec = _reconstruct(rig_scan, left, right, sequence)
    del left, right
    if len(cloud) == 0:
        raise EstimationError("the blade scan gave no point")
    write_ply(out / "cloud.ply", rec.cloud, comments=("probescan demo: blade on its fixture",))
    _tick(progress, "scanning the blade", 1, 1)
    timings["scan"] = time.perf_counter() - t0
    metrics["scan_points"] = int(len(cloud))
    metrics["scan_image_size"] = list(rig_scan.left.image_size)

    # the true part in the calibrated world: a best fit of its mesh to the scan
    t0 = time.perf_counter()
    mesh = MeshIndex(bench.part_mesh)
    alignment = align_mesh(mesh, cloud, max_points=5000, max_iterations=30, rng=config.seed)
    T_true_world = alignment.T_world_mesh.inverse()
    sample = cloud[np.linspace(0, len(cloud) - 1, min(len(cloud), 5000)).astype(int)]
    d_scan = bench.distance_mm(T_true_world.apply(sample))
    metrics["scan_to_truth_mean_mm"] = float(np.mean(d_scan))
    metrics["scan_to_truth_std_mm"] = float(np.std(d_scan))
    metrics["scan_alignment_rms_mm"] = alignment.rms_mm
    timings["align"] = time.perf_counter() - t0

    # 2. tip calibration
    t0 = time.perf_counter()
    cal, faces = calibrate_tip(bench, rig, flag, config, progress=progress)
    write_probe_calibration(out / "probe.json", cal)
    timings["tip_calibration"] = time.perf_counter() - t0
    metrics["faces_calibrated"] = list(cal.face_ids)
    metrics["tip_calibration_rms_mm"] = cal.rms_mm
    tip_err = [f["tip_error_mm"] for f in faces if "tip_error_mm" in f]
    metrics["tip_calibration_error_rms_mm"] = float(np.sqrt(np.mean(np.square(tip_err))))
    metrics["tip_calibration_std_mm"] = float(max(f.std_mm for f in cal.faces))

    # 3. probing
    t0 = time.perf_counter()
    _tick(progress, "planning the probing", 0, 1)
    plan = planned.result()
    _tick(progress, "planning the probing", 1, 1)
    timings["plan_and_room"] = time.perf_counter() - t0  # the wait for it, if any
    t0 = time.perf_counter()
    done = [0]

    def one(target):
        r = measure_pair(*bench.acquisition(target), rig, flag, cal)
        done[0] += 1
        retaken = done[0] - len(plan)
        step = f"probing {len(plan)} points" + (f", {retaken} retaken" if retaken > 0 else "")
        _tick(progress, step, min(done[0], len(plan)), len(plan))
        return r

    rng = np.random.default_rng(config.seed + 313)
    plan, measured, tries, failures = take_until_accepted(
        plan, one, lambda target, index: bench.hold_again(target, rng, index),
        bench.renumbered, retries=config.retries, workers=config.workers,
    )  # fmt: skip
    timings["probing"] = time.perf_counter() - t0

    # 4. inspection
    t0 = time.perf_counter()
    ok = [i for i, (m, *_rest) in enumerate(measured) if m is not None and m.accepted]
    points: list[dict[str, Any]] = []
    for target, (m, status, ids_l, ids_r, _g) in zip(plan, measured, strict=True):
        points.append(
            {
                "index": target.index + 1,
                "hidden": target.hidden,
                "status": status,
                "faces_left": ids_l,
                "faces_right": ids_r,
                "faces": list(m.face_ids) if m is not None else [],
                "std_mm": m.std_mm if m is not None else None,
                "tries": tries[target.index],
                "earlier_failures": failures[target.index],
            }
        )
    inspection = None
    if ok:
        p_meas = np.stack([measured[i][0].p_world for i in ok])
        inspection = inspect_points(
            p_meas,
            std_mm=[measured[i][0].std_mm for i in ok],
            face_ids=[measured[i][0].face_ids for i in ok],
            point_ids=[plan[i].index + 1 for i in ok],
            cloud_world=cloud,
            model="quadric",
            mesh=mesh,
            T_world_mesh=alignment,
        )
        err_true = bench.distance_mm(T_true_world.apply(p_meas))
        err_3d = np.linalg.norm(
            T_true_world.apply(p_meas) - np.stack([plan[i].p_world for i in ok]), axis=1
        )
        for j, i in enumerate(ok):
            pp = inspection.points[j]
            points[i].update(
                distance_scan_mm=pp.distance_scan_mm if not plan[i].hidden else None,
                scan_status=pp.status,
                error_true_mm=float(err_true[j]),
                error_3d_mm=float(err_3d[j]),
            )
        write_probe_points(out / "probe_points.csv", inspection.points)
    vis = [p for p in points if not p["hidden"] and p.get("distance_scan_mm") is not None]
    vis = [p for p in vis if np.isfinite(p["distance_scan_mm"])]
    hid = [p for p in points if p["hidden"] and "error_true_mm" in p]
    d_vis = np.array([p["distance_scan_mm"] for p in vis])
    e_hid = np.array([p["error_true_mm"] for p in hid])
    e_vis_true = np.array(
        [p["error_true_mm"] for p in points if not p["hidden"] and "error_true_mm" in p]
    )
    nan = float("nan")
    good = sum(g[1] for *_r, g in measured)
    found = sum(g[0] for *_r, g in measured)
    metrics.update(
        n_visible=len(vis),
        n_hidden=len(hid),
        n_visible_planned=config.n_visible,
        n_hidden_planned=config.n_hidden,
        n_failed=len(plan) - len(ok),
        n_retaken=sum(t > 1 for t in tries),
        n_retakes=sum(t - 1 for t in tries),
        max_tries=max(tries, default=0),
        mean_distance_mm=float(d_vis.mean()) if len(d_vis) else nan,
        std_distance_mm=float(d_vis.std(ddof=1)) if len(d_vis) > 1 else nan,
        max_abs_distance_mm=float(np.abs(d_vis).max()) if len(d_vis) else nan,
        visible_error_true_rms_mm=float(np.sqrt(np.mean(e_vis_true**2)))
        if len(e_vis_true)
        else nan,
        hidden_error_rms_mm=float(np.sqrt(np.mean(e_hid**2))) if len(e_hid) else nan,
        hidden_error_mean_mm=float(e_hid.mean()) if len(e_hid) else nan,
        hidden_error_max_abs_mm=float(np.abs(e_hid).max()) if len(e_hid) else nan,
        tip_3d_error_rms_mm=float(
            np.sqrt(np.mean([p["error_3d_mm"] ** 2 for p in points if "error_3d_mm" in p]))
        )
        if ok
        else nan,
        predicted_std_mean_mm=float(np.mean([p["std_mm"] for p in points if p["std_mm"]]))
        if ok
        else nan,
        acquisitions=len(plan),
        acquisitions_with_face_pct=100.0
        * sum(1 for p in points if set(p["faces_left"]) & set(p["faces_right"]))
        / len(plan),
        good_grids_pct=100.0 * good / found if found else nan,
        seed=config.seed,
        noise_scale=config.noise_scale,
    )
    if inspection is not None:
        info = {
            "rig": "virtual paper rig, calibrated from rendered board views",
            "probe": f"faces {', '.join(map(str, cal.face_ids))} calibrated by three planes",
            "points": f"{len(vis)} on the scanned blade, {len(hid)} on the undercut",
        }
        page = render_report(
            inspection, cloud_world=cloud, title="probescan demo: the propeller blade", info=info
        )
        write_report(out / "report.html", page)
    timings["inspect"] = time.perf_counter() - t0
    return CaseStudyResult(metrics, points, faces, timings)
