"""Stereo tracking of the flag from detections made from the virtual rig's truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from probescan.errors import EstimationError
from probescan.flag.model import FaceModel, FlagModel, nominal_flag
from probescan.flag.records import FaceDetection
from probescan.flag.tracking import pair_faces, track_flag, track_flag_details
from probescan.geometry.transform import RigidTransform
from probescan.sim import flag as sf
from probescan.sim import flag_probe
from probescan.sim.rig import paper_rig


@pytest.fixture(scope="module")
def rig():
    return paper_rig()


@pytest.fixture(scope="module")
def flag():
    return nominal_flag()


@pytest.fixture(scope="module")
def scenes(rig, flag):
    """Poses with their true corners (hand included), by ray casting only."""
    out = []
    for pose in flag_probe.probe_poses(rig, flag, 12, seed=21):
        objects = flag_probe.probe_objects(flag, pose.T_world_flag, grip=pose.grip)
        _, q, vis = sf.flag_truth(rig, flag, pose.T_world_flag, objects)
        out.append((pose, q, vis))
    return out


def _detections(flag, q, vis, which, *, noise_px=0.0, rng=None, min_corners=8, quality=1.0):
    out = []
    for k, face in enumerate(flag.faces):
        m = vis[which, k]
        if m.sum() < min_corners:
            continue
        qq = q[which, k, m].copy()
        if noise_px:
            qq += rng.normal(0, noise_px, qq.shape)
        out.append(
            FaceDetection(
                face.face_id, qq, face.grid_ij[m], quality, True, "", noise_px, np.zeros((3, 2))
            )
        )
    return out


def _multi_face(scenes, flag, n_faces=2):
    for pose, q, vis in scenes:
        common = [k for k in range(7) if vis[0, k].sum() >= 8 and vis[1, k].sum() >= 8]
        if len(common) >= n_faces:
            return pose, q, vis
    pytest.skip(f"no pose with {n_faces} common faces")  # pragma: no cover


def _err(T_est: RigidTransform, T_true: RigidTransform) -> tuple[float, float]:
    angle = np.degrees(Rotation.from_matrix(T_est.R @ T_true.R.T).magnitude())
    return float(np.linalg.norm(T_est.t - T_true.t)), float(angle)


def test_noise_free_detections_give_the_exact_pose(rig, flag, scenes):
    for pose, q, vis in scenes:
        left, right = _detections(flag, q, vis, 0), _detections(flag, q, vis, 1)
        result = track_flag(left, right, rig.stereo, flag)
        d_mm, d_deg = _err(result.T_world_flag, pose.T_world_flag)
        assert d_mm < 1e-6 and d_deg < 1e-7
        assert result.fit_rms_mm < 1e-6 and result.reprojection_rms_px < 1e-6
        assert result.T_world_flag.dst == "world" and result.T_world_flag.src == "flag"
        assert len(result.p_world) == len(result.p_flag) == len(result.residuals_mm)


def test_monte_carlo_pose_accuracy_and_residuals(rig, flag, scenes):
    """With 0.05 px corner noise the pose is unbiased, its error scales with the noise,
    and the fit RMS is what the triangulation noise predicts (a few hundredths of a mm)."""
    pose, q, vis = scenes[0]
    rng = np.random.default_rng(1)
    stats = {}
    for sigma in (0.05, 0.1):
        t_err, r_err, fit = [], [], []
        for _ in range(150):
            left = _detections(flag, q, vis, 0, noise_px=sigma, rng=rng)
            right = _detections(flag, q, vis, 1, noise_px=sigma, rng=rng)
            result = track_flag(left, right, rig.stereo, flag)
            t_err.append(result.T_world_flag.t - pose.T_world_flag.t)
            r_err.append(_err(result.T_world_flag, pose.T_world_flag)[1])
            fit.append(result.fit_rms_mm)
            # the reprojection residual of a point triangulated from two noisy pixels
            # is about sigma / sqrt(2) per image, so its RMS is below sigma
            assert result.reprojection_rms_px < 2 * sigma
        t_err = np.array(t_err)
        stats[sigma] = (np.sqrt(np.mean(np.sum(t_err**2, axis=1))), np.median(fit))
        # unbiased: the mean error is well inside its standard error
        se = t_err.std(axis=0) / np.sqrt(len(t_err))
        assert np.all(np.abs(t_err.mean(axis=0)) < 4 * se + 1e-4)
        assert np.sqrt(np.mean(np.square(r_err))) < 0.02 * sigma / 0.05
    assert stats[0.05][0] < 0.05
    assert 0.005 < stats[0.05][1] < 0.05
    assert stats[0.1][0] / stats[0.05][0] == pytest.approx(2.0, rel=0.25)
    assert stats[0.1][1] / stats[0.05][1] == pytest.approx(2.0, rel=0.15)


def test_faces_pair_by_id_and_corners_by_grid_index(rig, flag, scenes):
    pose, q, vis = _multi_face(scenes, flag)
    left, right = _detections(flag, q, vis, 0), _detections(flag, q, vis, 1)
    # shuffle the right image's corners: pairing is by grid index, not by order
    rng = np.random.default_rng(0)
    shuffled = []
    for d in right:
        perm = rng.permutation(len(d.q_px))
        shuffled.append(dataclasses.replace(d, q_px=d.q_px[perm], grid_ij=d.grid_ij[perm]))
    pairs = pair_faces(left, shuffled[::-1], flag)
    assert [p.face_id for p in pairs] == sorted(p.face_id for p in pairs)
    for p in pairs:
        k = p.face_id - 1
        rows = flag.faces[k].corner_index(p.grid_ij)
        assert np.allclose(p.q_left_px, q[0, k, rows]) and np.allclose(p.q_right_px, q[1, k, rows])
    result = track_flag(left, shuffled, rig.stereo, flag)
    assert _err(result.T_world_flag, pose.T_world_flag)[0] < 1e-6


def test_a_face_with_the_wrong_id_is_rejected_and_reported(rig, flag, scenes):
    pose, q, vis = _multi_face(scenes, flag, 2)
    rng = np.random.default_rng(2)
    left = _detections(flag, q, vis, 0, noise_px=0.05, rng=rng)
    right = _detections(flag, q, vis, 1, noise_px=0.05, rng=rng)
    common = sorted({d.face_id for d in left} & {d.face_id for d in right})
    # a third face seen in both images, read as a face that is not in view
    k = common[0] - 1
    unseen = next(f for f in range(1, 8) if f not in {d.face_id for d in left + right})
    wrong = [
        dataclasses.replace(d, face_id=unseen, quality=0.5)
        for d in _detections(flag, q, vis, 0, noise_px=0.05, rng=rng)
        if d.face_id == k + 1
    ]
    wrong_r = [
        dataclasses.replace(d, face_id=unseen, quality=0.5)
        for d in _detections(flag, q, vis, 1, noise_px=0.05, rng=rng)
        if d.face_id == k + 1
    ]
    tracking = track_flag_details(left + wrong, right + wrong_r, rig.stereo, flag)
    assert unseen in tracking.common_ids
    assert [f for f, _ in tracking.rejected] == [unseen]
    assert "disagrees" in tracking.rejected[0][1]
    assert unseen not in tracking.pose.face_ids
    d_mm, d_deg = _err(tracking.pose.T_world_flag, pose.T_world_flag)
    assert d_mm < 0.1 and d_deg < 0.05


def test_a_grid_shifted_by_one_square_is_rejected(rig, flag, scenes):
    pose, q, vis = _multi_face(scenes, flag, 2)
    rng = np.random.default_rng(3)
    left = _detections(flag, q, vis, 0, noise_px=0.05, rng=rng, quality=0.9)
    right = _detections(flag, q, vis, 1, noise_px=0.05, rng=rng, quality=0.9)
    common = sorted({d.face_id for d in left} & {d.face_id for d in right})
    bad = common[-1]
    nx = flag.layout.grid_shape[0]

    def shift(dets):
        out = []
        for d in dets:
            if d.face_id == bad:
                keep = d.grid_ij[:, 0] < nx - 1
                d = dataclasses.replace(
                    d,
                    q_px=d.q_px[keep],
                    grid_ij=d.grid_ij[keep] + [1, 0],
                    quality=0.5,
                )
            out.append(d)
        return out

    tracking = track_flag_details(shift(left), shift(right), rig.stereo, flag)
    assert bad in [f for f, _ in tracking.rejected]
    assert _err(tracking.pose.T_world_flag, pose.T_world_flag)[0] < 0.1


def test_a_mismatched_corner_is_dropped_by_its_reprojection(rig, flag, scenes):
    pose, q, vis = scenes[0]
    left, right = _detections(flag, q, vis, 0), _detections(flag, q, vis, 1)
    common = {d.face_id for d in left} & {d.face_id for d in right}
    n = next(n for n, d in enumerate(right) if d.face_id in common)
    d = right[n]
    qq = d.q_px.copy()
    qq[[0, 6]] = qq[[6, 0]]  # two corners (diagonal neighbours) swapped in one image only
    right = [*right[:n], dataclasses.replace(d, q_px=qq), *right[n + 1 :]]
    tracking = track_flag_details(left, right, rig.stereo, flag)
    assert tracking.dropped_corners == 2
    assert _err(tracking.pose.T_world_flag, pose.T_world_flag)[0] < 1e-6


def test_no_common_face_is_a_clear_error(rig, flag, scenes):
    pose, q, vis = scenes[0]
    left = _detections(flag, q, vis, 0)
    with pytest.raises(EstimationError, match=r"no face .* both images .*left \[.*right \[\]"):
        track_flag(left, [], rig.stereo, flag)
    rejected = [dataclasses.replace(d, accepted=False, reason="bad grid") for d in left]
    right = _detections(flag, q, vis, 1)
    with pytest.raises(EstimationError, match="no face"):
        track_flag(left, [dataclasses.replace(d, accepted=False) for d in right], rig.stereo, flag)
    with pytest.raises(EstimationError, match="no face"):
        track_flag(rejected, right, rig.stereo, flag)


def test_a_face_accepted_twice_in_one_image_is_ambiguous_and_unused(rig, flag, scenes):
    pose, q, vis = _multi_face(scenes, flag, 2)
    left, right = _detections(flag, q, vis, 0), _detections(flag, q, vis, 1)
    common = sorted({d.face_id for d in left} & {d.face_id for d in right})
    twin = next(d for d in left if d.face_id == common[0])
    tracking = track_flag_details([*left, twin], right, rig.stereo, flag)
    assert common[0] not in tracking.pose.face_ids
    assert set(tracking.pose.face_ids) == set(common[1:])


def test_the_model_s_corners_not_the_nominal_design_are_used(rig, flag, scenes):
    """A measured flag whose faces sit elsewhere: the pose follows the model's corners."""
    pose, q, vis = scenes[0]
    shift = RigidTransform(np.eye(3), [0.0, 0.0, 0.5], "flag", "flag")
    faces = tuple(
        FaceModel(f.face_id, shift @ f.T_flag_face, f.grid_ij, shift.apply(f.p_flag))
        for f in flag.faces
    )
    measured = FlagModel(faces, flag.layout, flag.side_mm, flag.height_mm, measured=True)
    left, right = _detections(flag, q, vis, 0), _detections(flag, q, vis, 1)
    result = track_flag(left, right, rig.stereo, measured)
    expected = pose.T_world_flag @ shift.inverse()
    assert _err(result.T_world_flag, expected)[0] < 1e-6
