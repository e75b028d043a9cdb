"""Two-view triangulation from ideal normalised coordinates."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from probescan.errors import InputError
from probescan.geometry.triangulation import triangulate

K = np.array([[3636.0, 0.0, 800.0], [0.0, 3630.0, 600.0], [0.0, 0.0, 1.0]])



def _midpoint(xl, xr, R, t):
    return triangulate(xl, xr, R, t, K_left=K, K_right=K, method="midpoint").p


def _rig(yaw=-0.35, baseline=200.0, tilt=(0.0, 0.0)):
    """R_right_left, t_right_left of a right camera at +x, turned towards the left's axis."""
    R_left_right = Rotation.from_rotvec([tilt[0], yaw, tilt[1]]).as_matrix()
    R = R_left_right.T
    return R, -R @ np.array([baseline, 0.0, 0.0])


def _views(p, R, t):
    pr = p @ R.T + t
    return p[:, :2] / p[:, 2:], pr[:, :2] / pr[:, 2:]


def _reprojection_px(p, xl, xr, R, t, Kl=K, Kr=K):
    """Independent residual lengths (N, 2) in pixels."""
    ql, qr = _views(p, R, t)
    A_l, A_r = Kl[:2, :2], Kr[:2, :2]
    return np.stack(
        [np.linalg.norm((ql - xl) @ A_l.T, axis=1), np.linalg.norm((qr - xr) @ A_r.T, axis=1)],
        axis=1,
    )


def _points(rng, n, centre=(60.0, 0.0, 550.0), half=(100.0, 80.0, 100.0)):
    return np.asarray(centre) + rng.uniform(-1, 1, (n, 3)) * half


@settings(max_examples=30, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.floats(-0.6, -0.1),
    st.floats(50.0, 400.0),
    st.floats(-0.05, 0.05),
    st.floats(-0.05, 0.05),
)
def test_exact_recovery_without_noise(seed, yaw, baseline, tilt_x, tilt_z):
    rng = np.random.default_rng(seed)
    R, t = _rig(yaw, baseline, (tilt_x, tilt_z))
    p = _points(rng, 50)
    xl, xr = _views(p, R, t)
    np.testing.assert_allclose(_midpoint(xl, xr, R, t), p, atol=1e-7)
    tri = triangulate(xl, xr, R, t, K_left=K, K_right=K)
    optimal = triangulate(xl, xr, R, t, K_left=K, K_right=K, method="optimal")
    np.testing.assert_allclose(optimal.p, p, atol=1e-7)
    assert tri.valid.all() and tri.n_valid == 50
    np.testing.assert_allclose(tri.p, p, atol=1e-7)
    assert tri.reprojection_px.max() < 1e-7


def test_midpoint_is_halfway_along_the_common_perpendicular():
    rng = np.random.default_rng(1)
    R, t = _rig()
    xl, xr = _views(_points(rng, 200), R, t)
    xl = xl + rng.normal(0.0, 1e-3, xl.shape)  # rays that miss each other by ~1 mm
    p = _midpoint(xl, xr, R, t)
    a = np.c_[xl, np.ones(200)]
    b = np.c_[xr, np.ones(200)] @ R  # right rays in the left frame
    c = -R.T @ t
    foot_a = a * ((p * a).sum(1) / (a * a).sum(1))[:, None]
    foot_b = c + b * (((p - c) * b).sum(1) / (b * b).sum(1))[:, None]
    gap = foot_b - foot_a
    np.testing.assert_allclose(p, 0.5 * (foot_a + foot_b), atol=1e-9)
    np.testing.assert_allclose((gap * a).sum(1), 0.0, atol=1e-8)
    np.testing.assert_allclose((gap * b).sum(1), 0.0, atol=1e-8)
    assert np.median(np.linalg.norm(gap, axis=1)) > 0.1


def test_refined_never_reprojects_worse_than_linear_and_residuals_are_right():
    rng = np.random.default_rng(2)
    R, t = _rig()
    Kr = np.array([[1200.0, 0.5, 640.0], [0.0, 1210.0, 512.0], [0.0, 0.0, 1.0]])
    p_true = _points(rng, 3000)
    xl, xr = _views(p_true, R, t)
    xl = xl + rng.normal(0.0, 0.3 / K[0, 0], xl.shape)
    xr = xr + rng.normal(0.0, 0.3 / Kr[0, 0], xr.shape)
    p_lin = _midpoint(xl, xr, R, t)
    tri = triangulate(xl, xr, R, t, K_left=K, K_right=Kr)
    assert tri.valid.all()
    expected = _reprojection_px(tri.p, xl, xr, R, t, K, Kr)
    np.testing.assert_allclose(tri.reprojection_px, expected, rtol=1e-9, atol=1e-12)
    cost_ref = (tri.reprojection_px**2).sum(1)
    cost_lin = (_reprojection_px(p_lin, xl, xr, R, t, K, Kr) ** 2).sum(1)
    assert np.all(cost_ref <= cost_lin * (1 + 1e-12))
    assert cost_ref.mean() < 0.8 * cost_lin.mean()
    # one degree of freedom per point of 4 residuals is removed: E[cost] = (4 - 3) * 0.3^2
    assert cost_ref.mean() == pytest.approx(0.3**2, rel=0.1)


def test_refined_is_more_accurate_when_depths_differ():
    # the point is 3x nearer the left camera: the midpoint weighs the rays wrongly
    rng = np.random.default_rng(3)
    R, t = _rig(yaw=-1.0, baseline=500.0)
    p_true = _points(rng, 3000, centre=(0.0, 0.0, 150.0), half=(20.0, 20.0, 20.0))
    xl, xr = _views(p_true, R, t)
    xl = xl + rng.normal(0.0, 0.3 / K[0, 0], xl.shape)
    xr = xr + rng.normal(0.0, 0.3 / K[0, 0], xr.shape)
    rms_lin = np.sqrt(np.mean(np.sum((_midpoint(xl, xr, R, t) - p_true) ** 2, 1)))
    tri = triangulate(xl, xr, R, t, K_left=K, K_right=K)
    rms_ref = np.sqrt(np.mean(np.sum((tri.p - p_true) ** 2, 1)))
    assert rms_ref < 0.97 * rms_lin


def test_failures_are_flagged_not_returned():
    R, t = _rig()
    p = np.array([[0.0, 0.0, 500.0], [10.0, 5.0, -500.0], [0.0, 0.0, 600.0], [5.0, 5.0, 500.0]])
    xl, xr = _views(p, R, t)
    xr[2] = [np.nan, 0.0]  # an undistortion failure upstream
    tri = triangulate(xl, xr, R, t, K_left=K, K_right=K)
    np.testing.assert_array_equal(tri.valid, [True, False, False, True])
    assert np.all(np.isnan(tri.p[~tri.valid])) and np.all(np.isnan(tri.reprojection_px[1:3]))
    np.testing.assert_allclose(tri.p[tri.valid], p[[0, 3]], atol=1e-8)
    with pytest.raises(ValueError):
        tri.p[0, 0] = 1.0


def test_parallel_rays_give_nan():
    R, t = np.eye(3), np.array([-100.0, 0.0, 0.0])  # parallel cameras
    x = np.array([[0.1, 0.2], [0.0, 0.0]])
    p = _midpoint(x, x, R, t)  # equal coordinates: a point at infinity
    assert np.all(np.isnan(p))
    tri = triangulate(x, x, R, t, K_left=K, K_right=K)
    assert not tri.valid.any()


def test_shapes_are_checked_and_inputs_kept():
    R, t = _rig()
    xl = np.zeros((3, 2))
    with pytest.raises(InputError, match="x_right"):
        _midpoint(xl, np.zeros((4, 2)), R, t)
    with pytest.raises(InputError, match=r"shape \(N, 2\)"):
        _midpoint(np.zeros((3, 3)), np.zeros((3, 3)), R, t)
    rng = np.random.default_rng(4)
    xl, xr = _views(_points(rng, 5), R, t)
    xl_before, xr_before = xl.copy(), xr.copy()
    triangulate(xl, xr, R, t, K_left=K, K_right=K)
    np.testing.assert_array_equal(xl, xl_before)
    np.testing.assert_array_equal(xr, xr_before)


def test_an_unknown_method_is_refused():
    xl, xr = np.zeros((1, 2)), np.zeros((1, 2))
    with pytest.raises(ValueError, match="unknown triangulation method"):
        triangulate(xl, xr, np.eye(3), np.array([-100.0, 0, 0]), K_left=K, K_right=K,
                    method="dlt")  # fmt: skip
