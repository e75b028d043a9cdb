"""The stereo calibration's parameter covariance against the virtual rig's truth: the
parameters' errors and the error they put on a probe's tip, over seeds."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from probescan.camera.model import Camera, StereoRig
from probescan.camera.rig_covariance import perturb_rig, rig_covariance, rig_parameter_names
from probescan.errors import InputError
from probescan.flag.model import nominal_flag
from probescan.geometry.transform import RigidTransform
from probescan.probe.measure import MeasureLimits, measure_tip
from probescan.probe.pose import RigUncertainty
from probescan.probe.synthetic import observe_flag, random_flag_pose, visible_faces
from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe
from probescan.sim.boards import PAPER_BOARD, board_poses_handheld
from probescan.sim.rig import paper_rig

SIGMA_PX = 0.05
VIEWS = 15
SEEDS = 8
TIP_FLAG = np.array([0.0, 0.0, -160.0])


def _calibrated(sim, seed):
    """The rig fitted to noisy corners of VIEWS hand-held board poses, its covariance."""
    rig, spec = sim.stereo, PAPER_BOARD
    xs, ys = np.meshgrid(np.arange(spec.cols), np.arange(spec.rows))
    obj = np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)] * spec.square_mm
    T_left_world = sim.left.T_world_cam.inverse()
    rng = np.random.default_rng(seed)
    O, QL, QR = [], [], []
    for T in board_poses_handheld(sim, spec, VIEWS, seed):
        p = T_left_world.apply(T.apply(obj))
        ql = rig.left.project(p) + rng.normal(0, SIGMA_PX, (len(obj), 2))
        qr = rig.right.project(rig.T_right_left.apply(p)) + rng.normal(0, SIGMA_PX, (len(obj), 2))
        O.append(obj.astype(np.float32))
        QL.append(ql.astype(np.float32))
        QR.append(qr.astype(np.float32))
    out = cv2.stereoCalibrateExtended(
        O, QL, QR, rig.left.K.copy(), rig.left.dist.copy(), rig.right.K.copy(),
        rig.right.dist.copy(), rig.left.image_size, None, None,
        flags=cv2.CALIB_USE_INTRINSIC_GUESS,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12),
    )  # fmt: skip
    _, K1, d1, K2, d2, R, t, _, _, rvecs, tvecs, _ = out
    size = rig.left.image_size
    est = StereoRig(
        Camera(K1, d1.reshape(-1)[:5], size),
        Camera(K2, d2.reshape(-1)[:5], size),
        RigidTransform(R, t.reshape(3), "cam_right", "cam_left"),
    )
    return est, rig_covariance(est, O, QL, QR, rvecs, tvecs)


def _params(rig):
    l, r = rig.left, rig.right
    return np.r_[l.fx, l.fy, l.cx, l.cy, r.fx, r.fy, r.cx, r.cy, np.zeros(3),
                 rig.T_right_left.t, l.dist, r.dist]  # fmt: skip


@pytest.fixture(scope="module")
def fits():
    sim = paper_rig()
    return sim.stereo, [_calibrated(sim, seed) for seed in range(SEEDS)]


def test_parameter_covariance_covers_the_errors(fits):
    truth, runs = fits
    d2 = []
    for est, c in runs:
        assert c.names == rig_parameter_names(est) and len(c.names) == 24
        assert c.sigma_px == pytest.approx(SIGMA_PX, rel=0.05)  # from the residuals
        e = _params(est) - _params(truth)
        e[8:11] = Rotation.from_matrix(est.T_right_left.R @ truth.T_right_left.R.T).as_rotvec()
        d2.append(e @ np.linalg.solve(c.cov, e))
    print(f"rig parameters: mean d2 / 24 = {np.mean(d2) / 24:.2f} over {SEEDS} seeds")
    # 24 dof per seed: the mean of d2 / 24 over 8 seeds is 1 +- 0.10 for an exact prediction
    assert 0.6 < np.mean(d2) / 24 < 1.5, np.mean(d2) / 24


def test_rig_term_of_the_tip_covers_the_rig_error(fits):
    truth, runs = fits
    flag = nominal_flag()
    cov = np.eye(3) * 1e-12
    cal = calibrate_probe([FaceTipCalibration(
        f.face_id, "three_planes", f.T_flag_face.inverse().apply(TIP_FLAG), cov, TIP_FLAG, cov,
        0.0, (), 60.0, 0) for f in flag.faces], flag)  # fmt: skip
    rng = np.random.default_rng(5)
    d2, std_rig = [], []
    for est, c in runs:
        for _ in range(2):
            T = random_flag_pose(truth, rng)
            while len(visible_faces(truth, flag, T)) < 2:
                T = random_flag_pose(truth, rng)
            obs = observe_flag(truth, flag, T, sigma_px=0.0, rng=rng)  # exact corners
            m = measure_tip(obs, est, flag, cal, sigma_px=1e-6, rig_uncertainty=
                            RigUncertainty.from_covariance(c.cov),
                            limits=MeasureLimits(max_tip_std_mm=np.inf))  # fmt: skip
            e = m.p_world - T.apply(TIP_FLAG)  # the error is the rig's alone
            d2.append(e @ np.linalg.solve(m.cov_rig, e))
            std_rig.append(m.std_rig_mm)
            assert m.std_press_mm < 0.01 * m.std_rig_mm
    # the operator's limit holds the press, not the rig's error shared by every press
    assert m.std_mm > MeasureLimits().max_tip_std_mm
    limited = measure_tip(obs, est, flag, cal, sigma_px=1e-6, rig_uncertainty=
                          RigUncertainty.from_covariance(c.cov))  # fmt: skip
    assert limited.accepted and limited.reason == ""
    print(f"tip: mean d2 / 3 = {np.mean(d2) / 3:.2f}, the rig's std at the tip "
          f"{min(std_rig):.3f}-{max(std_rig):.3f} mm")  # fmt: skip
    # 3 dof, 16 tips (two per rig: not independent): mean d2 / 3 is 1 for an exact prediction
    assert 0.4 < np.mean(d2) / 3 < 2.0, np.mean(d2) / 3
    assert 0.05 < np.median(std_rig) < 1.0  # mm: a rig calibration's error at 700 mm


def test_perturbing_moves_the_named_parameters():
    rig = paper_rig().stereo
    names = rig_parameter_names(rig)
    theta = np.zeros(len(names))
    theta[names.index("right.cy")] = 0.5
    theta[names.index("T_right_left.tz")] = 0.1
    theta[names.index("left.k1")] = 1e-3
    moved = perturb_rig(rig, theta)
    assert moved.right.cy == pytest.approx(rig.right.cy + 0.5)
    assert moved.T_right_left.t[2] == pytest.approx(rig.T_right_left.t[2] + 0.1)
    assert moved.left.dist[0] == pytest.approx(rig.left.dist[0] + 1e-3)
    assert np.array_equal(perturb_rig(rig, theta[:14]).left.dist, rig.left.dist)


def test_rig_file_keeps_the_covariance_and_old_rigs_read_without_it(fits, tmp_path):
    from probescan.io.rig import read_rig, save_rig
    from probescan.io.rig_covariance import KEY, covariance_from_metadata, covariance_to_dict

    _, runs = fits
    est, c = runs[0]
    path = tmp_path / "rig.json"
    save_rig(path, est, {"rms_stereo_px": 0.07}, metadata={KEY: covariance_to_dict(c)})
    back = read_rig(path)
    got = covariance_from_metadata(back.metadata, back.rig, source=str(path))
    assert got.names == c.names and np.array_equal(got.cov, c.cov)  # bit for bit
    assert got.sigma_px == c.sigma_px and got.n_parameters == c.n_parameters
    old = tmp_path / "old.json"
    save_rig(old, est, {"rms_stereo_px": 0.07})
    assert covariance_from_metadata(read_rig(old).metadata, est, source="old.json") is None
    bad = covariance_to_dict(c)
    bad["parameters"] = bad["parameters"][:14]  # another distortion model's
    with pytest.raises(InputError, match="not this rig's"):
        covariance_from_metadata({KEY: bad}, est, source="rig.json")
    bad = covariance_to_dict(c) | {"version": 2}
    with pytest.raises(InputError, match="newer"):
        covariance_from_metadata({KEY: bad}, est, source="rig.json")
    asym = covariance_to_dict(c)
    asym["cov"][0][1] += 1.0
    with pytest.raises(InputError, match="symmetric"):
        covariance_from_metadata({KEY: asym}, est, source="rig.json")
