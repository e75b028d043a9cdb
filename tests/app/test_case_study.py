"""The case study's world (part, undercut, plates, probe poses, regions of interest) and how
the probing loop reports acquisitions that fail."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.app.probe_session import TipMeasurer
from probescan.flag.model import nominal_flag
from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe
from probescan.sim import case_study as cs
from probescan.sim import flag as sf
from probescan.sim import flag_probe, flag_room
from probescan.sim.objects import plane
from probescan.sim.probe_geometry import P_TIP_FLAG
from probescan.sim.render import visible_points
from probescan.sim.rig import paper_rig
from probescan.sim.scan import render_scan
from probescan.structured_light.presets import phase_shift_graycode


@pytest.fixture(scope="module")
def rig():
    return paper_rig()


@pytest.fixture(scope="module")
def flag():
    return nominal_flag()


@pytest.fixture(scope="module")
def part(rig):
    return cs.case_study_part(rig)


def test_hidden_points_lie_on_the_undercut_that_no_camera_sees(rig, part):
    p, n = cs.hidden_jaw_points(part, 32, seed=3)
    np.testing.assert_allclose(part.distance_mm(p), 0.0, atol=1e-9)
    # just outside the surface along the normal is outside the part
    assert np.all(part.distance_mm(p + 0.5 * n) > 0.49)
    scene = part.scene_objects
    assert not visible_points(rig, "left", scene, p).any()
    assert not visible_points(rig, "right", scene, p).any()


def test_visible_points_lie_on_the_blade_that_both_cameras_see(rig, part):
    p, n = cs.visible_blade_points(rig, part, 27, seed=3)
    np.testing.assert_allclose(part.blade.truth.distance_mm(p), 0.0, atol=1e-6)
    scene = part.scene_objects
    assert visible_points(rig, "left", scene, p).all()
    assert visible_points(rig, "right", scene, p).all()
    # spread over the blade, not bunched
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + 1e3 * np.eye(len(p))
    assert d.min() > 5.0


def test_calibration_plates_touch_the_tip_with_the_probe_in_front(rig, flag):
    setups = cs.calibration_setups(rig, flag, seed=1)
    assert [s.face_id for s in setups] == [1, 2, 3, 4, 5, 6, 7]
    hull = cs._probe_vertices_flag(flag)
    for s in setups:
        k = [f.face_id for f in flag.faces].index(s.face_id)
        assert k in cs._well_seen_faces(rig, flag, s.T_world_flag)
        normals = []
        for pl in s.planes:
            assert abs(pl.truth.front_distance_mm(s.p_tip_world[None])[0]) < 1e-9
            probe = s.T_world_flag.apply(hull)
            # the 0.05 mm disc that ends the sharp cone may dip by its radius
            probe = probe[np.linalg.norm(probe - s.p_tip_world, axis=1) > 0.5]
            assert pl.truth.front_distance_mm(probe).min() > -1e-6
            normals.append(pl.truth.normal_world)
        normals = np.array(normals)
        cos = np.abs(normals @ normals.T)[np.triu_indices(3, k=1)]
        assert np.degrees(np.arccos(cos.max())) >= 25.0
        # off a common plane too (else they meet in a line): intersect_planes needs 20 deg
        assert np.degrees(np.arcsin(np.linalg.svd(normals)[1][-1])) >= 25.0


def test_probe_poses_put_the_tip_on_the_target_with_the_flag_clear_of_the_part(rig, flag, part):
    p, n = cs.hidden_jaw_points(part, 2, seed=5)
    rng = np.random.default_rng(0)
    for target, normal in zip(p, n, strict=True):
        pose = cs.place_probe(rig, flag, part, target, normal, rng)
        np.testing.assert_allclose(pose.T_world_flag.apply(P_TIP_FLAG), target, atol=1e-9)
        axis = pose.T_world_flag.apply(cs._AXIS_PTS)
        assert np.all(part.distance_mm(axis) > cs._AXIS_R)
        assert cs._well_seen_faces(rig, flag, pose.T_world_flag)


def test_the_clearance_test_agrees_with_the_exact_distance(part):
    # the bounded tree query must give the same answer as the full distance to the part
    clearance = cs._Clearance(part)
    rng = np.random.default_rng(2)
    centre = part.T_world_rig.t
    points = centre + rng.normal(scale=40.0, size=(4000, 3))
    d_blade, _ = clearance.tree.query(points)
    exact = np.minimum(d_blade, part.fixture_distance_mm(points))
    for margin in (0.5, 3.0, 20.0):
        for chunk in np.array_split(np.arange(len(points)), 400):
            assert clearance.clear(points[chunk], margin) == bool(np.all(exact[chunk] >= margin))
    per_point = rng.uniform(0.5, 20.0, size=10)
    for chunk in np.array_split(np.arange(len(points)), 400):
        assert clearance.clear(points[chunk], per_point) == bool(np.all(exact[chunk] >= per_point))


def test_corners_hidden_by_a_fixed_part_are_found_as_with_one_scene(rig, flag, part):
    # flag_truth with the part as fixed occluders equals one ray cast against everything
    p, n = cs.hidden_jaw_points(part, 1, seed=5)
    pose = cs.place_probe(rig, flag, part, p[0], n[0], np.random.default_rng(0))
    probe = flag_probe.probe_objects(flag, pose.T_world_flag, grip=pose.grip)
    _, q_one, vis_one = sf.flag_truth(rig, flag, pose.T_world_flag, [*probe, *part.scene_objects])
    _, q_two, vis_two = sf.flag_truth(rig, flag, pose.T_world_flag, probe, part.scene_objects)
    np.testing.assert_array_equal(q_one, q_two)
    np.testing.assert_array_equal(vis_one, vis_two)
    assert 0 < vis_two.sum() < vis_two.size
    assert part.scene_objects is part.scene_objects


def test_a_windowed_rig_renders_the_window_of_the_full_images():
    small = paper_rig(binning=8.0)
    seq = phase_shift_graycode(1024, 768, steps=4, period_px=32.0)
    target = plane((200.0, 150.0), T_world_obj=_facing(small))
    full = render_scan(small, [target], seq, seed=0, noise_scale=0.0, samples_per_side=1,
                       refine_samples_per_side=1)  # fmt: skip
    windows = ((50, 40, 140, 110), (60, 30, 150, 100))
    win = render_scan(
        cs.windowed_rig(small, windows), [target], seq, seed=0, noise_scale=0.0,
        samples_per_side=1, refine_samples_per_side=1,
    )  # fmt: skip
    for k, (x0, y0, x1, y1) in enumerate(windows):
        a = (full.left if k == 0 else full.right)[3][y0 + 4 : y1 - 4, x0 + 4 : x1 - 4]
        b = (win.left if k == 0 else win.right)[3][4:-4, 4:-4]
        assert np.abs(a.astype(int) - b.astype(int)).max() <= 1


def _facing(sim_rig):
    from probescan.geometry.transform import RigidTransform
    from probescan.sim.volume import facing

    c = sim_rig.convergence_point_world
    return RigidTransform(facing(sim_rig, c), c, "world", "obj")


def test_cropped_and_binned_cameras_see_the_same_points(rig):
    cam = rig.left.camera
    p = np.array([[10.0, -20.0, 700.0], [-60.0, 40.0, 650.0]])
    q = cam.project(p)
    crop = cam.cropped((300, 200, 900, 700))
    np.testing.assert_allclose(crop.project(p), q - [300, 200], atol=1e-9)
    binned = cam.binned(2.0)
    np.testing.assert_allclose(binned.project(p), (q + 0.5) / 2 - 0.5, atol=1e-9)
    assert binned.image_size == (800, 600)


def test_an_acquisition_that_fails_is_reported_not_raised(rig, flag, part):
    """No calibrated face in view, or no face in both cameras: a status with the reason."""
    rng = np.random.default_rng(2)
    p, n = cs.hidden_jaw_points(part, 1, seed=0)
    pose = cs.place_probe(rig, flag, part, p[0], n[0], rng)
    target = cs.ProbingTarget(0, p[0], n[0], True, pose)
    room = flag_room.flag_room(rig, flag, 0, clutter=False, decoys=False, realism=flag_probe.QUICK)
    # a calibration of a face this pose turns away from both cameras
    T = pose.T_world_flag

    def turned_away(face) -> bool:
        c = T.apply(face.p_flag.mean(axis=0))
        return all(T.rotate(face.normal_flag) @ (cam.T_world_cam.t - c) < 0 for cam in rig.cameras)

    other = next(f.face_id for f in flag.faces if turned_away(f))
    face = FaceTipCalibration(
        other, "three_planes", P_TIP_FLAG.copy(), np.eye(3) * 1e-4, P_TIP_FLAG.copy(),
        np.eye(3) * 1e-4, 0.01, (), 60.0, 100,
    )  # fmt: skip
    cal = calibrate_probe([face], flag)

    images = sf.render_probe_images(rig, flag, target.pose, room, seed=5000,
                                    realism=flag_probe.QUICK, near=part.scene_objects,
                                    threads=False)  # fmt: skip
    outcome = TipMeasurer(rig.stereo, flag, cal).measure(*images)
    assert outcome.status == "failed" and outcome.measurement is None
    assert "calibrated" in outcome.reason or "both cameras" in outcome.reason
