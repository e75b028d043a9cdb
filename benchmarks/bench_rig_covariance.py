"""The rig calibration's covariance on rendered board views, against the virtual rig's truth.

For each seed: ``probescan world new`` (quick realism, 15 board views), ``probescan
calibrate-cameras`` over the virtual cameras (the covariance written into rig.json), then
the error of the calibrated rig's 24 parameters against the true rig in the covariance's
metric (squared Mahalanobis distance over 24 dof), and the error a probe's tip takes from
the rig alone (exact corners of the flag seen by the true rig, measured with the calibrated
one) against the tip's rig term (d^2 over 3 dof, over 5 flag poses: one rig error, so one
draw per seed)::

    python benchmarks/bench_rig_covariance.py --seeds 0,1,2 --out /tmp/rigcov
"""

from __future__ import annotations

import argparse
import contextlib
import io
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.cli.main import main
from probescan.flag.model import nominal_flag
from probescan.io.rig import read_rig
from probescan.io.rig_covariance import covariance_from_metadata
from probescan.probe.measure import MeasureLimits, measure_tip
from probescan.probe.pose import RigUncertainty
from probescan.probe.synthetic import observe_flag, random_flag_pose, visible_faces
from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe

TIP_FLAG = np.array([0.0, 0.0, -160.0])
VIEWS = 15
TIP_POSES = 5


def _params(rig) -> np.ndarray:
    l, r = rig.left, rig.right
    return np.r_[l.fx, l.fy, l.cx, l.cy, r.fx, r.fy, r.cx, r.cy, np.zeros(3),
                 rig.T_right_left.t, l.dist, r.dist]  # fmt: skip


def _run(*argv: str) -> None:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        if main(list(argv)) != 0:
            raise SystemExit(f"probescan {' '.join(argv)} failed")


def main_bench() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    flag = nominal_flag()
    exact = np.eye(3) * 1e-12
    cal = calibrate_probe([FaceTipCalibration(
        f.face_id, "three_planes", f.T_flag_face.inverse().apply(TIP_FLAG), exact, TIP_FLAG,
        exact, 0.0, (), 60.0, 0) for f in flag.faces], flag)  # fmt: skip
    for seed in (int(s) for s in args.seeds.split(",")):
        world, true_json, rig_json = (
            args.out / f"{n}{seed}.json" for n in ("world", "true", "rig")
        )
        _run("world", "new", "--seed", str(seed), "--realism", "quick", "--board-views",
             str(VIEWS), "--true-rig", str(true_json), "-o", str(world))  # fmt: skip
        _run("calibrate-cameras", "--cameras", f"sim:{world}", "--trigger", f"sim:{world}",
             "--views", str(VIEWS), "--cols", "11", "--rows", "8", "--square-mm", "15",
             "-o", str(rig_json))  # fmt: skip
        est, truth = read_rig(rig_json), read_rig(true_json).rig
        c = covariance_from_metadata(est.metadata, est.rig, source=str(rig_json))
        e = _params(est.rig) - _params(truth)
        e[8:11] = Rotation.from_matrix(est.rig.T_right_left.R @ truth.T_right_left.R.T).as_rotvec()
        d2_rig = float(e @ np.linalg.solve(c.cov, e))
        rng = np.random.default_rng(seed)
        unc = RigUncertainty.from_covariance(c.cov)
        d2, std, err = [], [], []
        for _ in range(TIP_POSES):
            T = random_flag_pose(truth, rng)
            while len(visible_faces(truth, flag, T)) < 2:
                T = random_flag_pose(truth, rng)
            obs = observe_flag(truth, flag, T, sigma_px=0.0, rng=rng)
            m = measure_tip(obs, est.rig, flag, cal, sigma_px=1e-6, rig_uncertainty=unc,
                            limits=MeasureLimits(max_tip_std_mm=np.inf))  # fmt: skip
            d = m.p_world - T.apply(TIP_FLAG)
            d2.append(float(d @ np.linalg.solve(m.cov_rig, d)))
            std.append(m.std_rig_mm)
            err.append(float(np.linalg.norm(d)))
        print(f"seed {seed}: corner noise {c.sigma_px:.4f} px, parameters d2/24 "
              f"{d2_rig / len(e):.2f}; tip d2/3 {np.mean(d2) / 3:.2f}, rig std at the tip "
              f"{np.median(std):.3f} mm, error {np.median(err):.3f} mm", flush=True)  # fmt: skip


if __name__ == "__main__":
    main_bench()
