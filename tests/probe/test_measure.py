"""Tip measurement: covariance against Monte Carlo, the lever arm, rejections, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from probe_scenes import TIP_FLAG, pose_showing

from probescan.errors import EstimationError, InputError
from probescan.flag.records import FaceDetection
from probescan.probe.measure import (
    MeasureLimits,
    ball_contact_point,
    measure_tip,
    measure_tip_from_detections,
)
from probescan.probe.pose import FaceObservation, estimate_flag_pose, match_detections
from probescan.probe.synthetic import observe_flag, perturbed_flag
from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe

SIGMA_PX = 0.1
# At 0.1 px of corner noise two faces give about 0.05 mm: above the operator's default
# 0.02 mm, so the tests of other rules lift it.
LOOSE = MeasureLimits(max_tip_std_mm=0.1)


def _exact_calibration(flag, face_ids, p_tip_flag=TIP_FLAG, std_mm=1e-4):
    faces = []
    for k in face_ids:
        T_face_flag = flag.face(k).T_flag_face.inverse()
        cov = np.eye(3) * std_mm**2
        faces.append(
            FaceTipCalibration(
                k, "three_planes", T_face_flag.apply(p_tip_flag), cov,
                np.array(p_tip_flag), cov, 0.0, (), 60.0, 0,
            )
        )  # fmt: skip
    return calibrate_probe(faces, flag)


def test_predicted_tip_std_matches_monte_carlo(rig, flag):
    rng = np.random.default_rng(1)
    T = pose_showing(rig, flag, rng, n_faces=2)
    cal = _exact_calibration(flag, range(1, 8))
    truth = T.apply(TIP_FLAG)
    tips, origins = [], []
    for _ in range(200):
        obs = observe_flag(rig, flag, T, sigma_px=SIGMA_PX, rng=rng)
        m = measure_tip(obs, rig, flag, cal, sigma_px=SIGMA_PX, mode="joint")
        tips.append(m.p_world - truth)
        origins.append(m.poses[0].T.t - T.t)
    tips = np.array(tips)
    assert len(m.face_ids) >= 2
    ratio = tips.std(axis=0) / np.sqrt(np.diag(m.cov_tracking))
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio
    # the whole covariance, not just its diagonal: Mahalanobis distances average 3
    d2 = np.einsum("ni,ij,nj->n", tips, np.linalg.inv(m.cov_tracking), tips)
    assert 3 * 0.85 < d2.mean() < 3 * 1.15
    assert np.all(np.abs(tips.mean(axis=0)) < 4 * tips.std(axis=0) / np.sqrt(len(tips)))
    # the lever arm: 160 mm from the flag, the tip is far less certain than the flag's origin
    origin_std = np.sqrt(np.trace(m.poses[0].point_cov(np.zeros(3))))
    assert m.std_tracking_mm > 1.5 * origin_std
    assert 0.85 < np.sqrt(np.sum(np.var(origins, axis=0))) / origin_std < 1.15


def test_an_estimated_noise_gives_nearly_the_same_covariance(rig, flag):
    rng = np.random.default_rng(2)
    T = pose_showing(rig, flag, rng, n_faces=2)
    cal = _exact_calibration(flag, range(1, 8))
    obs = observe_flag(rig, flag, T, sigma_px=SIGMA_PX, rng=rng)
    m = measure_tip(obs, rig, flag, cal, limits=LOOSE)
    assert all(0.75 < p.sigma_px / SIGMA_PX < 1.25 for p in m.poses)
    assert m.accepted and m.reason == ""
    assert np.linalg.norm(m.p_world - T.apply(TIP_FLAG)) < 4 * m.std_mm


def test_a_measured_flag_measures_with_any_face(rig, flag):
    """A misassembled flag: its measured model with one calibration serves every face."""
    rng = np.random.default_rng(3)
    true = perturbed_flag(flag, rng)
    cal = _exact_calibration(true, [1])  # true.measured is True
    assert cal.flag_measured
    errs = []
    for _ in range(20):
        T = pose_showing(rig, true, rng, n_faces=1)
        obs = observe_flag(rig, true, T, sigma_px=SIGMA_PX, rng=rng)
        m = measure_tip(obs, rig, true, cal, sigma_px=SIGMA_PX)
        errs.append(np.linalg.norm(m.p_world - T.apply(TIP_FLAG)) / m.std_mm)
    assert np.mean(np.square(errs)) < 2.0


def test_noisy_corners_are_rejected_with_the_reason(rig, flag):
    rng = np.random.default_rng(4)
    T = pose_showing(rig, flag, rng, n_faces=2)
    cal = _exact_calibration(flag, range(1, 8))
    obs = observe_flag(rig, flag, T, sigma_px=2.0, rng=rng)
    m = measure_tip(obs, rig, flag, cal)
    assert not m.accepted
    assert "tip std" in m.reason and "> 0.02 mm" in m.reason
    assert "reprojection rms" in m.reason
    # one corner off by 3 px: the flag fit's residual betrays it
    good = observe_flag(rig, flag, T, sigma_px=0.05, rng=rng)
    o = good[0]
    q = o.q_left_px.copy()
    q[5] += [3.0, 0.0]
    bad = (FaceObservation(o.face_id, o.grid_ij, q, o.q_right_px),) + good[1:]
    m = measure_tip(bad, rig, flag, cal, limits=MeasureLimits(max_fit_rms_mm=0.02))
    assert not m.accepted and "flag fit rms" in m.reason
    assert measure_tip(good, rig, flag, cal, limits=LOOSE).accepted


def _detections(obs, side, accepted=True):
    return [
        FaceDetection(
            o.face_id, o.q_left_px if side == "left" else o.q_right_px, o.grid_ij, 1.0,
            accepted, "" if accepted else "blurred", 0.05, np.zeros((3, 2)),
        )
        for o in obs
    ]  # fmt: skip


def test_no_face_in_both_cameras_is_a_clear_error(rig, flag):
    rng = np.random.default_rng(5)
    T = pose_showing(rig, flag, rng, n_faces=2)
    cal = _exact_calibration(flag, range(1, 8))
    obs = observe_flag(rig, flag, T, sigma_px=SIGMA_PX, rng=rng)
    left = _detections(obs[:1], "left")
    right = _detections(obs[1:2], "right")
    with pytest.raises(
        EstimationError,
        match=r"no face of the flag is seen in both cameras \(left: faces \d; right: faces \d\)",
    ):
        measure_tip_from_detections(left, right, rig, flag, cal)
    with pytest.raises(EstimationError, match="right: faces none"):
        measure_tip_from_detections(left, [], rig, flag, cal)
    with pytest.raises(EstimationError, match="no face"):
        measure_tip([], rig, flag, cal)
    # the same faces, both accepted in both images, do measure
    m = measure_tip_from_detections(
        _detections(obs, "left"), _detections(obs, "right"), rig, flag, cal, sigma_px=SIGMA_PX
    )
    assert m.face_ids == tuple(o.face_id for o in obs)


def test_match_detections_uses_accepted_faces_and_common_corners(rig, flag):
    rng = np.random.default_rng(6)
    T = pose_showing(rig, flag, rng, n_faces=2)
    obs = observe_flag(rig, flag, T, sigma_px=SIGMA_PX, rng=rng)
    left = _detections(obs, "left")
    right = _detections(obs, "right")
    right[0] = FaceDetection(
        right[0].face_id, right[0].q_px[::-1][:20], right[0].grid_ij[::-1][:20], 1.0, True, "",
        0.05, np.zeros((3, 2)),
    )  # fmt: skip
    right[1] = FaceDetection(**{**right[1].__dict__, "accepted": False, "reason": "blurred"})
    matched = match_detections(left, right)
    assert [m.face_id for m in matched] == [obs[0].face_id] + [o.face_id for o in obs[2:]]
    m0 = matched[0]
    assert m0.n_corners == 20
    lookup = {tuple(ij): n for n, ij in enumerate(obs[0].grid_ij)}
    rows = [lookup[tuple(ij)] for ij in m0.grid_ij]
    np.testing.assert_array_equal(m0.q_left_px, obs[0].q_left_px[rows])
    np.testing.assert_array_equal(m0.q_right_px, obs[0].q_right_px[rows])


def test_uncalibrated_faces_are_left_out_or_refused(rig, flag):
    rng = np.random.default_rng(7)
    T = pose_showing(rig, flag, rng, n_faces=2)
    obs = observe_flag(rig, flag, T, sigma_px=SIGMA_PX, rng=rng)
    ids = [o.face_id for o in obs]
    cal = _exact_calibration(flag, ids[:1])
    m = measure_tip(obs, rig, flag, cal, sigma_px=SIGMA_PX)
    assert m.face_ids == (ids[0],) and m.faces_ignored == tuple(ids[1:])
    others = [k for k in range(1, 8) if k not in ids]
    cal = _exact_calibration(flag, others)
    with pytest.raises(EstimationError, match="none was calibrated"):
        measure_tip(obs, rig, flag, cal)


def test_a_calibration_of_another_flag_is_refused(rig, flag):
    rng = np.random.default_rng(8)
    other = perturbed_flag(flag, rng)
    cal = _exact_calibration(other, [1])
    T = pose_showing(rig, flag, rng, n_faces=1)
    obs = observe_flag(rig, flag, T, sigma_px=SIGMA_PX, rng=rng)
    with pytest.raises(InputError, match=f"made with flag {other.fingerprint}"):
        measure_tip(obs, rig, flag, cal)


def test_a_ball_tip_steps_to_the_surface_along_the_normal():
    centre = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 10.0]])
    normal = np.array([[0.0, 0.0, 2.0], [3.0, 4.0, 0.0]])
    p = ball_contact_point(centre, normal, 1.5)
    np.testing.assert_allclose(p, [[1.0, 2.0, 1.5], [-0.9, -1.2, 10.0]])
    with pytest.raises(InputError, match="zero length"):
        ball_contact_point(centre[0], np.zeros(3), 1.0)


def test_a_single_face_pose_determines_the_flag(rig, flag):
    rng = np.random.default_rng(9)
    T = pose_showing(rig, flag, rng, n_faces=1)
    obs = observe_flag(rig, flag, T, sigma_px=0.0, rng=rng)
    pose = estimate_flag_pose(obs[:1], rig, flag, sigma_px=SIGMA_PX)
    angle, dist = pose.T.distance_to(T)
    assert angle < 1e-9 and dist < 1e-7
    assert pose.reprojection_rms_px < 1e-7


def test_per_face_fusion_is_right_where_a_nominal_joint_fit_is_biased(rig, flag):
    """A misassembled flag, each face calibrated in its true frame against the design."""
    rng = np.random.default_rng(10)
    true = perturbed_flag(flag, rng)
    faces = []
    for k in range(1, 8):
        # the tip in face k's true frame, stored through the nominal model's face pose
        p_face = true.face(k).T_flag_face.inverse().apply(TIP_FLAG)
        p_flag = flag.face(k).T_flag_face.apply(p_face)
        cov = np.eye(3) * 1e-8
        faces.append(
            FaceTipCalibration(k, "three_planes", p_face, cov, p_flag, cov, 0.0, (), 60.0, 0)
        )
    cal = calibrate_probe(faces, flag)
    T = pose_showing(rig, true, rng, n_faces=2)
    truth = T.apply(TIP_FLAG)
    per_face, joint = [], []
    for _ in range(60):
        obs = observe_flag(rig, true, T, sigma_px=SIGMA_PX, rng=rng)
        m = measure_tip(obs, rig, flag, cal, sigma_px=SIGMA_PX)
        assert m.mode == "per_face" and len(m.poses) == len(obs) >= 2
        per_face.append(m.p_world - truth)
        joint.append(
            measure_tip(obs, rig, flag, cal, sigma_px=SIGMA_PX, mode="joint").p_world - truth
        )
    per_face, joint = np.array(per_face), np.array(joint)
    ratio = per_face.std(axis=0) / np.sqrt(np.diag(m.cov_tracking))
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio
    assert np.linalg.norm(per_face.mean(axis=0)) < 3 * m.std_tracking_mm / np.sqrt(60) + 0.005
    # the joint fit of a nominal model to a misassembled flag is off by far more
    assert np.linalg.norm(joint.mean(axis=0)) > 5 * np.linalg.norm(per_face.mean(axis=0))
    with pytest.raises(InputError, match="mode"):
        measure_tip(obs, rig, flag, cal, mode="best")


def test_frames_of_a_still_probe_measure_together(rig, flag):
    rng = np.random.default_rng(11)
    T = pose_showing(rig, flag, rng, n_faces=2)
    cal = _exact_calibration(flag, range(1, 8), std_mm=0.01)
    frames = [observe_flag(rig, flag, T, sigma_px=SIGMA_PX, rng=rng) for _ in range(4)]
    one = measure_tip(frames[0], rig, flag, cal, sigma_px=SIGMA_PX)
    four = measure_tip([o for f in frames for o in f], rig, flag, cal, sigma_px=SIGMA_PX)
    assert four.face_ids == one.face_ids
    assert four.std_tracking_mm == pytest.approx(one.std_tracking_mm / 2, rel=0.02)
    assert np.linalg.norm(four.p_world - T.apply(TIP_FLAG)) < 4 * four.std_mm
    # the calibration's error is the same in every frame: it does not average out
    assert np.trace(four.cov_calibration) == pytest.approx(np.trace(one.cov_calibration), rel=0.05)
