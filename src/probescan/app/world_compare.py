"""What a run of the commands on a virtual world gave, against the world's truth
(``probescan world compare``).

Only the virtual world knows the truth; each comparison reads what the commands wrote:

- ``--rig``: the calibration against the true rig (focal lengths, principal points,
  distortion, baseline, the relative rotation);
- ``--holdout DIR``: the held-out board pairs of ``calibrate-cameras --held-out``
  triangulated with the calibrated rig against the board's true corners (the real
  board's bow held) after one rigid alignment of all of them together (a calibration
  defines its own world, the calibrated left camera, which differs from the true one by
  a small rigid motion no measurement in it can see; one alignment for all views removes
  that and nothing else), and without it;
- ``--session DIR --scan cloud.ply``: each accepted probed point against the part's true
  surface and against the planned contact point, after a rigid fit of the true part to
  the scan (the same unseen motion); each press is matched to its plan point by the
  virtual operator's record of it (the acquisition's ``plan_point``), so the undercut's
  points are told from the seen ones; with ``--inspection`` (the
  ``inspection.json`` of ``probescan inspect --scan``) also the seen points' distances
  to the scan.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

import numpy as np

from probescan.app.held_out import triangulate_held_out
from probescan.app.point_stds import point_stds
from probescan.camera.model import Camera, StereoRig
from probescan.devices.virtual import VirtualWorld, world_runtime
from probescan.errors import EstimationError, InputError
from probescan.geometry.registration import register_rigid
from probescan.inspection.mesh_alignment import align_mesh
from probescan.inspection.mesh_distance import MeshIndex
from probescan.io.files import read_text
from probescan.io.ply import read_ply
from probescan.io.rig import read_rig
from probescan.session.journal import read_acquisitions, read_points

DIST_NAMES = ("k1", "k2", "p1", "p2", "k3")


def compare_world(
    world: str | os.PathLike,
    *,
    rig: str | os.PathLike | None = None,
    holdout: str | os.PathLike | None = None,
    session: str | os.PathLike | None = None,
    scan: str | os.PathLike | None = None,
    inspection: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """The comparisons asked for (module docstring), as one JSON-ready dict with the
    sections ``rig``, ``holdout``, ``points`` (NaN figures as None).

    Raises
    ------
    InputError
        A missing or malformed file, nothing to compare, ``--holdout`` without ``--rig``,
        ``--session`` without ``--scan`` (or the reverse), a session of another plan.
    EstimationError
        No held-out pair with the board found; the true part does not fit the scan.
    """
    if holdout is not None and rig is None:
        raise InputError("--holdout", "the held-out pairs are triangulated with --rig")
    if (session is None) != (scan is None):
        raise InputError("--session", "the probed points are compared with --session and "
                         "--scan together (the scan places the true part)")  # fmt: skip
    if rig is None and session is None:
        raise InputError(str(world), "nothing to compare: give --rig (and --holdout) and/or "
                         "--session with --scan")  # fmt: skip
    if inspection is not None and session is None:
        raise InputError("--inspection", "needs --session and --scan")
    truth = world_runtime(str(world))
    out: dict[str, Any] = {"world": str(world)}
    if rig is not None:
        rig_file = read_rig(rig)
        out["rig"] = rig_errors(rig_file.rig, truth.true_rig, rig_file.metadata)
        if holdout is not None:
            out["holdout"] = _holdout(rig_file.rig, holdout, truth)
    if session is not None:
        out["points"] = _points(session, scan, inspection, truth)
    return _finite(out)


def rig_errors(est: StereoRig, true: StereoRig, metadata: dict | None = None) -> dict[str, Any]:
    """A calibrated rig against the true one: ``focal_error_pct_{left,right}`` (the
    larger of fx's and fy's relative errors, %), ``principal_point_error_px_*``,
    ``baseline_true_mm``, ``baseline_mm``, ``baseline_error_mm``, ``rotation_error_deg``
    (of ``T_right_left``) and ``intrinsics`` (per camera and parameter: ``true``,
    ``estimated``, ``error``, and ``std`` from the calibration report in ``metadata``)."""
    out: dict[str, Any] = {}
    report = (metadata or {}).get("calibration") or {}
    table = []
    for side in ("left", "right"):
        e: Camera = getattr(est, side)
        t: Camera = getattr(true, side)
        out[f"focal_error_pct_{side}"] = 100.0 * max(abs(e.fx / t.fx - 1), abs(e.fy / t.fy - 1))
        out[f"principal_point_error_px_{side}"] = float(np.hypot(e.cx - t.cx, e.cy - t.cy))
        std = (report.get(side) or {}).get("intrinsics_std") or {}
        values_e = {"fx": e.fx, "fy": e.fy, "cx": e.cx, "cy": e.cy}
        values_t = {"fx": t.fx, "fy": t.fy, "cx": t.cx, "cy": t.cy}
        for i, name in enumerate(DIST_NAMES):
            values_e[name] = float(e.dist[i]) if i < e.dist.size else 0.0
            values_t[name] = float(t.dist[i]) if i < t.dist.size else 0.0
        for name, value in values_e.items():
            table.append({"camera": side, "name": name, "true": float(values_t[name]),
                          "estimated": float(value), "error": float(value - values_t[name]),
                          "std": std.get(name)})  # fmt: skip
    out["baseline_true_mm"] = true.baseline_mm
    out["baseline_mm"] = est.baseline_mm
    out["baseline_error_mm"] = est.baseline_mm - true.baseline_mm
    angle_rad, _ = est.T_right_left.distance_to(true.T_right_left)
    out["rotation_error_deg"] = float(np.degrees(angle_rad))
    out["intrinsics"] = table
    return out


def _holdout(rig: StereoRig, folder, truth: VirtualWorld) -> dict[str, Any]:
    views, n = triangulate_held_out(rig, folder, truth.board_spec)
    if not views:
        raise EstimationError(f"{folder}: the board was found in no held-out pair")
    n_poses = len(truth.world.board_poses)
    T_left_world = truth.T_world_left.inverse()
    p_est, p_true = [], []
    for v in views:
        if v.press >= n_poses:
            raise InputError(str(folder), f"press {v.press} is not one of the world's "
                             f"{n_poses} board poses")  # fmt: skip
        p_est.append(v.p_world)
        p_true.append(T_left_world.apply(truth.board_corners(v.press)[v.corner_ids]))
    est, tru = np.concatenate(p_est), np.concatenate(p_true)
    aligned = register_rigid(est, tru, src="world", dst="world_true")
    reproj = np.concatenate([v.reprojection_px for v in views])
    return {
        "n_views": n,
        "n_views_found": len(views),
        "n_corners": int(len(est)),
        "rms_mm": aligned.rms_mm,
        "max_mm": float(aligned.residuals_mm.max()),
        "absolute_rms_mm": float(np.sqrt(np.mean(np.sum((est - tru) ** 2, axis=1)))),
        "board_shape_rms_mm": float(np.sqrt(np.mean([v.shape_rms_mm**2 for v in views]))),
        "reprojection_rms_px": float(np.sqrt(np.mean(reproj**2))),
    }


def _points(session, scan, inspection, truth: VirtualWorld) -> dict[str, Any]:
    plan = truth.world.plan
    if not plan:
        raise InputError("world", "the world has no probing plan to compare the points with")
    cloud = read_ply(scan).p
    T_init = truth.T_world_left.inverse().relabel("world", "mesh")
    try:
        fit = align_mesh(MeshIndex(truth.part_mesh), cloud, T_init=T_init, max_points=5000,
                         max_iterations=30, rng=truth.world.seed)  # fmt: skip
    except EstimationError as exc:
        raise EstimationError(f"{scan}: the true part does not fit the scan ({exc})") from None
    T_true_world = fit.T_world_mesh.inverse()
    by_acquisition = {p.acquisition_id: p for p in read_points(session)}
    rows = []
    for a in read_acquisitions(session):
        point = by_acquisition.get(a.id)
        if a.kind != "probe" or a.meta.get("measurement_status") != "ok" or point is None:
            continue
        k = a.meta.get("plan_point")
        if not isinstance(k, int) or not 0 <= k < len(plan) or plan[k].p_contact is None:
            raise InputError(str(session), f"acquisition {a.id} names no contact point of the "
                             "world's plan (plan_point): a session of another world?")  # fmt: skip
        target = plan[k]
        p = T_true_world.apply(np.asarray(point.p_mm, float)[None])[0]
        rows.append({
            "point_id": point.id, "plan_point": k + 1, "take": int(a.meta.get("take", 0)) + 1,
            "hidden": target.hidden, "feature": getattr(target, "feature", None),
            **point_stds(point.meta),
            "error_true_mm": float(truth.distance_mm(p[None])[0]),
            "error_3d_mm": float(np.linalg.norm(p - target.p_contact)),
        })  # fmt: skip
    # the case study's figures: the blade's seen points and the undercut's (not the features')
    seen = [r for r in rows if not r["hidden"] and r["feature"] is None]
    hidden = [r for r in rows if r["hidden"] and r["feature"] is None]
    e_seen = np.array([r["error_true_mm"] for r in seen])
    e_hid = np.array([r["error_true_mm"] for r in hidden])
    e_3d = np.array([r["error_3d_mm"] for r in seen + hidden])
    def mean_of(key: str) -> float:
        v = [r[key] for r in seen + hidden if r[key] is not None]
        return float(np.mean(v)) if v else math.nan

    case = [p for p in plan if getattr(p, "feature", None) is None and p.p_contact is not None]
    out = {
        "n_planned_visible": sum(not p.hidden for p in case),
        "n_planned_hidden": sum(p.hidden for p in case),
        "n_accepted_visible": len(seen),
        "n_hidden": len(hidden),
        "visible_error_true_rms_mm": _rms(e_seen),
        "hidden_error_rms_mm": _rms(e_hid),
        "hidden_error_mean_mm": float(e_hid.mean()) if len(e_hid) else math.nan,
        "hidden_error_max_abs_mm": float(np.abs(e_hid).max()) if len(e_hid) else math.nan,
        "tip_3d_error_rms_mm": _rms(e_3d),
        "predicted_std_mean_mm": mean_of("std_mm"),
        "predicted_std_press_mean_mm": mean_of("std_press_mm"),
        "predicted_std_rig_mean_mm": mean_of("std_rig_mm"),
        "alignment_rms_mm": fit.rms_mm,
        "points": rows,
    }
    if inspection is not None:
        out.update(_seen_to_scan(inspection, rows))
    return out


def _seen_to_scan(inspection, rows: list[dict]) -> dict[str, Any]:
    """The seen points' distances to the scan from ``inspection.json`` (by point id)."""
    try:
        doc = json.loads(read_text(inspection, what="an inspection report"))
        by_id = {p["id"]: p.get("distance_scan_mm") for p in doc["points"]}
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise InputError(str(inspection), f"not an inspection.json of points ({exc})") from None
    d = []
    for r in rows:
        value = by_id.get(r["point_id"])
        r["distance_scan_mm"] = value
        if not r["hidden"] and r["feature"] is None and value is not None and math.isfinite(value):
            d.append(value)
    d = np.array(d)
    return {
        "n_visible": len(d),
        "mean_distance_mm": float(d.mean()) if len(d) else math.nan,
        "std_distance_mm": float(d.std(ddof=1)) if len(d) > 1 else math.nan,
        "max_abs_distance_mm": float(np.abs(d).max()) if len(d) else math.nan,
    }


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2))) if len(e) else math.nan


def _finite(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, np.floating | np.integer | np.bool_):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
