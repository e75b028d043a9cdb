"""Reconstruction on synthetic two-view maps: points, residuals, warnings, outliers, noise.

The views come from :func:`test_matching.synthetic_views` (the paper's rig binned 4x, a
known plane or a disc in front of a wall, (u, v) computed from the projector's model).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_matching import DISC_SCENE, PLANE, scene_points, synthetic_views

from probescan.camera.model import StereoRig
from probescan.camera.stereo import epipolar_distance_px, triangulate_pixels
from probescan.errors import EstimationError, InputError
from probescan.geometry.transform import RigidTransform
from probescan.sim.rig import ProjectorConfig, paper_rig
from probescan.structured_light.cloud import (
    grid_outliers,
    local_noise,
    small_clusters,
    statistical_outliers,
)
from probescan.structured_light.reconstruct import (
    CalibrationWarning,
    reconstruct,
)
from probescan.structured_light.two_direction import match_two_direction


@pytest.fixture(scope="module")
def sim():
    return paper_rig(binning=4)


@pytest.fixture(scope="module")
def plane_views(sim):
    return synthetic_views(sim)


def plane_distance_mm(p: np.ndarray, surface=PLANE[0]) -> np.ndarray:
    n = np.asarray(surface.normal, float)
    n /= np.linalg.norm(n)
    return (p - np.asarray(surface.point, float)) @ n


@pytest.mark.parametrize("mode", ["two-direction", "one-direction"])
def test_reconstruct_recovers_the_plane(sim, plane_views, mode):
    left, right = plane_views
    if mode == "one-direction":
        left, right = synthetic_views(sim, directions=("columns",))
    result = reconstruct(left, right, sim.stereo)
    assert result.mode == mode  # "auto" chose it from the maps
    assert len(result.cloud) > 100_000
    assert np.abs(plane_distance_mm(result.cloud.p)).max() < 1e-3
    assert result.median_epipolar_px < 1e-3
    assert result.warnings == ()
    assert sum(result.removed.values()) == result.n_matches - len(result.cloud)
    assert result.cloud.quality.min() > 0.5  # full modulation, no residual
    steps = {"matching", "epipolar", "triangulating", "filtering"}
    assert set(result.timings_s) == steps | ({"smoothing"} if mode == "two-direction" else set())


def test_reconstruct_keeps_only_true_points_of_a_disc_before_a_wall(sim):
    for directions in (("columns", "rows"), ("columns",)):
        left, right = synthetic_views(sim, DISC_SCENE, directions=directions)
        cloud = reconstruct(left, right, sim.stereo).cloud
        # the left pixel of each point sees that very point
        q_left = sim.stereo.left.project(cloud.p)
        p_true, _ = scene_points(sim, "left", q_left, DISC_SCENE)
        assert np.linalg.norm(cloud.p - p_true, axis=1).max() < 1e-3, directions


def test_codes_mode_for_pure_gray_codes():
    coarse = paper_rig(binning=2, projector=ProjectorConfig(width_px=256, height_px=192))
    left, right = synthetic_views(coarse, integer=True)
    result = reconstruct(left, right, coarse.stereo)
    assert result.mode == "codes"
    assert result.median_epipolar_px < 0.3
    # centroids of 3-4 px footprints cut into whole pixels: ~0.2 px of disparity, and a
    # pixel of disparity is ~0.9 mm of depth on this rig binned 2x
    assert np.median(np.abs(plane_distance_mm(result.cloud.p))) < 0.3


def test_a_calibration_that_does_not_fit_is_reported(sim, plane_views):
    """The right camera turned by 0.3 deg about x after calibration: rows shift ~10 px."""
    rig = sim.stereo
    turn = Rotation.from_rotvec([np.radians(0.3), 0.0, 0.0]).as_matrix()
    T = rig.T_right_left
    wrong = StereoRig(rig.left, rig.right, RigidTransform(turn @ T.R, T.t, T.dst, T.src))
    with pytest.warns(CalibrationWarning, match=r"median \d+\.\d\d px from their epipolar"):
        result = reconstruct(*plane_views, wrong)
    assert [w.code for w in result.warnings] == ["calibration_mismatch"]
    assert result.median_epipolar_px > 2.0
    assert f"{result.median_epipolar_px:.2f} px" in result.warnings[0].message
    assert len(result.cloud) > 0.9 * result.n_matches  # points kept, with the warning


def test_swapped_cameras_are_refused(sim, plane_views):
    """Two directions: the matches miss their epipolar lines as given, meet them swapped."""
    left, right = plane_views
    with pytest.raises(EstimationError, match=r"left and right are swapped: .* px with the"):
        reconstruct(right, left, sim.stereo)


def test_one_camera_twice_is_refused(sim, plane_views):
    left, _ = plane_views
    with pytest.raises(EstimationError, match="one camera's images given for both"):
        reconstruct(left, left, sim.stereo)


def test_few_matches_are_reported(sim, plane_views):
    """Cameras that see different parts of the projection (u shifted by 950 px)."""
    left, right = plane_views
    elsewhere = dataclasses.replace(right, u=right.u + np.float32(950.0))
    with pytest.warns(UserWarning) as caught:  # the few matches are also wrong ones
        result = reconstruct(left, elsewhere, sim.stereo, mode="two-direction")
    assert "few_matches" in [w.code for w in result.warnings]
    pattern = r"only \d+ of \d+ decoded left pixels found a match"
    assert any(re.search(pattern, str(w.message)) for w in caught)


def test_median_epipolar_error_is_that_of_the_camera_layer(sim, plane_views):
    rig = sim.stereo
    turn = Rotation.from_rotvec([np.radians(0.2), 0.0, 0.0]).as_matrix()
    T = rig.T_right_left
    wrong = StereoRig(rig.left, rig.right, RigidTransform(turn @ T.R, T.t, T.dst, T.src))
    with pytest.warns(CalibrationWarning):
        result = reconstruct(*plane_views, wrong, max_reprojection_px=100.0)
    # all the matches, through the camera layer's own function
    m = match_two_direction(*plane_views)
    expected = np.median(epipolar_distance_px(wrong, m.q_left_px, m.q_right_px))
    assert result.median_epipolar_px == pytest.approx(expected, rel=0.02)


def test_maps_of_another_size_than_the_rig_are_refused(sim, plane_views):
    left, right = plane_views
    cut = dataclasses.replace(
        right, **{f.name: getattr(right, f.name)[:-1] for f in dataclasses.fields(right)}
    )
    with pytest.raises(InputError, match=r"right maps: are 400x299 but the rig's right"):
        reconstruct(left, cut, sim.stereo)


def test_nothing_decoded_is_an_estimation_error(sim, plane_views):
    left, right = plane_views
    empty = dataclasses.replace(right, valid=np.zeros_like(right.valid))
    with pytest.raises(EstimationError, match="no pixel is decoded"):
        reconstruct(left, empty, sim.stereo)


def test_wrong_matches_are_removed_as_outliers(sim, plane_views):
    """Fringe-order errors (u off by a period) in spots and single pixels of the left map."""
    left, right = plane_views
    u = left.u.copy()
    rng = np.random.default_rng(7)
    rows, cols = np.nonzero(left.valid[5:-5, 5:-5])
    pick = rng.choice(rows.size, 400, replace=False)
    for k, (r, c) in enumerate(zip(rows[pick] + 5, cols[pick] + 5, strict=True)):
        size = 1 if k % 2 else 3  # lone pixels and 3 x 3 spots
        u[r : r + size, c : c + size] += 16.0
    bad = dataclasses.replace(left, u=u)
    # the raw maps (no smoothing) reach the outlier filters with the wrong values
    result = reconstruct(bad, right, sim.stereo, smoothing_window_px=1)
    assert np.abs(plane_distance_mm(result.cloud.p)).max() < 1e-3
    assert result.removed["isolated"] + result.removed["small_clusters"] > 1000
    # without the neighbour filters the wrong points stay
    raw = reconstruct(bad, right, sim.stereo, outlier_filter="off", smoothing_window_px=1)
    assert np.abs(plane_distance_mm(raw.cloud.p)).max() > 1.0
    tree = reconstruct(bad, right, sim.stereo, outlier_filter="spacing", smoothing_window_px=1)
    assert np.abs(plane_distance_mm(tree.cloud.p)).max() < 1e-3
    # the smoothing drops every window holding a jump: the wrong pixels never match
    smoothed = reconstruct(bad, right, sim.stereo, outlier_filter="off")
    assert np.abs(plane_distance_mm(smoothed.cloud.p)).max() < 1e-3


# ----------------------------------------------------------------------------- triangulation
def test_the_optimal_method_is_the_reprojection_optimum(sim):
    rig = sim.stereo
    rng = np.random.default_rng(11)
    p = rng.uniform([-80, -60, 600], [80, 60, 800], (3000, 3))
    q_left = rig.left.project(p) + rng.normal(0, 0.7, (3000, 2))
    q_right = rig.right.project(rig.T_right_left.apply(p)) + rng.normal(0, 0.7, (3000, 2))
    fast = triangulate_pixels(rig, q_left, q_right, method="optimal")
    slow = triangulate_pixels(rig, q_left, q_right)
    both = fast.valid & slow.valid
    assert both.sum() > 2900 and fast.valid.sum() == both.sum()
    # equal to the interpolation of the cached pixel grid (1e-5 px on this 4x binned rig)
    assert np.abs(fast.p[both] - slow.p[both]).max() < 1e-4
    assert np.abs(fast.reprojection_px[both] - slow.reprojection_px[both]).max() < 1e-4
    exact = triangulate_pixels(
        rig, rig.left.project(p), rig.right.project(rig.T_right_left.apply(p)), method="optimal"
    )
    assert np.abs(exact.p - p)[exact.valid].max() < 1e-4


def test_the_optimal_method_marks_points_outside_the_images(sim):
    rig = sim.stereo
    p = np.array([[0.0, 0.0, 700.0]] * 3)
    q_left = rig.left.project(p)
    q_right = rig.right.project(rig.T_right_left.apply(p))
    q_left[1, 0] = -0.5  # outside the image
    q_right[2, 1] = np.nan
    result = triangulate_pixels(rig, q_left, q_right, method="optimal")
    assert result.valid.tolist() == [True, False, False]
    assert np.isnan(result.p[1:]).all() and np.isnan(result.reprojection_px[1:]).all()


# ----------------------------------------------------------------------------- cloud
def test_local_noise_measures_the_scatter_about_the_surface():
    rng = np.random.default_rng(2)
    n = 60_000
    theta = rng.uniform(0, 0.5, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    d = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)
    sphere = d * (40.0 + 0.01 * rng.standard_normal(n))[:, None]
    for degree in (1, 2):
        noise = local_noise(sphere, k=24, radius_mm=3.0, degree=degree, sample=5000)
        assert noise.median_mm == pytest.approx(0.01, rel=0.05)
        assert noise.rms_mm == pytest.approx(0.01, rel=0.05)
    # shape is not noise: a rippled surface without noise, relief 0.02 mm over 4 mm
    xy = rng.uniform(-30, 30, (n, 2))
    ripple = np.column_stack([xy, 0.02 * np.sin(xy[:, 0] * 2 * np.pi / 4.0)])
    plane_fit = local_noise(ripple, k=24, radius_mm=2.0, degree=1, sample=5000)
    quadric_fit = local_noise(ripple, k=24, radius_mm=2.0, degree=2, sample=5000)
    assert quadric_fit.median_mm < 0.2 * plane_fit.median_mm
    with pytest.raises(EstimationError, match="neighbours within"):
        local_noise(sphere[:100], k=24, radius_mm=0.01)


def test_kdtree_filters_find_spikes_and_islands():
    rng = np.random.default_rng(4)
    xy = rng.uniform(0, 50, (20_000, 2))
    surface = np.column_stack([xy, np.zeros(len(xy))])
    spikes = np.column_stack([rng.uniform(0, 50, (30, 2)), rng.uniform(3, 10, 30)])
    island = np.array([80.0, 80.0, 0.0]) + rng.normal(0, 0.2, (20, 3))
    p = np.concatenate([surface, spikes, island])
    out = statistical_outliers(p, k=16, std_ratio=3.0)
    assert out[20_000:20_030].all() and out[:20_000].mean() < 0.01
    small = small_clusters(p, radius_mm=1.0, min_points=50)
    assert small[20_030:].all() and not small[:20_000].any()


def test_grid_outliers_follow_the_sampling():
    rows, cols = 80, 100
    r, c = np.mgrid[0:rows, 0:cols]
    z = 500.0 + 0.3 * c  # a slanted plane seen on a pixel grid
    p = np.column_stack([c.ravel() * 0.25, r.ravel() * 0.25, z.ravel()])
    grid = np.arange(rows * cols)
    spike = 40 * cols + 50
    p[spike, 2] += 5.0
    island = (r.ravel() >= 5) & (r.ravel() < 9) & (c.ravel() >= 5) & (c.ravel() < 9)
    p[island, 2] += 20.0  # 16 points, far from the rest
    isolated, small = grid_outliers(p, grid, (rows, cols), min_cluster_points=50)
    assert isolated[spike] and small[island].all()
    assert np.count_nonzero(isolated | small) == 17


def test_smoothing_divides_the_point_noise_by_three(sim):
    """Phase noise of 0.03 projector px in both maps: the 7 x 7 quadratic smoothing
    takes the plane's point noise down about threefold, without a bias."""
    left, right = synthetic_views(sim)
    rng = np.random.default_rng(3)

    def noisy(maps):
        u = maps.u + rng.normal(0, 0.03, maps.u.shape).astype(np.float32)
        v = maps.v + rng.normal(0, 0.03, maps.v.shape).astype(np.float32)
        return dataclasses.replace(maps, u=u, v=v)

    left, right = noisy(left), noisy(right)
    raw = plane_distance_mm(reconstruct(left, right, sim.stereo, smoothing_window_px=1).cloud.p)
    smooth = plane_distance_mm(reconstruct(left, right, sim.stereo).cloud.p)
    assert smooth.size > 0.95 * raw.size
    ratio = np.std(smooth) / np.std(raw)
    assert 0.28 < ratio < 0.4
    assert abs(np.mean(smooth)) < 0.1 * np.std(smooth)


def test_a_step_removing_over_a_fifth_of_the_matches_is_a_warning(sim, plane_views):
    """A third of the left pixels, one by one, off by a period: the neighbour filter takes
    them out and says how many."""
    left, right = plane_views
    u = left.u.copy()
    rng = np.random.default_rng(5)
    rows, cols = np.nonzero(left.valid)
    pick = rng.choice(rows.size, rows.size // 3, replace=False)
    u[rows[pick], cols[pick]] += 16.0
    bad = dataclasses.replace(left, u=u)
    with pytest.warns(UserWarning, match=r"the isolated step \(grid filter\) removed \d+ of \d+"):
        result = reconstruct(bad, right, sim.stereo, smoothing_window_px=1)
    (warning,) = [w for w in result.warnings if w.code == "filter_removed"]
    assert f"removed {result.removed['isolated']} of {result.n_matches} matches" in warning.message
    assert np.abs(plane_distance_mm(result.cloud.p)).max() < 1e-3
