"""The room around the board: clutter behind it, a lamp whose light falls off across it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import trimesh

from probescan.geometry.transform import RigidTransform
from probescan.sim.boards import PAPER_BOARD, board_object, board_poses_handheld
from probescan.sim.materials import Lamp, Lighting, Material, SceneObject
from probescan.sim.render import render_view, visible_points
from probescan.sim.rig import paper_rig, rig_axes
from probescan.sim.scene import (
    _qr_like,
    clutter_objects,
    room_lighting,
    value_noise,
)


@pytest.fixture(scope="module")
def rig4():
    return paper_rig(binning=4.0)


@pytest.fixture(scope="module")
def poses(rig4):
    return board_poses_handheld(rig4, PAPER_BOARD, 18, seed=0)


def _white_square_centres(spec):
    s = spec.square_mm
    return np.array(
        [
            [(i - 0.5) * s, (j - 0.5) * s, 0.0]
            for i in range(spec.cols + 1)
            for j in range(spec.rows + 1)
            if (i + j) % 2 == 1
        ]
    )


def test_clutter_is_deterministic_from_its_seed(rig4):
    a, b, c = clutter_objects(rig4, 3), clutter_objects(rig4, 3), clutter_objects(rig4, 4)
    assert [o.name for o in a] == [o.name for o in b]
    assert {"wall", "bench"} <= {o.name for o in a}
    assert any(o.name.startswith("tool") for o in a)
    xy = np.random.default_rng(0).uniform(-300, 300, (5000, 2))
    p = np.c_[xy, np.zeros(len(xy))]
    n = np.tile([0.0, 0.0, -1.0], (len(p), 1))
    for oa, ob in zip(a, b, strict=True):
        assert np.array_equal(oa.mesh.vertices, ob.mesh.vertices)
        assert np.allclose(oa.T_world_obj.as_matrix(), ob.T_world_obj.as_matrix())
    wall_a, wall_b, wall_c = (next(o for o in objs if o.name == "wall") for objs in (a, b, c))
    alb_a = wall_a.material.albedo_fn(p, n)
    assert np.array_equal(alb_a, wall_b.material.albedo_fn(p, n))
    assert not np.array_equal(alb_a, wall_c.material.albedo_fn(p, n))


def test_no_pixel_looks_into_a_void(rig4):
    objects = clutter_objects(rig4, 0)
    for which in ("left", "right"):
        r = render_view(rig4, which, objects, Lighting(), seed=0, noise_scale=0.0)
        assert r.coverage.min() == 1.0, f"{which}: some rays hit nothing"
        depth = r.depth_mm[np.isfinite(r.depth_mm)]
        # the nearest clutter (the bench's front edge, tools) seen at >= ~1 m
        assert depth.min() > 950.0


def test_clutter_never_hides_a_handheld_board(rig4, poses):
    clutter = clutter_objects(rig4, 0)
    for T in poses:
        board = board_object(PAPER_BOARD, T)
        p = T.apply(PAPER_BOARD.object_points())
        for which in ("left", "right"):
            alone = visible_points(rig4, which, [board], p)
            assert np.array_equal(visible_points(rig4, which, [board, *clutter], p), alone)


def test_wall_texture_is_smooth_noise_with_prints_on_it(rig4):
    wall = next(o for o in clutter_objects(rig4, 0) if o.name == "wall")
    x = np.arange(-300.0, 300.0, 0.5)
    gx, gy = np.meshgrid(x, x)
    p = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    a = wall.material.albedo_fn(p, np.tile([0.0, 0.0, -1.0], (len(p), 1))).reshape(gx.shape)
    assert 0.0 < a.min() and a.max() < 1.0
    # dark print (text, checkers, the QR-like code) and white paper are on the wall
    assert np.mean(a < 0.1) > 0.005 and np.mean(a > 0.8) > 0.02
    # the paint itself: a few per cent of slow variation, no fine grain
    paint = (a > 0.3) & (a < 0.7)
    assert 0.01 < a[paint].std() < 0.15
    assert np.median(np.abs(np.diff(a, axis=1))[paint[:, 1:] & paint[:, :-1]]) < 1e-3


def test_value_noise_is_continuous_and_in_range():
    x = np.linspace(-50.0, 50.0, 20001)
    v = value_noise(x, np.full_like(x, 3.3), 8.0, seed=5)
    assert 0.0 <= v.min() and v.max() < 1.0
    assert np.abs(np.diff(v)).max() < 1.5 * (x[1] - x[0]) / 8.0 + 1e-12  # slope <= 1.5/cell
    assert v.std() > 0.1


def test_qr_like_code_has_finder_patterns():
    module = 2.0
    albedo = _qr_like(module, seed=1)
    # the middle row of the top-left finder, one sample per module (after a 4-module quiet
    # zone): dark, light, dark x3, light, dark; then the light separator
    u = (4 + np.arange(8) + 0.5) * module
    v = np.full_like(u, (4 + 3 + 0.5) * module)
    dark = albedo(u, v) < 0.5
    assert dark.tolist() == [True, False, True, True, True, False, True, False]
    quiet = albedo(np.array([1.0, 5.0]), np.array([1.0, 1.0]))
    assert np.all(quiet > 0.5)


def test_decoy_checkers_are_not_taken_for_the_board():
    rig2 = paper_rig(binning=2.0)
    objects = clutter_objects(rig2, 0)
    image = render_view(rig2, "left", objects, room_lighting(rig2), seed=0).image
    found, _ = cv2.findChessboardCorners(image, (PAPER_BOARD.cols, PAPER_BOARD.rows))
    assert not found
    # but the background is not blank: it has edges the detector must reject
    edges = cv2.Canny(image, 30, 90)
    assert np.mean(edges > 0) > 0.005


def test_room_light_varies_20_to_40_percent_across_handheld_boards(rig4, poses):
    lighting = room_lighting(rig4)
    centres = _white_square_centres(PAPER_BOARD)
    spread, level = [], []
    for T in poses:
        p = T.apply(centres)
        n = np.tile(T.rotate([0.0, 0.0, -1.0]), (len(p), 1))
        e = lighting.ambient + sum(lamp.irradiance_at(p, n) for lamp in lighting.lamps)
        spread.append((e.max() - e.min()) / e.max())
        level.append(e.mean())
    assert 0.2 <= np.median(spread) <= 0.4
    assert max(spread) < 0.5
    # the exposure is set for irradiance 1: boards are lit about that much, some less
    assert 0.7 < np.median(level) < 1.1 and max(level) < 1.3


def test_lamp_follows_inverse_square_and_cosine_and_casts_shadows(rig4):
    right, down, forward = rig_axes(rig4).T
    centre = rig4.rig_centre_world
    plane = SceneObject(
        trimesh.creation.box(
            extents=(800.0, 600.0, 2.0),
            transform=trimesh.transformations.translation_matrix([0, 0, 1.0]),
        ),
        RigidTransform(np.eye(3), [0.0, 0.0, 800.0], "world", "plane"),
        Material(albedo=0.5),
    )
    lamp_pos = centre + 400.0 * right - 300.0 * down + 200.0 * forward
    lamp = Lamp(lamp_pos, [0.0, 0.0, 800.0], irradiance=0.8, beam_exponent=2.0)
    light = Lighting(ambient=0.1, lamps=(lamp,))
    r = render_view(rig4, "left", [plane], light, seed=0, noise_scale=0.0)
    cam = rig4.left
    w, h = cam.camera.image_size
    q = np.round([[w * 0.2, h * 0.3], [w * 0.5, h * 0.5], [w * 0.8, h * 0.7]])
    v = cam.camera.unproject(q)
    p = v * (800.0 / v[:, 2:3])  # on the plane z = 800 of the left camera frame
    e = 0.1 + lamp.irradiance_at(p, np.tile([0.0, 0.0, -1.0], (3, 1)))
    # the formula itself: inverse square, cos(incidence), cos^2 off the beam axis
    to = lamp_pos - p
    d = np.linalg.norm(to, axis=1)
    axis = np.array([0.0, 0.0, 800.0]) - lamp_pos
    cos_a = -(to @ axis) / (d * np.linalg.norm(axis))
    expected = 0.8 * (np.linalg.norm(axis) / d) ** 2 * cos_a**2 * (-to[:, 2] / d)
    assert np.allclose(e - 0.1, expected, rtol=1e-12)
    signal = r.signal_e[q[:, 1].astype(int), q[:, 0].astype(int)]
    cos4 = 1.0 / (1.0 + np.sum(v[:, :2] ** 2, axis=1)) ** 2
    measured = signal / (cos4 * cam.config.sensor.exposure_e * 0.5)
    assert np.allclose(measured, e, rtol=0.01)
    # a blocker between the lamp and the middle point leaves it ambient only
    blocker = SceneObject(
        trimesh.creation.box(extents=(40.0, 40.0, 40.0)),
        RigidTransform(np.eye(3), 0.5 * (lamp_pos + p[1]), "world", "blocker"),
    )
    view_free = visible_points(rig4, "left", [plane, blocker], p[1:2])
    assert view_free.all(), "the blocker must not hide the point from the camera"
    r2 = render_view(rig4, "left", [plane, blocker], light, seed=0, noise_scale=0.0)
    s2 = r2.signal_e[int(q[1, 1]), int(q[1, 0])]
    assert s2 / (cos4[1] * cam.config.sensor.exposure_e * 0.5) == pytest.approx(0.1, rel=0.01)
