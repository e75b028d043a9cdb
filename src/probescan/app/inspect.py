"""``probescan inspect``: a session's probed points against a scan, a nominal mesh, a plan.

Without a plan, every accepted probed point is compared with the scanned surface (local
quadric fits) and/or the nominal mesh (exact closest points; with ``align``, the mesh
best-fitted by ICP first onto the scan, or onto the probed points without one), as the
demo's inspection does: a ball tip's centres are compensated along the surface's normal
(the distance of the contact is the centre's less the radius). With a plan, its features
are fitted, the part aligned and each characteristic measured, with its Monte-Carlo
uncertainty and decision (:mod:`probescan.inspection.plan`: the errors the points share,
a face's tip calibration and the rig's, drawn once per source as the journal's
:mod:`~probescan.app.shared_errors` give them); a nominal mesh is then taken
in the part's frame (best-fitted onto the features' contact points with ``align``) and
each contact point's deviation from it reported.

Writes ``report.html``, ``inspection.json`` and a CSV (``characteristics.csv`` with a plan,
``probe_points.csv`` without), and with a plan ``report.pdf``, into the output folder,
which may not be the session's.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from probescan.app.features import PointSet, read_session_points
from probescan.app.shared_errors import read_shared_errors
from probescan.devices.features import characteristic_truths
from probescan.devices.world import read_world
from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform
from probescan.inspection.alignment import feature_location
from probescan.inspection.mesh_alignment import align_mesh
from probescan.inspection.mesh_distance import MeshIndex, deviations_from_mesh
from probescan.inspection.plan import N_DRAWS, Plan, PlanResult, evaluate_plan, plan_from_dict
from probescan.inspection.plan_report import render_plan_pdf, render_plan_report
from probescan.inspection.probed import Inspection, inspect_points, summarize
from probescan.inspection.report import render_report
from probescan.io.files import check_output_folder, read_text, write_atomic, write_text_atomic
from probescan.io.mesh import read_mesh
from probescan.io.ply import read_ply
from probescan.io.points_csv import write_probe_points
from probescan.io.step import CHORD_TOL_MM

REPORT_FORMAT = "probescan.inspection_report"
REPORT_VERSION = 1
CHARACTERISTIC_COLUMNS = (
    "name", "type", "features", "datum", "unit", "nominal", "lower", "upper", "measured",
    "deviation", "uncertainty", "noise_floor", "status", "uncertain",
)  # fmt: skip


def read_plan(path: str | os.PathLike) -> Plan:
    """An inspection plan from a YAML or JSON file (JSON by a ``.json`` suffix)."""
    text = read_text(path, what="an inspection plan")
    try:
        d = json.loads(text) if str(path).lower().endswith(".json") else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        line = getattr(getattr(exc, "problem_mark", None), "line", None)
        where = f" (line {line + 1})" if line is not None else ""
        raise InputError(str(path), f"not valid {'JSON' if str(path).endswith('.json') else 'YAML'}"
                         f"{where}") from None  # fmt: skip
    return plan_from_dict(d, str(path))


def _compensated(result: Inspection, radius_mm: float) -> Inspection:
    """The inspection of the contacts: each distance less the ball's radius."""
    if radius_mm <= 0:
        return result
    points = tuple(
        dataclasses.replace(p, distance_scan_mm=p.distance_scan_mm - radius_mm,
                            distance_mesh_mm=p.distance_mesh_mm - radius_mm)
        for p in result.points
    )  # fmt: skip
    d_scan = np.array([p.distance_scan_mm for p in points])
    d_mesh = np.array([p.distance_mesh_mm for p in points])
    return dataclasses.replace(
        result, points=points,
        scan=summarize(d_scan) if result.scan is not None else None,
        mesh=summarize(d_mesh) if result.mesh is not None else None,
    )  # fmt: skip


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    if isinstance(x, np.floating | np.integer):
        return _finite(x.item())
    return x


def _summary_dict(s) -> dict[str, Any] | None:
    return None if s is None else dataclasses.asdict(s)


def _points_only(
    points: PointSet, cloud, mesh, align: bool, out: Path, info: dict[str, str]
) -> dict[str, Any]:
    std = None
    if points.cov is not None:
        std = np.sqrt(np.einsum("nii->n", points.cov))
    T = None
    if mesh is not None and align:  # on the scan where there is one: ball centres sit off it
        T = align_mesh(MeshIndex(mesh), cloud if cloud is not None else points.p)
    result = inspect_points(
        points.p, std_mm=std, point_ids=points.ids, cloud_world=cloud, model="quadric",
        mesh=mesh, T_world_mesh=T,
    )  # fmt: skip
    result = _compensated(result, points.tip_radius_mm or 0.0)
    page = render_report(result, cloud_world=cloud, title="probescan inspection", info=info)
    write_text_atomic(out / "report.html", page)
    write_probe_points(out / "probe_points.csv", result.points)
    return {
        "n_points": len(result.points),
        "scan": _summary_dict(result.scan),
        "mesh": _summary_dict(result.mesh),
        "alignment_rms_mm": None if result.alignment is None else result.alignment.rms_mm,
        "points": [
            {
                "id": p.point_id,
                "p_world": p.p_world.tolist(),
                "std_mm": p.std_mm,
                "distance_scan_mm": p.distance_scan_mm,
                "distance_mesh_mm": p.distance_mesh_mm,
                "status": p.status,
            }
            for p in result.points
        ],  # fmt: skip
        "files": ["report.html", "probe_points.csv", "inspection.json"],
    }


def _characteristics_csv(result: PlanResult, truths: dict[str, float] | None = None) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(CHARACTERISTIC_COLUMNS + (("truth", "error") if truths is not None else ()))
    for c in result.characteristics:
        d = c.to_dict()
        truth = None if truths is None else truths.get(d["name"])
        tail = [] if truths is None else ["", ""]
        if truth is not None:
            tail = [f"{truth:.6f}", f"{d['measured'] - truth:.6f}"]
        nominal = ";".join(f"{v:.6f}" for v in d["nominal"]) if isinstance(
            d["nominal"], list) else f"{d['nominal']:.6f}"  # fmt: skip
        w.writerow([d["name"], d["type"], ";".join(d["features"]), d["datum"] or "", d["unit"],
                    nominal, f"{d['lower']:.6f}", f"{d['upper']:.6f}", f"{d['measured']:.6f}",
                    f"{d['deviation']:.6f}", f"{d['uncertainty']:.6f}",
                    "" if not math.isfinite(d["noise_floor"]) else f"{d['noise_floor']:.6f}",
                    d["status"],
                    "yes" if d["uncertain"] else "no", *tail])  # fmt: skip
    return buf.getvalue()


def _with_plan(
    points: PointSet, cloud, mesh, plan: Plan, align: bool, out: Path, info: dict[str, str],
    n_draws: int, seed: int, truths: dict[str, float] | None = None, session=None,
) -> dict[str, Any]:  # fmt: skip
    shared, warning = None, None
    if session is not None and points.cov is not None:
        shared, warning = read_shared_errors(session, points.ids)
    result = evaluate_plan(
        plan, points.p, ids=points.ids, cov=points.cov, cloud=cloud,
        tip_radius_mm=points.tip_radius_mm or 0.0, n_draws=n_draws, rng=seed, shared=shared,
    )  # fmt: skip
    extra, deviations, mesh_summary, mesh_rms = [], None, None, None
    if warning is not None:
        extra.append(warning)
    if result.T_part_world is not None:
        info["alignment"] = "3-2-1 from " + ", ".join(plan.alignment)
    if mesh is not None:
        T = (result.T_part_world.inverse() if result.T_part_world is not None
             else RigidTransform.identity("world", "part")).relabel("world", "mesh")  # fmt: skip
        contacts = np.vstack([f.contact_points for f in result.features.values()])
        if align:
            fit = align_mesh(MeshIndex(mesh), contacts, T_init=T)
            T, mesh_rms = fit.T_world_mesh, fit.rms_mm
            info["nominal mesh"] = (
                f"best-fitted onto the contact points (ICP rms {fit.rms_mm:.4f} mm)"
            )
        dev = deviations_from_mesh(contacts, mesh, T_world_mesh=T)
        mesh_summary = summarize(dev.distance_mm)
        deviations, k = {}, 0
        for name, f in result.features.items():
            deviations[name] = dev.distance_mm[k : k + f.n_points]
            k += f.n_points
    page = render_plan_report(
        result, title="probescan inspection", info=info, cloud_world=cloud,
        mesh_summary=mesh_summary, deviations=deviations, extra_warnings=extra, truths=truths,
    )  # fmt: skip
    write_text_atomic(out / "report.html", page)
    pdf = render_plan_pdf(result, title="probescan inspection", info=info, deviations=deviations)
    write_atomic(out / "report.pdf", lambda f: f.write(pdf))
    write_text_atomic(out / "characteristics.csv", _characteristics_csv(result, truths))
    T = result.T_part_world
    features = []
    for f in result.features.values():
        d = f.to_dict()
        if T is not None:
            d["location_part"] = T.apply(feature_location(f)).tolist()
            if f.kind != "sphere":
                d["direction_part"] = T.rotate(f.shape.axis).tolist()
        if deviations is not None:
            d["mesh_deviation_mm"] = deviations[f.name].tolist()
        features.append(d)
    return {
        "T_part_world": None if T is None else T.as_matrix().tolist(),
        "features": features,
        "characteristics": [_with_truth(c.to_dict(), truths) for c in result.characteristics],
        "n_pass": sum(c.passed for c in result.characteristics),
        "n_fail": sum(not c.passed for c in result.characteristics),
        "n_draws": result.n_draws,
        "warnings": list(result.warnings) + extra,
        "mesh": _summary_dict(mesh_summary),
        "mesh_alignment_rms_mm": mesh_rms,
        "files": ["report.html", "report.pdf", "characteristics.csv", "inspection.json"],
    }


def _with_truth(d: dict[str, Any], truths: dict[str, float] | None) -> dict[str, Any]:
    """A characteristic's dict with its ``truth`` and ``error`` (measured - truth) where the
    truth is known."""
    if truths is not None and d["name"] in truths:
        d = {**d, "truth": truths[d["name"]], "error": d["measured"] - truths[d["name"]]}
    return d


def inspect_session(
    session: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    scan: str | os.PathLike | None = None,
    nominal: str | os.PathLike | None = None,
    plan: str | os.PathLike | None = None,
    align: bool = False,
    n_draws: int = N_DRAWS,
    seed: int = 0,
    compare_truth: str | os.PathLike | None = None,
    nominal_tol_mm: float = CHORD_TOL_MM,
) -> dict[str, Any]:
    """Inspect a session's probed points and write the report (module doc).

    ``nominal_tol_mm``: a STEP nominal's chordal deviation bound
    (:func:`~probescan.io.step.read_step`); a mesh nominal is taken as it is.

    ``compare_truth`` (a virtual world, with a plan): each characteristic of the case
    study fixture's plan gains its true value and its error (measured - truth) in the
    JSON, the CSV and the page (:func:`~probescan.devices.features.characteristic_truths`).

    Returns
    -------
    dict
        What ``inspection.json`` holds (``format``, ``version``, the inputs, and the
        characteristics and features with a plan, or the points' summaries without).

    Raises
    ------
    InputError
        A missing or malformed input, nothing to compare with (no scan, mesh or plan), an
        output folder inside the session, or a plan that does not fit the session.
    """
    session_path = Path(session).resolve()
    out = check_output_folder(out_dir)
    if out.resolve() == session_path or session_path in out.resolve().parents:
        raise InputError(str(out_dir), "the report may not be written into the session folder")
    if plan is None and scan is None and nominal is None:
        raise InputError(str(session), "nothing to inspect against: give --scan, --nominal "
                         "or --plan")  # fmt: skip
    the_plan = read_plan(plan) if plan is not None else None
    truths = None
    if compare_truth is not None:
        if the_plan is None:
            raise InputError("--compare-truth", "compares a plan's characteristics with the "
                             "truth: give --plan")  # fmt: skip
        truths = characteristic_truths(read_world(compare_truth), str(compare_truth))
    points = read_session_points(session)
    cloud = read_ply(scan).p if scan is not None else None
    mesh = read_mesh(nominal, chord_tol_mm=nominal_tol_mm) if nominal is not None else None
    info = {"session": str(session), "probed points": f"{len(points.p)} accepted"
            + (f", {points.n_skipped} left out" if points.n_skipped else "")}  # fmt: skip
    if points.tip_radius_mm:
        info["tip"] = f"ball of radius {points.tip_radius_mm:g} mm, compensated along the normal"
    for key, value in (("plan", plan), ("scan", scan), ("nominal", nominal)):
        if value is not None:
            info[key] = str(value)
    if mesh is not None and "chord_tol_mm" in mesh.metadata:
        info["nominal"] += f" (STEP, tessellated within {mesh.metadata['chord_tol_mm']:g} mm)"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(str(out_dir), f"cannot make the folder ({exc.strerror or exc})") from None
    if the_plan is None:
        body = _points_only(points, cloud, mesh, align, out, info)
    else:
        if truths is not None:
            info["truth"] = f"the virtual part of {compare_truth}"
        body = _with_plan(points, cloud, mesh, the_plan, align, out, info, n_draws, seed, truths,
                          session)  # fmt: skip
    doc = {"format": REPORT_FORMAT, "version": REPORT_VERSION, "units": "mm, deg",
           "inputs": info, **body}  # fmt: skip
    write_text_atomic(out / "inspection.json", json.dumps(_finite(doc), indent=2) + "\n")
    return _finite(doc)
