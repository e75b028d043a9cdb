"""Tip calibration methods compared on the same synthetic data (docs/probe.md).

A flag printed and assembled with errors (every face off its design pose by 0.3 mm and
0.5 deg), a stylus tip 160 mm below its top face, the paper's rig, Gaussian corner noise
``--sigma-px`` and 0.02 mm scanner noise on the reference planes. Methods:

- ``three planes / per face``: the paper's procedure with the nominal flag model: per face,
  the probe held still (``--frames`` stereo frames of that face), a plane touching the tip
  scanned in three orientations; measurement fuses per-face tips;
- the same calibration measured with one joint pose fit of the nominal model (biased:
  the design's faces disagree with the real ones);
- ``pivot / per face``: per face, ``--frames`` poses turned about the seated tip;
- ``bundle + three planes``: the flag measured first by bundle adjustment of ``--views``
  free-hand views, then one three-plane calibration with every face seen; measurement by
  one joint pose fit;
- ``bundle + pivot``: the measured flag, one pivot calibration with every face seen.

Every method measures the same ``--n-test`` acquisitions at random poses. Reported per
method: the calibration's error and predicted standard deviation of the tip (in the
model's flag frame, 3-D, mean over calibrated faces), and the measurement's RMS 3-D error
against the truth with the mean predicted 3-D standard deviation.

    python benchmarks/bench_probe_methods.py [--seed S] [--sigma-px 0.1] [--n-test 200]
        [--figure docs/images/probe_methods.png] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.flag.model import nominal_flag
from probescan.geometry.transform import RigidTransform
from probescan.probe.flag_bundle import measure_flag
from probescan.probe.measure import MeasureLimits, measure_tip
from probescan.probe.pose import estimate_static_pose
from probescan.probe.synthetic import (
    observe_flag,
    perturbed_flag,
    plane_cloud,
    random_flag_pose,
    visible_faces,
)
from probescan.probe.tip_calibration import (
    calibrate_face_pivot,
    calibrate_face_three_planes,
    calibrate_probe,
)
from probescan.sim.rig import paper_rig

TIP_FLAG = np.array([0.0, 0.0, -160.0])
NO_LIMITS = MeasureLimits(max_tip_std_mm=np.inf, max_fit_rms_mm=np.inf,
                          max_reprojection_rms_px=np.inf, min_corners=0)  # fmt: skip


def pose_showing(rig, flag, rng, face_id=None, n_faces=1):
    while True:
        T = random_flag_pose(rig, rng)
        seen = visible_faces(rig, flag, T)
        if (face_id is None or face_id in seen) and len(seen) >= n_faces:
            return T


def cone_normals(axis, rng, half_angle_deg=40.0):
    """Three reference-plane normals 40 deg off the stylus axis, 120 deg apart."""
    axis = axis / np.linalg.norm(axis)
    u = np.cross(axis, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    a = np.deg2rad(half_angle_deg)
    phase = rng.uniform(0, 2 * np.pi)
    return [
        np.cos(a) * axis + np.sin(a) * (np.cos(b) * u + np.sin(b) * v)
        for b in phase + np.deg2rad([0.0, 120.0, 240.0])
    ]


def three_plane_calibration(rig, true, model, rng, args, face_id=None):
    """One three-plane calibration; faces of ``face_id`` only, or every face seen."""
    T = pose_showing(rig, true, rng, face_id=face_id, n_faces=1 if face_id else 2)
    ids = (face_id,) if face_id else None
    frames = [observe_flag(rig, true, T, sigma_px=args.sigma_px, rng=rng, face_ids=ids)
              for _ in range(args.frames)]  # fmt: skip
    pose = estimate_static_pose(frames, rig, model, sigma_px=args.sigma_px)
    tip = T.apply(TIP_FLAG)
    axis = T.rotate([0.0, 0.0, 1.0])  # from the tip towards the flag
    clouds = [plane_cloud(tip, n, rng, sigma_mm=0.02) for n in cone_normals(axis, rng)]
    k = face_id or frames[0][0].face_id
    return calibrate_face_three_planes(clouds, pose, face_id=k, flag=model)


def pivot_calibration(rig, true, model, rng, args, face_id=None):
    pivot_world = np.array([0.0, 60.0, 720.0])
    T0 = pose_showing(rig, true, rng, face_id=face_id, n_faces=1 if face_id else 2)
    poses = []
    while len(poses) < args.frames:
        dR = Rotation.from_rotvec(rng.uniform(-0.3, 0.3, 3)).as_matrix()
        R = dR @ T0.R
        T = RigidTransform(R, pivot_world - R @ TIP_FLAG, "world", "flag")
        seen = visible_faces(rig, true, T)
        if (face_id and face_id not in seen) or not seen:
            continue
        ids = (face_id,) if face_id else None
        obs = observe_flag(rig, true, T, sigma_px=args.sigma_px, rng=rng, face_ids=ids)
        poses.append(estimate_static_pose([obs], rig, model, sigma_px=args.sigma_px))
    k = face_id or poses[0].face_ids[0]
    return calibrate_face_pivot(poses, face_id=k, flag=model)


def calibration_error(cal_faces, true, model, nominal):
    """Mean 3-D error and mean predicted std of the tip, in the model's frames."""
    errs, stds = [], []
    for f in cal_faces:
        if model.measured:
            T_meas_true = nominal.face(1).T_flag_face @ true.face(1).T_flag_face.inverse()
            truth = T_meas_true.relabel("flag", "flag").apply(TIP_FLAG)
            errs.append(np.linalg.norm(f.p_tip_flag - truth))
            stds.append(np.sqrt(np.trace(f.cov_flag)))
        else:
            truth = true.face(f.face_id).T_flag_face.inverse().apply(TIP_FLAG)
            errs.append(np.linalg.norm(f.p_tip_face - truth))
            stds.append(f.std_mm)
    return float(np.mean(errs)), float(np.mean(stds))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sigma-px", type=float, default=0.1)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--views", type=int, default=30)
    ap.add_argument("--n-test", type=int, default=200)
    ap.add_argument("--figure", default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    rig = paper_rig().stereo
    nominal = nominal_flag()
    rng = np.random.default_rng(args.seed)
    true = perturbed_flag(nominal, rng, translation_mm=0.3, rotation_deg=0.5)

    views = []
    while len(views) < args.views:
        obs = observe_flag(rig, true, random_flag_pose(rig, rng, tilt_deg=60.0),
                           sigma_px=args.sigma_px, rng=rng)  # fmt: skip
        if len(obs) >= 2:
            views.append(obs)
    bundle = measure_flag(views, rig, nominal)
    measured = bundle.flag
    layout_err = max(
        float(np.linalg.norm(
            measured.face(1).T_flag_face.inverse().apply(measured.face(k).p_flag)
            - true.face(1).T_flag_face.inverse().apply(true.face(k).p_flag), axis=1).max())
        for k in range(2, 8)
    )  # fmt: skip

    cals = {
        "three planes / per face": calibrate_probe(
            [three_plane_calibration(rig, true, nominal, rng, args, k) for k in range(1, 8)],
            nominal,
        ),
        "pivot / per face": calibrate_probe(
            [pivot_calibration(rig, true, nominal, rng, args, k) for k in range(1, 8)], nominal
        ),
        "bundle + three planes": calibrate_probe(
            [three_plane_calibration(rig, true, measured, rng, args)], measured
        ),
        "bundle + pivot": calibrate_probe(
            [pivot_calibration(rig, true, measured, rng, args)], measured
        ),
    }
    runs = [
        ("three planes / per face", "per_face"),
        ("three planes / per face", "joint"),
        ("pivot / per face", "per_face"),
        ("bundle + three planes", "joint"),
        ("bundle + pivot", "joint"),
    ]
    tests = []
    for _ in range(args.n_test):
        T = pose_showing(rig, true, rng)
        tests.append((T.apply(TIP_FLAG), observe_flag(rig, true, T, sigma_px=args.sigma_px,
                                                       rng=rng)))  # fmt: skip
    rows = []
    for name, mode in runs:
        cal = cals[name]
        model = measured if cal.flag_measured else nominal
        err, std = [], []
        for truth, obs in tests:
            m = measure_tip(obs, rig, model, cal, sigma_px=args.sigma_px, limits=NO_LIMITS,
                            mode=mode)  # fmt: skip
            err.append(np.linalg.norm(m.p_world - truth))
            std.append(np.trace(m.cov))
        cal_err, cal_std = calibration_error(cal.faces, true, model, nominal)
        rows.append({
            "method": name, "measure": mode, "calibration_error_mm": cal_err,
            "calibration_std_mm": cal_std,
            "rms_error_mm": float(np.sqrt(np.mean(np.square(err)))),
            "p95_error_mm": float(np.percentile(err, 95)),
            "predicted_std_mm": float(np.sqrt(np.mean(std))),
        })  # fmt: skip
    result = {
        "seed": args.seed, "sigma_px": args.sigma_px, "frames": args.frames,
        "views": args.views, "n_test": args.n_test,
        "bundle_layout_error_mm": layout_err,
        "bundle_reprojection_rms_px": bundle.reprojection_rms_px,
        "rows": rows, "seconds": time.perf_counter() - t0,
    }  # fmt: skip
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"bundle: largest corner error of the measured layout {layout_err:.4f} mm "
              f"({args.views} views, {bundle.reprojection_rms_px:.3f} px rms)")  # fmt: skip
        print(f"{'method':26s} {'measure':9s} {'cal err':>8s} {'cal std':>8s} "
              f"{'rms err':>8s} {'p95 err':>8s} {'pred std':>8s}   (mm)")  # fmt: skip
        for r in rows:
            print(f"{r['method']:26s} {r['measure']:9s} {r['calibration_error_mm']:8.4f} "
                  f"{r['calibration_std_mm']:8.4f} {r['rms_error_mm']:8.4f} "
                  f"{r['p95_error_mm']:8.4f} {r['predicted_std_mm']:8.4f}")  # fmt: skip
        print(f"{result['seconds']:.0f} s")
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        labels = [f"{r['method']}\n({r['measure'].replace('_', ' ')})" for r in rows]
        x = np.arange(len(rows))
        fig, ax = plt.subplots(figsize=(9, 4))
        ax.bar(x - 0.2, [r["rms_error_mm"] for r in rows], 0.4, label="measured RMS 3-D error")
        ax.bar(x + 0.2, [r["predicted_std_mm"] for r in rows], 0.4, label="predicted 3-D std")
        ax.set_xticks(x, labels, fontsize=7)
        ax.set_ylabel("mm")
        ax.set_title(
            f"tip measurement, {args.n_test} acquisitions, {args.sigma_px} px corner noise"
        )
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=110)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
