"""A tip's sensitivities to the errors it shares with other presses: the tip calibration of
each face, the rig, the flag model. They reproduce the covariance parts, and a source's
error moves the tip as they say."""

from __future__ import annotations

import numpy as np
import pytest
from probe_scenes import TIP_FLAG, pose_showing

from probescan.probe.measure import SHARED_RIG, SHARED_TIP, MeasureLimits, measure_tip
from probescan.probe.pose import ModelUncertainty, RigUncertainty
from probescan.probe.synthetic import observe_flag, perturbed_flag
from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe

SIGMA_PX = 0.03
RIG = RigUncertainty(focal_px=0.8, principal_px=0.5, rotation_rad=4e-5, translation_mm=0.03)
MODEL = ModelUncertainty(rotation_rad=2e-4, translation_mm=0.004)
NO_LIMITS = MeasureLimits(max_tip_std_mm=np.inf)


def _calibration(flag, errors=None):
    """Every face calibrated at TIP_FLAG (plus ``errors[k]``), each with its own covariance."""
    faces = []
    for face in flag.faces:
        k = face.face_id
        cov = np.diag([1.0, 2.0, 3.0]) * (0.002 + 0.0005 * k) ** 2
        p = TIP_FLAG + (np.zeros(3) if errors is None else errors[k])
        faces.append(FaceTipCalibration(k, "three_planes", face.T_flag_face.inverse().apply(p),
                                        cov, p, cov, 0.0, (), 60.0, 0))  # fmt: skip
    return calibrate_probe(faces, flag)


def _rig_cov(rng):
    """A full 24-parameter rig covariance with correlations (distortion terms included)."""
    A = rng.normal(size=(24, 24)) * np.r_[np.full(8, 0.3), np.full(3, 2e-5), np.full(3, 0.01),
                                          np.full(10, 1e-4)][:, None]  # fmt: skip
    return A @ A.T / 24


def _shared_sum(m):
    return sum(e.tip_cov for e in m.shared_errors.values())


@pytest.mark.parametrize("rig_unc", ["stds", "covariance"])
def test_per_face_sensitivities_reproduce_the_calibration_and_rig_parts(rig, flag, rig_unc):
    rng = np.random.default_rng(5)
    unc = RIG if rig_unc == "stds" else RigUncertainty.from_covariance(_rig_cov(rng))
    T = pose_showing(rig, flag, rng, n_faces=2)
    obs = observe_flag(rig, flag, T, sigma_px=SIGMA_PX, rng=rng)
    m = measure_tip(obs, rig, flag, _calibration(flag), sigma_px=SIGMA_PX, limits=NO_LIMITS,
                    mode="per_face", rig_uncertainty=unc)  # fmt: skip
    assert len(m.face_ids) >= 2
    assert set(m.shared_errors) == {SHARED_TIP.format(k) for k in m.face_ids} | {SHARED_RIG}
    assert m.shared_errors[SHARED_RIG].sensitivity.shape == (3, unc.stds().size)
    cal = sum(e.tip_cov for name, e in m.shared_errors.items() if name != SHARED_RIG)
    tol = 1e-9 * np.trace(m.cov_calibration)
    assert np.trace(m.cov_calibration) > 1e-6
    assert np.allclose(cal, m.cov_calibration, atol=tol, rtol=0)
    tol = 1e-9 * np.trace(m.cov_rig)
    assert np.allclose(m.shared_errors[SHARED_RIG].tip_cov, m.cov_rig, atol=tol, rtol=0)
    parts = m.cov_calibration + m.cov_rig
    assert np.allclose(_shared_sum(m), parts, atol=1e-9 * np.trace(parts), rtol=0)


def test_joint_sensitivities_reproduce_calibration_rig_and_model_parts(rig, flag):
    """A measured flag: every calibrated face's tip enters (weighted), and each seen face's
    place in the model."""
    rng = np.random.default_rng(6)
    measured = perturbed_flag(flag, rng)
    cal = _calibration(measured)
    assert cal.flag_measured
    T = pose_showing(rig, measured, rng, n_faces=2)
    obs = observe_flag(rig, measured, T, sigma_px=SIGMA_PX, rng=rng)
    m = measure_tip(obs, rig, measured, cal, sigma_px=SIGMA_PX, limits=NO_LIMITS, mode="joint",
                    rig_uncertainty=RIG, model_uncertainty=MODEL)  # fmt: skip
    parts = m.cov_calibration + m.cov_rig + m.cov_model
    assert np.trace(m.cov_model) > 0
    assert {SHARED_TIP.format(k) for k in range(1, 8)} <= set(m.shared_errors)
    assert any(name.startswith("model:") for name in m.shared_errors)
    assert np.allclose(_shared_sum(m), parts, atol=1e-9 * np.trace(parts), rtol=0)


def test_a_face_calibration_error_moves_the_tip_as_its_sensitivity_says(rig, flag):
    rng = np.random.default_rng(7)
    T = pose_showing(rig, flag, rng, n_faces=2)
    obs = observe_flag(rig, flag, T, sigma_px=SIGMA_PX, rng=rng)
    base = measure_tip(obs, rig, flag, _calibration(flag), sigma_px=SIGMA_PX, limits=NO_LIMITS,
                       mode="per_face")  # fmt: skip
    errors = {k: rng.normal(0.0, 0.01, 3) for k in range(1, 8)}
    moved = measure_tip(obs, rig, flag, _calibration(flag, errors), sigma_px=SIGMA_PX,
                        limits=NO_LIMITS, mode="per_face")  # fmt: skip
    predicted = sum(base.shared_errors[SHARED_TIP.format(k)].sensitivity @ errors[k]
                    for k in base.face_ids)  # fmt: skip
    # first order: the fusion's weights move a little with the tips (their lever arms)
    assert np.linalg.norm(predicted) > 1e-3
    miss = np.linalg.norm(moved.p_world - base.p_world - predicted)
    assert miss < 0.02 * np.linalg.norm(predicted)
