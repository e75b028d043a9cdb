"""Probed points against a scanned cloud and a nominal mesh; alignment; summaries."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from probescan.errors import EstimationError, InputError
from probescan.geometry.transform import RigidTransform
from probescan.inspection.cloud_deviation import deviations_from_cloud
from probescan.inspection.mesh_alignment import align_mesh
from probescan.inspection.mesh_distance import (
    MeshIndex,
    _closest_on_triangles,
    deviations_from_mesh,
)
from probescan.inspection.probed import inspect_points, summarize

CENTRE = np.array([0.0, 0.0, 700.0])
R = 50.0


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1)[:, None]


@pytest.fixture(scope="module")
def sphere_cloud():
    """The half of a 50 mm sphere the scanner (at the origin) sees, 0.01 mm noise."""
    rng = np.random.default_rng(0)
    u = _unit(rng, 100000)
    u = u[u[:, 2] < 0]
    return CENTRE + R * u + rng.normal(0, 0.01, (len(u), 3))


def test_quadric_fits_measure_a_curved_scan_without_bias(sphere_cloud):
    rng = np.random.default_rng(1)
    u = _unit(rng, 80)
    u = u[u[:, 2] < -0.3]  # facing the scanner
    offset = rng.uniform(-0.2, 0.2, len(u))
    p = CENTRE + (R + offset)[:, None] * u
    quad = deviations_from_cloud(p, sphere_cloud, model="quadric")
    np.testing.assert_allclose(quad.distance_mm, offset, atol=0.008)
    # normals point out of the sphere, towards the scanner
    assert np.all(np.einsum("ij,ij->i", quad.normal_world, u) > 0.999)
    assert np.all(quad.n_neighbours > 40) and quad.status == ("ok",) * len(u)
    assert np.all(np.abs(quad.fit_rms_mm - 0.01) < 0.004)
    # a plane over a 3 mm radius of a 50 mm sphere is biased by about r^2 / (4 R)
    plane = deviations_from_cloud(p, sphere_cloud, model="plane")
    bias = np.mean(plane.distance_mm - offset)
    assert 0.035 < bias < 0.055


def test_hidden_points_have_no_scan_distance(sphere_cloud):
    p = np.array([CENTRE + [0, 0, R], CENTRE - [0, 0, R]])  # back (hidden) and front
    dev = deviations_from_cloud(p, sphere_cloud)
    assert np.isnan(dev.distance_mm[0]) and dev.status[0] == "no scan: 0 points within 3 mm"
    assert abs(dev.distance_mm[1]) < 0.06 and dev.status[1] == "ok"
    with pytest.raises(InputError, match="model"):
        deviations_from_cloud(p, sphere_cloud, model="spline")


def test_closest_points_on_triangles_match_brute_force():
    rng = np.random.default_rng(2)
    a, b, c = rng.normal(size=(3, 200, 3))
    p = rng.normal(size=(200, 3)) * 2
    q = _closest_on_triangles(p, a, b, c)
    # brute force over a fine barycentric grid
    s = np.linspace(0, 1, 101)
    uu, vv = np.meshgrid(s, s)
    keep = uu + vv <= 1
    uu, vv = uu[keep], vv[keep]
    grid = a[:, None] + (b - a)[:, None] * uu[None, :, None] + (c - a)[:, None] * vv[None, :, None]
    brute = np.min(np.linalg.norm(grid - p[:, None], axis=2), axis=1)
    exact = np.linalg.norm(q - p, axis=1)
    assert np.all(exact <= brute + 1e-9)
    assert np.all(brute - exact < 0.05)


def test_mesh_distances_are_signed_outside_positive():
    box = trimesh.creation.box(extents=[60.0, 40.0, 30.0])
    p = np.array([[0, 0, 15.2], [0, 0, 14.9], [31.0, 0, 0], [0, -19.5, 0], [30.3, 20.4, 0]])
    dev = deviations_from_mesh(p, box)
    np.testing.assert_allclose(dev.distance_mm[:4], [0.2, -0.1, 1.0, -0.5], atol=1e-9)
    assert abs(dev.distance_mm[4] - np.hypot(0.3, 0.4)) < 1e-9  # beyond an edge
    np.testing.assert_allclose(dev.foot_world[0], [0, 0, 15.0], atol=1e-9)
    T = RigidTransform.from_rt([0.1, 0.2, -0.3, 5, 6, 700], "world", "mesh")
    moved = deviations_from_mesh(T.apply(p), MeshIndex(box), T_world_mesh=T)
    np.testing.assert_allclose(moved.distance_mm, dev.distance_mm, atol=1e-9)
    np.testing.assert_allclose(moved.normal_world, T.rotate(dev.normal_world), atol=1e-12)


def test_icp_aligns_a_mesh_to_points_with_outliers():
    rng = np.random.default_rng(3)
    box = trimesh.creation.box(extents=[60.0, 40.0, 30.0])
    T_true = RigidTransform.from_rt([0.05, -0.04, 0.03, 2.0, -3.0, 1.5], "world", "mesh")
    pts, _ = trimesh.sample.sample_surface(box, 1500, seed=1)
    p = T_true.apply(pts) + rng.normal(0, 0.01, pts.shape)
    p[:30] += rng.normal(0, 3.0, (30, 3))  # stray points
    al = align_mesh(box, p)
    angle, dist = al.T_world_mesh.distance_to(T_true)
    assert angle < 1e-4 and dist < 3e-3
    assert 0.007 < al.rms_mm < 0.013
    assert np.count_nonzero(~al.inliers) >= 20
    assert al.translation_std_mm < 0.002
    # two faces that share a direction leave the box free to slide along it: it shows
    two = pts[(np.abs(pts[:, 0]) > 29.99) | (np.abs(pts[:, 2]) > 14.99)]
    two = two[np.abs(two[:, 1]) < 19.0]  # none from the faces across y
    with pytest.raises(EstimationError, match="do not fix the mesh's pose"):
        align_mesh(box, T_true.apply(two) + rng.normal(0, 0.01, two.shape), T_init=T_true)
    # points on the top face only: the box slides along it
    flat = rng.uniform(-20, 20, (200, 3))
    flat[:, 2] = 15.0
    with pytest.raises(EstimationError, match="do not fix the mesh's pose"):
        align_mesh(box, flat)


def test_summary_and_inspection(sphere_cloud):
    s = summarize([0.1, -0.1, 0.3, np.nan])
    assert (s.count, s.n_missing) == (3, 1)
    assert s.mean_mm == pytest.approx(0.1) and s.max_abs_mm == pytest.approx(0.3)
    assert s.std_mm == pytest.approx(0.2) and s.rms_mm == pytest.approx(np.sqrt(0.11 / 3))
    assert summarize([np.nan]).count == 0
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=R)
    sphere.apply_translation(CENTRE)
    p = np.array([CENTRE - [0, 0, R + 0.1], CENTRE + [0, 0, R - 0.05]])
    res = inspect_points(
        p, std_mm=[0.02, 0.03], face_ids=[(1, 2), (3,)], point_ids=[7, 8],
        cloud_world=sphere_cloud, mesh=sphere, model="quadric",
    )  # fmt: skip
    a, b = res.points
    assert (a.point_id, a.face_ids, a.status) == (7, (1, 2), "ok")
    assert abs(a.distance_scan_mm - 0.1) < 0.01 and abs(a.distance_mesh_mm - 0.1) < 0.01
    assert np.isnan(b.distance_scan_mm) and b.status.startswith("no scan")
    assert abs(b.distance_mesh_mm + 0.05) < 0.01
    assert res.scan.count == 1 and res.mesh.count == 2


def test_measurements_are_inspected_with_their_ids_and_faces():
    from probescan.flag.model import nominal_flag
    from probescan.inspection.probed import inspect_measurements
    from probescan.probe.measure import MeasureLimits, measure_tip
    from probescan.probe.synthetic import observe_flag, random_flag_pose, visible_faces
    from probescan.probe.tip_calibration import FaceTipCalibration, TipSpec, calibrate_probe
    from probescan.sim.rig import paper_rig

    rig, flag = paper_rig().stereo, nominal_flag()
    tip = np.array([0.0, 0.0, -160.0])
    cov = np.eye(3) * 1e-8
    cal = calibrate_probe(
        [
            FaceTipCalibration(
                k, "pivot", flag.face(k).T_flag_face.inverse().apply(tip), cov, tip, cov,
                0.0, (), 30.0, 10,
            )
            for k in range(1, 8)
        ],
        flag,
    )  # fmt: skip
    rng = np.random.default_rng(4)
    ms = []
    while len(ms) < 3:
        T = random_flag_pose(rig, rng)
        if visible_faces(rig, flag, T):
            obs = observe_flag(rig, flag, T, sigma_px=0.1, rng=rng)
            ms.append(measure_tip(obs, rig, flag, cal, limits=MeasureLimits(max_tip_std_mm=1.0)))
    ms[1] = dataclasses.replace(ms[1], accepted=False, reason="tip std 0.2 mm > 0.1 mm")
    plane = trimesh.creation.box(extents=[400.0, 400.0, 1.0])
    res = inspect_measurements(
        ms, mesh=plane, T_world_mesh=RigidTransform.identity("world", "mesh")
    )
    assert [p.point_id for p in res.points] == [1, 3]
    assert res.points[1].face_ids == ms[2].face_ids and res.points[1].std_mm == ms[2].std_mm
    assert res.mesh.count == 2 and res.scan is None
    ball = dataclasses.replace(ms[0], tip=TipSpec("ball", 1.0))
    with pytest.raises(InputError, match="compensate them along the surface normal"):
        inspect_measurements([ball])
    with pytest.raises(InputError, match="no accepted measurement"):
        inspect_measurements([ms[1]])


def _gap_case(sphere_cloud, rng, gap_radius_mm=5.0, from_centre_mm=3.8):
    """A hole in the sphere's scan and a point on the sphere inside it, near its rim."""
    d = rng.normal(size=3)
    d[2] = -abs(d[2]) - 1.5
    d /= np.linalg.norm(d)
    on_sphere = (
        CENTRE
        + R * (sphere_cloud - CENTRE) / np.linalg.norm(sphere_cloud - CENTRE, axis=1)[:, None]
    )
    keep = np.linalg.norm(on_sphere - (CENTRE + R * d), axis=1) > gap_radius_mm
    t = np.cross(d, rng.normal(size=3))
    t /= np.linalg.norm(t)
    q = np.cos(from_centre_mm / R) * d + np.sin(from_centre_mm / R) * t
    return sphere_cloud[keep], CENTRE + R * q


def test_a_point_at_a_scan_gap_is_measured_from_neighbours_around_it(sphere_cloud):
    """The 3 mm neighbours of a point 1.2 mm inside a 5 mm hole lie on one side: the quadric
    extrapolated by them is off by up to 0.06 mm; widening until they surround the point
    brings it back to the surrounded case's accuracy."""
    rng = np.random.default_rng(5)
    errors, radii = [], []
    for _ in range(12):
        cloud, p = _gap_case(sphere_cloud, rng)
        dev = deviations_from_cloud(p, cloud, model="quadric")
        assert dev.status == ("ok",)
        errors.append(dev.distance_mm[0])
        radii.append(dev.fit_radius_mm[0])
    assert np.sqrt(np.mean(np.square(errors))) < 0.005
    assert set(radii) <= {6.0, 9.0} and 6.0 in radii


def test_a_point_beyond_the_scans_edge_is_marked_extrapolated(sphere_cloud):
    # the scan is the front half (z < 700); a point on the sphere's silhouette just
    # beyond it has all its neighbours on one side, however wide the neighbourhood
    p = CENTRE + R * np.array([np.cos(0.02), 0.0, np.sin(0.02)])
    dev = deviations_from_cloud(p, sphere_cloud, model="quadric")
    assert dev.status == ("one-sided scan: extrapolated",)
    assert np.isfinite(dev.distance_mm[0]) and dev.fit_radius_mm[0] == 6.0
    inside = deviations_from_cloud(CENTRE - [0, 0, R], sphere_cloud, model="quadric")
    assert inside.status == ("ok",) and inside.fit_radius_mm[0] == 3.0


def test_a_plane_fit_is_not_widened_but_marked_at_a_gap(sphere_cloud):
    cloud, p = _gap_case(sphere_cloud, np.random.default_rng(6))
    dev = deviations_from_cloud(p, cloud, model="plane")
    assert dev.status == ("one-sided scan: extrapolated",) and dev.fit_radius_mm[0] == 3.0


def _rounded_edge_cloud(rng):
    """A plate's rounded edge, seen from the scanner at the origin: the front face z = 700
    for x < 0, joined to a 3 mm radius round for x >= 0, scanned up to 45 deg around it
    (0.2 mm spacing, 0.005 mm noise)."""
    r = 3.0
    x = rng.uniform(-12.0, 0.0, 6000)
    flat = np.column_stack([x, rng.uniform(-12, 12, 6000), np.full(6000, 700.0)])
    a = rng.uniform(0.0, np.radians(45.0), 2000)
    round_ = np.column_stack([r * np.sin(a), rng.uniform(-12, 12, 2000), 700.0 + r - r * np.cos(a)])
    cloud = np.concatenate([flat, round_])
    return cloud + rng.normal(0, 0.005, cloud.shape), r


def test_an_extrapolation_that_depends_on_the_neighbourhood_is_not_measured():
    # a point on the round 25 deg beyond the scanned part of it: the quadrics of the 6 and
    # 9 mm neighbourhoods, extrapolated, part by more than the limit: no distance
    cloud, r = _rounded_edge_cloud(np.random.default_rng(8))
    a = np.radians(70.0)
    p = np.array([r * np.sin(a), 0.0, 700.0 + r - r * np.cos(a)])
    dev = deviations_from_cloud(p, cloud, model="quadric")
    assert np.isnan(dev.distance_mm[0])
    assert dev.status[0].startswith("one-sided scan: the 6 and 9 mm fits disagree by")
    assert dev.status[0].endswith("(not measured)")
    spread = float(dev.status[0].split("disagree by ")[1].split(" mm")[0])
    assert spread > 0.05
    # with the limit raised the same extrapolation is given, and it is indeed wrong
    loose = deviations_from_cloud(p, cloud, model="quadric", max_spread_mm=10.0)
    assert loose.status == ("one-sided scan: extrapolated",)
    assert abs(loose.distance_mm[0]) > 0.05
