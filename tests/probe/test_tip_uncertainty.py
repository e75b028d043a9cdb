"""The tip's predicted covariance with all its parts (corner noise, tip calibration, rig
calibration, flag model) against Monte Carlo: every source drawn afresh per trial."""

from __future__ import annotations

import numpy as np
import pytest
from probe_scenes import TIP_FLAG, pose_showing
from scipy.spatial.transform import Rotation

from probescan.flag.model import FaceModel, FlagModel
from probescan.probe.measure import MeasureLimits, measure_tip
from probescan.probe.pose import ModelUncertainty, RigUncertainty
from probescan.probe.synthetic import observe_flag, visible_faces
from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe

SIGMA_PX = 0.03
TIP_STD_MM = 0.004
RIG = RigUncertainty(focal_px=0.8, principal_px=0.5, rotation_rad=4e-5, translation_mm=0.03)
MODEL = ModelUncertainty(rotation_rad=2e-4, translation_mm=0.004)
NO_LIMITS = MeasureLimits(max_tip_std_mm=np.inf)
TRIALS = 250


def _calibration(flag, p_tip_flag):
    faces = []
    cov = np.eye(3) * TIP_STD_MM**2
    for face in flag.faces:
        T_face_flag = face.T_flag_face.inverse()
        faces.append(
            FaceTipCalibration(
                face.face_id, "three_planes", T_face_flag.apply(p_tip_flag), cov,
                np.array(p_tip_flag), cov, 0.0, (), 60.0, 0,
            )
        )  # fmt: skip
    return calibrate_probe(faces, flag)


def _moved_faces(flag, rng):
    """The flag as it is: each face moved rigidly about its centre, drawn from MODEL."""
    faces = []
    for f in flag.faces:
        c = f.p_flag.mean(axis=0)
        dR = Rotation.from_rotvec(rng.normal(0, MODEL.rotation_rad, 3)).as_matrix()
        p = (f.p_flag - c) @ dR.T + c + rng.normal(0, MODEL.translation_mm, 3)
        faces.append(FaceModel(f.face_id, f.T_flag_face, f.grid_ij, p))
    return FlagModel(tuple(faces), flag.layout, flag.side_mm, flag.height_mm, name=flag.name)


def _trials(rig, flag, mode, rng, *, model):
    T = pose_showing(rig, flag, rng, n_faces=2)
    faces = visible_faces(rig, flag, T)
    truth = T.apply(TIP_FLAG)
    errors, d2, last = [], [], None
    for _ in range(TRIALS):
        true_rig = RIG.perturbed(rig, rng.normal(0.0, 1.0, 14) * RIG.stds())
        true_flag = _moved_faces(flag, rng) if model else flag
        obs = observe_flag(true_rig, true_flag, T, sigma_px=SIGMA_PX, rng=rng, face_ids=faces)
        cal = _calibration(flag, TIP_FLAG + rng.normal(0.0, TIP_STD_MM, 3))
        m = measure_tip(
            obs, rig, flag, cal, sigma_px=SIGMA_PX, limits=NO_LIMITS, mode=mode,
            rig_uncertainty=RIG, model_uncertainty=MODEL if model else None,
        )  # fmt: skip
        e = m.p_world - truth
        errors.append(e)
        d2.append(float(e @ np.linalg.solve(m.cov, e)))
        last = m
    return np.array(errors), np.array(d2), last


@pytest.mark.parametrize("mode,model", [("joint", True), ("per_face", False)])
def test_predicted_tip_covariance_covers_every_source(rig, flag, mode, model):
    rng = np.random.default_rng(11 if model else 12)
    errors, d2, m = _trials(rig, flag, mode, rng, model=model)
    # each source matters: the rig and the calibration are not small beside the noise
    assert np.trace(m.cov_rig) > 0.3 * np.trace(m.cov_tracking)
    assert np.trace(m.cov_calibration) > 0.05 * np.trace(m.cov_tracking)
    if model:
        assert np.trace(m.cov_model) > 0.1 * np.trace(m.cov_tracking)
    else:
        assert np.trace(m.cov_model) == 0.0
    ratio = errors.std(axis=0) / np.sqrt(np.diag(m.cov))
    assert np.all((ratio > 0.8) & (ratio < 1.2)), ratio
    # chi-square with 3 degrees of freedom: mean 3, 95th percentile 7.81
    assert 3 * 0.8 < d2.mean() < 3 * 1.2, d2.mean()
    assert 6.0 < np.percentile(d2, 95) < 10.0, np.percentile(d2, 95)


def test_the_noise_alone_is_not_enough(rig, flag):
    # the same errors against the corner noise's covariance alone: far outside
    rng = np.random.default_rng(13)
    errors, _, m = _trials(rig, flag, "joint", rng, model=True)
    d2 = np.einsum("ni,ij,nj->n", errors, np.linalg.inv(m.cov_tracking), errors)
    assert np.percentile(d2, 95) > 12.0


def test_a_press_over_the_limit_names_its_faces_and_angles(rig, flag):
    rng = np.random.default_rng(14)
    T = pose_showing(rig, flag, rng, n_faces=1)
    face = visible_faces(rig, flag, T)[0]
    obs = observe_flag(rig, flag, T, sigma_px=0.1, rng=rng, face_ids=(face,))
    m = measure_tip(obs, rig, flag, _calibration(flag, TIP_FLAG), sigma_px=0.1)
    assert not m.accepted
    assert f"faces {face} at " in m.reason and "> 0.02 mm" in m.reason
    left, right = m.view_angles_deg[face]
    assert f"{left:.0f}/{right:.0f} deg" in m.reason
    assert 0.0 <= left < 90.0 and 0.0 <= right < 90.0
    lifted = measure_tip(obs, rig, flag, _calibration(flag, TIP_FLAG), sigma_px=0.1,
                         limits=MeasureLimits(max_tip_std_mm=1.0))  # fmt: skip
    assert lifted.accepted
