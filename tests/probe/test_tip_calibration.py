"""Tip calibration by three scanned planes and by pivoting, per face; the bad input."""

from __future__ import annotations

import numpy as np
import pytest
from probe_scenes import TIP_FLAG, cone_normals, pose_showing
from scipy.spatial.transform import Rotation

from probescan.errors import EstimationError, IllConditionedError, InputError
from probescan.geometry.transform import RigidTransform
from probescan.probe.pose import estimate_static_pose
from probescan.probe.synthetic import observe_flag, perturbed_flag, plane_cloud
from probescan.probe.tip_calibration import (
    TipSpec,
    calibrate_face_pivot,
    calibrate_face_three_planes,
    calibrate_probe,
)

SIGMA_PX = 0.1


def _still_pose(rig, true_flag, model, T, face_id, rng, frames=20):
    frames = [
        observe_flag(rig, true_flag, T, sigma_px=SIGMA_PX, rng=rng, face_ids=(face_id,))
        for _ in range(frames)
    ]
    return estimate_static_pose(frames, rig, model, sigma_px=SIGMA_PX)


def _within(err, cov, k=4.0):
    return np.all(np.abs(err) <= k * np.sqrt(np.diag(cov)))


@pytest.mark.parametrize("face_id", [2, 7])
def test_three_planes_find_the_tip_in_the_true_face_frame(rig, flag, face_id):
    """With a misassembled flag, each face's calibration is right in that face's frame."""
    rng = np.random.default_rng(face_id)
    true = perturbed_flag(flag, rng)
    T = pose_showing(rig, true, rng, face_id=face_id)
    pose = _still_pose(rig, true, flag, T, face_id, rng)
    tip_world = T.apply(TIP_FLAG)
    clouds = [plane_cloud(tip_world, n, rng) for n in cone_normals()]
    cal = calibrate_face_three_planes(clouds, pose, face_id=face_id, flag=flag)
    truth_face = true.face(face_id).T_flag_face.inverse().apply(TIP_FLAG)
    err = cal.p_tip_face - truth_face
    assert _within(err, cal.cov_face), (err, np.sqrt(np.diag(cal.cov_face)))
    assert np.linalg.norm(err) < 0.15
    assert 0.005 < cal.std_mm < 0.06
    assert cal.method == "three_planes" and len(cal.planes) == 3
    for report in cal.planes:
        assert 0.015 < report.rms_mm < 0.03  # the 0.02 mm scanner noise, outliers left out
        assert report.n_inliers < report.n_near <= report.n_points
    assert 55 < cal.angle_deg < 80
    # the flag-frame copy goes through the nominal model's face pose
    np.testing.assert_allclose(
        flag.face(face_id).T_flag_face.apply(cal.p_tip_face), cal.p_tip_flag, atol=1e-9
    )


def test_a_ball_tip_calibrates_to_its_centre(rig, flag):
    rng = np.random.default_rng(11)
    T = pose_showing(rig, flag, rng, face_id=1)
    pose = _still_pose(rig, flag, flag, T, 1, rng)
    centre = T.apply(TIP_FLAG)
    r = 1.5
    # each plane touches the ball: it passes r below the centre along its normal
    clouds = [plane_cloud(centre - r * n, n, rng) for n in cone_normals()]
    cal = calibrate_face_three_planes(
        clouds, pose, face_id=1, flag=flag, tip=TipSpec("ball", radius_mm=r)
    )
    assert np.linalg.norm(cal.p_tip_flag - TIP_FLAG) < 0.1
    sharp = calibrate_face_three_planes(clouds, pose, face_id=1, flag=flag)
    # the uncompensated vertex lies r / cos(40 deg) beyond the centre
    assert abs(np.linalg.norm(sharp.p_tip_flag - TIP_FLAG) - r / np.cos(np.deg2rad(40))) < 0.15


def test_near_parallel_planes_are_refused_with_the_angle(rig, flag):
    rng = np.random.default_rng(12)
    T = pose_showing(rig, flag, rng, face_id=1)
    tip_world = T.apply(TIP_FLAG)
    normals = cone_normals(half_angle_deg=5.0)
    clouds = [plane_cloud(tip_world, n, rng, outlier_fraction=0) for n in normals]
    with pytest.raises(IllConditionedError, match=r"smallest angle between two normals \d"):
        calibrate_face_three_planes(clouds, T, face_id=1, flag=flag)


def test_too_few_points_are_refused_with_the_count(rig, flag):
    rng = np.random.default_rng(13)
    T = pose_showing(rig, flag, rng, face_id=1)
    tip_world = T.apply(TIP_FLAG)
    clouds = [plane_cloud(tip_world, n, rng) for n in cone_normals()]
    clouds[1] = clouds[1][:30]
    with pytest.raises(EstimationError, match="plane 2: the scan has 30 points"):
        calibrate_face_three_planes(clouds, T, face_id=1, flag=flag)
    # a scan that misses the tip's neighbourhood
    far = [plane_cloud(tip_world, n, rng) for n in cone_normals()]
    ring = np.linalg.norm(far[0] - tip_world, axis=1) > 25
    far[0] = far[0][ring]
    with pytest.raises(EstimationError, match=r"plane 1: only \d+ points within 20 mm"):
        calibrate_face_three_planes(far, T, face_id=1, flag=flag)
    with pytest.raises(EstimationError, match="at least 3 plane scans, got 2"):
        calibrate_face_three_planes(clouds[:2], T, face_id=1, flag=flag)


def test_a_pose_of_another_frame_is_refused(rig, flag):
    rng = np.random.default_rng(14)
    T = pose_showing(rig, flag, rng, face_id=1)
    clouds = [plane_cloud(T.apply(TIP_FLAG), n, rng) for n in cone_normals()]
    with pytest.raises(InputError, match="expected T_world_flag or T_world_face1"):
        calibrate_face_three_planes(clouds, T.relabel("cam_right", "flag"), face_id=1, flag=flag)


def test_a_face_pose_gives_the_same_tip_as_the_flag_pose(rig, flag):
    rng = np.random.default_rng(15)
    T = pose_showing(rig, flag, rng, face_id=1)
    clouds = [plane_cloud(T.apply(TIP_FLAG), n, rng) for n in cone_normals()]
    a = calibrate_face_three_planes(clouds, T, face_id=1, flag=flag)
    b = calibrate_face_three_planes(clouds, T @ flag.face(1).T_flag_face, face_id=1, flag=flag)
    np.testing.assert_allclose(a.p_tip_face, b.p_tip_face, atol=1e-9)


def test_pivot_calibration_of_a_face(rig, flag):
    rng = np.random.default_rng(16)
    pivot = np.array([0.0, 120.0, 700.0])
    T0 = pose_showing(rig, flag, rng, face_id=1, tilt_deg=0.0)
    poses = []
    while len(poses) < 15:
        dR = Rotation.from_rotvec(np.r_[rng.uniform(-0.3, 0.3, 3)]).as_matrix()
        R = dR @ T0.R
        T = RigidTransform(R, pivot - R @ TIP_FLAG, "world", "flag")
        obs = observe_flag(rig, flag, T, sigma_px=SIGMA_PX, rng=rng, face_ids=(1,))
        poses.append(estimate_static_pose([obs], rig, flag, sigma_px=SIGMA_PX))
    cal = calibrate_face_pivot(poses, face_id=1, flag=flag)
    assert cal.method == "pivot" and cal.n_used == 15
    assert np.linalg.norm(cal.p_tip_flag - TIP_FLAG) < 0.3
    assert _within(cal.p_tip_flag - TIP_FLAG, cal.cov_flag)
    with pytest.raises(EstimationError, match="at least 10 poses, got 5"):
        calibrate_face_pivot(poses[:5], face_id=1, flag=flag)


def test_probe_calibration_names_the_faces_never_calibrated(rig, flag):
    rng = np.random.default_rng(17)
    faces = []
    for k in (1, 2):
        T = pose_showing(rig, flag, rng, face_id=k)
        clouds = [plane_cloud(T.apply(TIP_FLAG), n, rng) for n in cone_normals()]
        faces.append(calibrate_face_three_planes(clouds, T, face_id=k, flag=flag))
    probe = calibrate_probe(faces, flag)
    assert probe.face_ids == (1, 2) and probe.flag_fingerprint == flag.fingerprint
    assert probe.method == "three_planes" and not probe.flag_measured
    assert probe.rms_mm == max(f.rms_mm for f in faces)
    with pytest.raises(
        EstimationError, match=r"face 5 was never calibrated \(calibrated faces: 1, 2\)"
    ):
        probe.tip_flag([1, 5])
    assert probe.usable_faces([1, 5, 2]) == (1, 2)
    p, cov = probe.tip_flag([1, 2])
    assert np.linalg.norm(p - TIP_FLAG) < 0.1
    assert np.trace(cov) < min(np.trace(f.cov_flag) for f in faces)
    with pytest.raises(EstimationError, match=r"more than once: \[1\]"):
        calibrate_probe([faces[0], faces[0]], flag)


def test_tip_spec_is_checked():
    with pytest.raises(InputError, match="positive radius"):
        TipSpec("ball")
    with pytest.raises(InputError, match="kind must be"):
        TipSpec("needle")


@pytest.mark.slow
def test_three_plane_covariance_matches_monte_carlo(rig, flag):
    rng = np.random.default_rng(5)
    T = pose_showing(rig, flag, rng, face_id=2)
    truth = flag.face(2).T_flag_face.inverse().apply(TIP_FLAG)
    errs = []
    for i in range(100):
        pose = _still_pose(rig, flag, flag, T, 2, rng)
        clouds = [plane_cloud(T.apply(TIP_FLAG), n, rng) for n in cone_normals()]
        cal = calibrate_face_three_planes(clouds, pose, face_id=2, flag=flag, rng=i)
        errs.append(cal.p_tip_face - truth)
    errs = np.array(errs)
    ratio = errs.std(axis=0) / np.sqrt(np.diag(cal.cov_face))
    assert np.all((ratio > 0.75) & (ratio < 1.25)), ratio
    d2 = np.einsum("ni,ij,nj->n", errs, np.linalg.inv(cal.cov_face), errs)
    assert 0.8 < d2.mean() / 3 < 1.2
