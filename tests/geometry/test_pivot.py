"""Pivot calibration: exact recovery, covariance against Monte Carlo, refusals with figures."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from probescan.errors import EstimationError, FrameMismatchError, IllConditionedError
from probescan.geometry.pivot import pivot_calibration
from probescan.geometry.transform import RigidTransform

TIP = np.array([1.5, -2.0, -160.0])
PIVOT = np.array([20.0, 30.0, 700.0])


def _poses(rng, n=20, tilt_deg=25.0, noise_mm=0.0, spin_only=False):
    out = []
    for _ in range(n):
        if spin_only:
            rv = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        else:
            rv = np.r_[rng.uniform(-1, 1, 2) * np.deg2rad(tilt_deg), rng.uniform(-np.pi, np.pi)]
        R = Rotation.from_rotvec(rv).as_matrix()
        t = PIVOT - R @ TIP + rng.normal(0, noise_mm, 3)
        out.append(RigidTransform(R, t, "world", "flag"))
    return out


def test_exact_poses_give_the_tip_and_pivot():
    cal = pivot_calibration(_poses(np.random.default_rng(0)))
    np.testing.assert_allclose(cal.p_tip_local, TIP, atol=1e-9)
    np.testing.assert_allclose(cal.p_pivot_fixed, PIVOT, atol=1e-9)
    assert cal.rms_mm < 1e-9
    assert (cal.frame_local, cal.frame_fixed) == ("flag", "world")
    assert cal.rotation_span_deg > 15


def test_covariance_matches_monte_carlo():
    rng = np.random.default_rng(1)
    tips = []
    for _ in range(300):
        cal = pivot_calibration(_poses(rng, noise_mm=0.05))
        tips.append(cal.p_tip_local)
    ratio = np.std(tips, axis=0) / np.sqrt(np.diag(cal.cov_tip))
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
    assert 0.05 * 0.8 < cal.rms_mm / np.sqrt(3) < 0.05 * 1.25


def test_too_few_poses_is_refused_with_the_count():
    with pytest.raises(EstimationError, match="at least 10 poses, got 6"):
        pivot_calibration(_poses(np.random.default_rng(2), n=6))


def test_too_little_rotation_is_refused_with_the_angle():
    rng = np.random.default_rng(3)
    poses = []
    for _ in range(12):
        R = Rotation.from_rotvec(rng.uniform(-1, 1, 3) * np.deg2rad(3)).as_matrix()
        poses.append(RigidTransform(R, PIVOT - R @ TIP, "world", "flag"))
    with pytest.raises(IllConditionedError, match=r"at most \d+\.\d deg \(need at least 15 deg\)"):
        pivot_calibration(poses)


def test_a_spin_about_one_axis_is_refused():
    with pytest.raises(IllConditionedError, match="one axis only"):
        pivot_calibration(_poses(np.random.default_rng(4), spin_only=True))


def test_mixed_frames_are_refused():
    poses = _poses(np.random.default_rng(5))
    poses[3] = poses[3].relabel("world", "face1")
    with pytest.raises(FrameMismatchError):
        pivot_calibration(poses)
