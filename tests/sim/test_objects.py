"""Test objects: meshes against their truths, the measuring volume, poses, hidden surfaces."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from probescan.geometry.fitting import fit_sphere
from probescan.sim import objects as O
from probescan.sim import volume as V
from probescan.sim.render import visible_points
from probescan.sim.rig import paper_rig, rig_axes


@pytest.fixture(scope="module")
def rig():
    return paper_rig()


@pytest.fixture(scope="module")
def placed(rig):
    return {name: O.default_object(name, rig) for name in O.OBJECT_NAMES}


def _brute_distance(mesh: trimesh.Trimesh, p: np.ndarray) -> np.ndarray:
    """Unsigned distance of each point to every triangle, the slow way."""
    tri = mesh.triangles
    return np.array(
        [
            np.linalg.norm(
                trimesh.triangles.closest_point(tri, np.repeat(q[None], len(tri), 0)) - q, axis=1
            ).min()
            for q in p
        ]
    )


def _surface_world(obj: O.SimObject, n: int, seed: int) -> list[np.ndarray]:
    return [
        s.T_world_obj.apply(trimesh.sample.sample_surface(s.mesh, n, seed=seed)[0])
        for s in obj.scene_objects
    ]


@pytest.mark.parametrize("name", O.OBJECT_NAMES)
def test_meshes_are_closed_and_oriented(placed, name):
    for s in placed[name].scene_objects:
        assert s.mesh.is_watertight and s.mesh.is_winding_consistent, s.name
        assert s.mesh.volume > 0, s.name
        assert s.T_world_obj is placed[name].T_world_obj
        assert 0.6 <= s.material.albedo <= 0.8


def test_sphere_mesh_lies_on_the_true_sphere(placed):
    obj = placed["sphere"]
    (p,) = _surface_world(obj, 20000, seed=1)
    d = obj.truth.distance_mm(p)
    assert np.abs(d).max() < 0.0005  # sagitta bound of the tessellation
    fit = fit_sphere(p)
    # the vertices are pushed out so that the mean radius is the true one
    assert abs(fit.radius_mm - obj.truth.radius_mm) < 2e-5
    np.testing.assert_allclose(fit.centre, obj.truth.centre_world, atol=2e-5)
    assert obj.truth.radius_mm == 25.0


def test_dumbbell_truth(placed):
    obj = placed["dumbbell"]
    truth = obj.truth
    assert np.linalg.norm(np.diff(truth.centres_world, axis=0)) == pytest.approx(150.0)
    spheres = [s for s in obj.scene_objects if "sphere" in s.name]
    for s, t in zip(spheres, truth.spheres, strict=True):
        p = s.T_world_obj.apply(trimesh.sample.sample_surface(s.mesh, 5000, seed=2)[0])
        outer = truth.distance_mm(p) > -1e-3  # not buried in the bar
        assert np.abs(truth.distance_mm(p[outer])).max() < 0.0005
        fit = fit_sphere(p)
        np.testing.assert_allclose(fit.centre, t.centre_world, atol=3e-5)
        assert abs(fit.radius_mm - 20.0) < 3e-5
    # on the bar, outside the spheres: the 256-gon is within 0.0005 mm of the cylinder
    bar = next(s for s in obj.scene_objects if "bar" in s.name)
    p = bar.T_world_obj.apply(trimesh.sample.sample_surface(bar.mesh, 5000, seed=3)[0])
    free = np.min([t.distance_mm(p) for t in truth.spheres], axis=0) > 0.01
    assert free.sum() > 1000
    assert np.abs(truth.distance_mm(p[free])).max() < 0.0005
    # off the surface: exact distances to the nearest sphere where it is the nearest part
    c = truth.centres_world[1]
    away = c + np.array([0.0, 0.0, -1.0]) @ truth.T_world_obj.R.T * 30.0
    assert truth.distance_mm(away[None])[0] == pytest.approx(10.0)


@pytest.mark.parametrize("name", ["plane", "bore-block", "blade"])
def test_distance_is_exact_off_the_surface(placed, name):
    """Signed distances at random points around the object against a brute-force search
    over every triangle (and the sign against ray-parity containment)."""
    obj = placed[name]
    rng = np.random.default_rng(4)
    lo, hi = obj.bounds_obj
    n = 40 if name == "blade" else 150  # the brute force is slow on the blade's mesh
    p_obj = rng.uniform(lo - 5.0, hi + 5.0, size=(n, 3))
    # and points just off the surface, where scans fall
    surf = [trimesh.sample.sample_surface(s.mesh, n, seed=5)[0] for s in obj.scene_objects]
    p_obj = np.concatenate([p_obj, *(q + rng.normal(scale=0.05, size=q.shape) for q in surf)])
    p = obj.T_world_obj.apply(p_obj)
    d = obj.truth.distance_mm(p)
    if name == "blade":
        blade, hub = (s.mesh for s in obj.scene_objects)
        d_blade = np.where(blade.contains(p_obj), -1.0, 1.0) * _brute_distance(blade, p_obj)
        d_hub = obj.truth.hub_distance_mm(p)
        np.testing.assert_allclose(d, np.minimum(d_blade, d_hub), atol=1e-9)
        # the analytic hub against its 512-section mesh
        outside = d_hub > 0
        np.testing.assert_allclose(d_hub[outside], _brute_distance(hub, p_obj[outside]), atol=1e-3)
    else:
        mesh = obj.scene_objects[0].mesh
        expected = np.where(mesh.contains(p_obj), -1.0, 1.0) * _brute_distance(mesh, p_obj)
        np.testing.assert_allclose(d, expected, atol=1e-3 if name == "bore-block" else 1e-9)


def test_measuring_volume_is_seen_by_all_three(rig):
    vol = V.measuring_volume(rig)
    assert vol.size_mm == V.PAPER_VOLUME_MM
    assert vol.diagonal_mm == pytest.approx(360.555, abs=1e-3)
    f = np.linspace(-1, 1, 9)
    grid = np.array(np.meshgrid(f, f, f, indexing="ij")).reshape(3, -1).T
    p = vol.point_world(grid)
    assert vol.contains(p).all() and not vol.contains(vol.point_world([[0, 0, 1.1]])).any()
    for cam in rig.cameras:
        q = cam.camera.project(cam.T_world_cam.inverse().apply(p))
        w, h = cam.camera.image_size
        assert np.all((q >= 10) & (q <= (w - 11, h - 11)))
    pr = rig.projector
    q = pr.camera.project(pr.T_world_proj.inverse().apply(p))
    assert np.all((q >= 5) & (q <= (1024 - 6, 768 - 6)))
    # 600-800 mm from the baseline
    depth = (p - rig.rig_centre_world) @ rig_axes(rig)[:, 2]
    assert depth.min() == pytest.approx(600.0) and depth.max() == pytest.approx(800.0)
    # the VDI/VDE 2634-2 sizes
    assert 0.1 <= 2 * O.sphere().truth.radius_mm / vol.diagonal_mm <= 0.2
    db = O.dumbbell().truth
    assert 0.1 <= 2 * db.radius_mm / vol.diagonal_mm <= 0.2
    assert db.centre_distance_mm >= 0.3 * vol.diagonal_mm
    assert max(O.plane().truth.size_mm[:2]) >= 0.5 * vol.diagonal_mm


@pytest.mark.parametrize(("kind", "count"), [("sphere", 9), ("dumbbell", 7), ("plane", 6)])
def test_acceptance_poses(rig, kind, count):
    vol = V.measuring_volume(rig)
    poses = V.acceptance_poses(vol, kind)
    assert len(poses) == count
    obj = {"sphere": O.sphere, "dumbbell": O.dumbbell, "plane": O.plane}[kind]()
    centres = []
    for T in poses:
        moved = O.place(obj, T.t, T.R)
        if kind == "plane":
            # the plate's centre in the volume, its front facing the rig
            assert vol.contains(moved.truth.point_world[None]).all()
            to_rig = rig.rig_centre_world - moved.truth.point_world
            assert moved.truth.normal_world @ to_rig > 0.8 * np.linalg.norm(to_rig)
        else:
            for s in moved.scene_objects:  # the whole body in the volume
                assert vol.contains(s.T_world_obj.apply(s.mesh.vertices[::50])).all()
        centres.append(T.t)
    if kind == "sphere":
        assert len({tuple(np.round(c, 6)) for c in centres}) == count
    if kind == "dumbbell":
        axes = np.array([T.R[:, 0] for T in poses])
        assert np.abs(axes @ axes.T)[~np.eye(count, dtype=bool)].max() < 0.999


def test_place_moves_the_truth_with_the_meshes(rig):
    obj = O.sphere(radius_mm=10.0)
    R = V.facing(rig, rig.convergence_point_world, tilt_x_deg=10.0, spin_deg=30.0)
    moved = O.place(obj, rig.convergence_point_world, R)
    np.testing.assert_allclose(moved.truth.centre_world, rig.convergence_point_world)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    blade = O.blade()
    moved = O.place(blade, [10.0, -20.0, 700.0], R)
    p_obj = blade.scene_objects[0].mesh.vertices[::500] + 0.3
    np.testing.assert_allclose(
        moved.truth.distance_mm(moved.T_world_obj.apply(p_obj)),
        blade.truth.distance_mm(blade.T_world_obj.apply(p_obj)),
        atol=1e-9,
    )
    with pytest.raises(ValueError, match="unknown object"):
        O.default_object("teapot", rig)


def test_blade_has_an_undercut(rig, placed):
    """The blade's face turned towards the rig runs under the hub's flange: there the
    stereo pair sees none of it (the scanner cannot measure it) and much of it is seen by
    neither camera; beyond the flange it is seen."""
    obj = placed["blade"]
    blade = obj.scene_objects[0]
    length = blade.mesh.bounds[1, 0] - obj.truth.config.hub_radius_mm
    assert 150.0 <= length <= 200.0
    p_obj, face = trimesh.sample.sample_surface(blade.mesh, 40000, seed=6)
    p = obj.T_world_obj.apply(p_obj)
    n = blade.mesh.face_normals[face] @ obj.T_world_obj.R.T
    to_rig = rig.rig_centre_world - p
    towards = np.einsum("ij,ij->i", n, to_rig) > 0.3 * np.linalg.norm(to_rig, axis=1)
    outside_hub = obj.truth.hub_distance_mm(p) > 0.1
    left = visible_points(rig, "left", obj.scene_objects, p)
    right = visible_points(rig, "right", obj.scene_objects, p)
    rho = np.hypot(p_obj[:, 0], p_obj[:, 1])
    under = towards & outside_hub & (rho < obj.truth.config.flange_radius_mm - 6.0)
    assert under.sum() > 1000
    assert not (left & right)[under].any()
    assert (~left & ~right)[under].mean() > 0.4
    free = towards & (rho > obj.truth.config.flange_radius_mm + 10.0)
    assert (left & right)[free].mean() > 0.95


def test_bore_inside_is_seen_by_one_camera_at_most(rig, placed):
    """Each camera sees the far side of the bore's wall, never the same part (but at
    grazing incidence just inside the mouth): the scanner cannot measure the bore."""
    obj = placed["bore-block"]
    t = obj.truth
    r, depth = t.bore_radius_mm, t.bore_depth_mm
    rng = np.random.default_rng(7)
    phi = rng.uniform(0, 2 * np.pi, 20000)
    z = rng.uniform(0.0, depth, 20000)
    wall = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    rho = r * np.sqrt(rng.uniform(0, 1, 5000))
    phi_b = rng.uniform(0, 2 * np.pi, 5000)
    bottom = np.column_stack([rho * np.cos(phi_b), rho * np.sin(phi_b), np.full(5000, depth)])
    p_obj = np.concatenate([wall, bottom])
    p = obj.T_world_obj.apply(p_obj)
    np.testing.assert_allclose(t.distance_mm(p), 0.0, atol=1e-12)
    left = visible_points(rig, "left", obj.scene_objects, p)
    right = visible_points(rig, "right", obj.scene_objects, p)
    deep = p_obj[:, 2] > 1.0
    assert left[deep].sum() > 1000 and right[deep].sum() > 1000  # each sees a side
    # both see the wall only just inside the mouth, on its top and bottom lines
    # (phi = 90 and 270 deg), which both cameras see edge-on
    both = left & right & deep
    assert p_obj[both, 2].max(initial=0.0) < 5.0
    phi_both = np.arctan2(p_obj[both, 1], p_obj[both, 0])
    assert np.all(np.abs(np.cos(phi_both)) < np.sin(np.deg2rad(3.0)))
