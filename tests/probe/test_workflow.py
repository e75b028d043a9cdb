"""The probe's whole workflow on exact synthetic data: the demo's steps without rendering.

Measure the flag (bundle), calibrate the tip once (three planes), write and read probe.json,
probe points on a box's front face (some where the scan has a hole: hidden), compare with
the scan and with the box's mesh (aligned by ICP), write probe_points.csv and report.html.
"""

from __future__ import annotations

import numpy as np
import trimesh
from probe_scenes import TIP_FLAG, pose_showing
from scipy.spatial.transform import Rotation

from probescan.geometry.transform import RigidTransform
from probescan.inspection.mesh_alignment import align_mesh
from probescan.inspection.probed import inspect_measurements
from probescan.inspection.report import render_report
from probescan.io.points_csv import read_probe_points, write_probe_points
from probescan.io.probe import read_probe_calibration, write_probe_calibration
from probescan.io.report import write_report
from probescan.probe.flag_bundle import measure_flag
from probescan.probe.measure import MeasureLimits, measure_tip
from probescan.probe.pose import estimate_static_pose
from probescan.probe.synthetic import (
    observe_flag,
    perturbed_flag,
    plane_cloud,
    pose_with_tip_at,
    random_flag_pose,
    visible_faces,
)
from probescan.probe.tip_calibration import calibrate_face_three_planes, calibrate_probe

SIGMA_PX = 0.1
# 0.1 px of corner noise: tips of a few hundredths of a mm, above the default limit
LOOSE = MeasureLimits(max_tip_std_mm=0.1)
# The part: a box turned and tipped so that the scanner sees three of its faces.
T_WORLD_BOX = RigidTransform(
    Rotation.from_euler("yx", [35.0, 25.0], degrees=True).as_matrix(), [-20.0, 40.0, 740.0],
    "world", "mesh",
)  # fmt: skip
HOLE_BOX = np.array([10.0, 10.0, -20.0])  # on the front face (-z): the scan has a hole there


def _scan(box, rng):
    """The box's faces that face the scanner, 0.01 mm noise, with a hole in the front face."""
    p, face = trimesh.sample.sample_surface(box, 60000, seed=1)
    n_world = T_WORLD_BOX.rotate(box.face_normals[face])
    p_world = T_WORLD_BOX.apply(p)
    facing = np.einsum("ij,ij->i", n_world, -p_world) > 0.2 * np.linalg.norm(p_world, axis=1)
    hole = np.linalg.norm(p - HOLE_BOX, axis=1) < 9.0
    keep = facing & ~hole
    return p_world[keep] + rng.normal(0, 0.01, (np.count_nonzero(keep), 3))


def test_calibrate_probe_inspect_and_write(rig, flag, tmp_path):
    rng = np.random.default_rng(20)
    true = perturbed_flag(flag, rng)
    views = []
    while len(views) < 30:
        obs = observe_flag(
            rig, true, random_flag_pose(rig, rng, tilt_deg=60), sigma_px=SIGMA_PX, rng=rng
        )
        if len(obs) >= 2:
            views.append(obs)
    model = measure_flag(views, rig, flag).flag

    T = pose_showing(rig, true, rng, n_faces=2)
    frames = [observe_flag(rig, true, T, sigma_px=SIGMA_PX, rng=rng) for _ in range(20)]
    pose = estimate_static_pose(frames, rig, model, sigma_px=SIGMA_PX)
    axis = T.rotate([0.0, 0.0, 1.0])
    u = np.cross(axis, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    normals = [
        np.cos(0.7) * axis + np.sin(0.7) * (np.cos(b) * u + np.sin(b) * v) for b in (0, 2.1, 4.2)
    ]
    clouds = [plane_cloud(T.apply(TIP_FLAG), n, rng) for n in normals]
    face_cal = calibrate_face_three_planes(clouds, pose, face_id=frames[0][0].face_id, flag=model)
    write_probe_calibration(tmp_path / "probe.json", calibrate_probe([face_cal], model))
    cal = read_probe_calibration(tmp_path / "probe.json", flag=model)

    # probe 12 points of the front face, 4 of them in the scan's hole
    front = []
    while len(front) < 8:  # well clear of the hole (its 9 mm radius and the scan's spacing)
        xy = rng.uniform(-30, 30, 2)
        if np.linalg.norm(xy - HOLE_BOX[:2]) > 15.0:
            front.append(np.r_[xy, -20.0])
    front += [HOLE_BOX + np.r_[rng.uniform(-3, 3, 2), 0.0] for _ in range(4)]
    measurements = []
    for p in T_WORLD_BOX.apply(np.array(front)):
        while True:
            T = pose_with_tip_at(p, TIP_FLAG, [0.7, -0.7, -0.4], rng.uniform(0, 2 * np.pi))
            if len(visible_faces(rig, true, T)) >= 2:
                break
        still = [
            o for _ in range(4) for o in observe_flag(rig, true, T, sigma_px=SIGMA_PX, rng=rng)
        ]
        measurements.append(measure_tip(still, rig, model, cal, sigma_px=SIGMA_PX, limits=LOOSE))
    assert all(m.accepted for m in measurements), [m.reason for m in measurements]

    box = trimesh.creation.box(extents=[80.0, 80.0, 40.0])  # the nominal part, its own frame
    cloud = _scan(box, rng)
    start = RigidTransform.from_rt(
        T_WORLD_BOX.as_rt() + [0.02, -0.02, 0.01, 2.0, -1.5, 1.0], "world", "mesh"
    )
    alignment = align_mesh(box, cloud, T_init=start)
    angle, dist = alignment.T_world_mesh.distance_to(T_WORLD_BOX)
    assert angle < 1e-4 and dist < 0.01
    assert alignment.rms_mm < 0.015 and alignment.translation_std_mm < 0.005
    result = inspect_measurements(measurements, cloud_world=cloud, mesh=box, T_world_mesh=alignment)
    d_scan = np.array([pt.distance_scan_mm for pt in result.points])
    d_mesh = np.array([pt.distance_mesh_mm for pt in result.points])
    assert result.scan.count == 8 and result.scan.n_missing == 4
    assert all(pt.status.startswith("no scan") for pt in result.points[8:])
    std = np.array([m.std_mm for m in measurements])
    assert 0.01 < std.mean() < 0.06
    assert abs(result.scan.mean_mm) < 3 * std.mean() / np.sqrt(8) + 0.01
    assert np.sqrt(np.mean(d_mesh[8:] ** 2)) < 3 * std.mean()
    assert np.nanmax(np.abs(d_scan - d_mesh)) < 0.02  # where the scan is, it is the mesh

    write_probe_points(tmp_path / "probe_points.csv", result.points)
    write_report(tmp_path / "report.html", render_report(result, cloud_world=cloud))
    back = read_probe_points(tmp_path / "probe_points.csv")
    assert [p.point_id for p in back] == list(range(1, 13))
    assert (tmp_path / "report.html").read_text().count("data:image/png;base64,") == 2
