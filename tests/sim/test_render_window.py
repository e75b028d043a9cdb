"""The renderer's additions for moving, glossy, small objects: windowed signals, motion
blur from time-sampled poses, lamp highlights."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from probescan.geometry.transform import RigidTransform
from probescan.sim import sampling
from probescan.sim.compositing import render_over_backplate
from probescan.sim.materials import Lamp, Lighting, Material, SceneObject
from probescan.sim.render import render_signal, render_view
from probescan.sim.rig import paper_rig


@pytest.fixture(scope="module")
def rig4():
    return paper_rig(binning=4.0)


def _card(T, albedo_fn=None, material=None, motion=()):
    mesh = trimesh.creation.box(
        extents=(120.0, 90.0, 2.0), transform=trimesh.transformations.translation_matrix([0, 0, 1])
    )
    material = material or Material(albedo_fn=albedo_fn)
    return SceneObject(mesh, T, material, "card", motion)


def _checker(p_obj, n_obj):
    i = np.floor(p_obj[:, 0] / 10.0) + np.floor(p_obj[:, 1] / 10.0)
    return np.where(i % 2 == 0, 0.05, 0.85)


def _pose(x=0.0, z=700.0):
    return RigidTransform(np.eye(3), [x, 0.0, z], "world", "card")


def test_a_window_equals_the_full_render_inside_it(rig4):
    objects = [_card(_pose(), _checker)]
    full = render_view(rig4, "left", objects, seed=0, noise_scale=0.0)
    win = render_signal(rig4, "left", objects, window=(100, 60, 300, 200))
    assert win.window == (100, 60, 300, 200)
    assert win.signal_e.shape == (140, 200)
    ref = full.signal_e[60:200, 100:300]
    # the sub-pixel samples differ (drawn for the window's pixels), the scene does not:
    # away from edges the signals agree exactly, on edges within the sampling noise
    diff = np.abs(win.signal_e - ref) / ref.max()
    assert np.median(diff) < 1e-4
    assert np.percentile(diff, 99) < 0.1
    assert win.signal_e.mean() == pytest.approx(ref.mean(), rel=2e-3)
    assert np.nanmax(np.abs(win.depth_mm - full.depth_mm[60:200, 100:300])) < 0.01


def test_a_window_outside_the_image_is_refused(rig4):
    with pytest.raises(ValueError, match="outside"):
        render_signal(rig4, "left", [_card(_pose(), _checker)], window=(500, 0, 600, 10))


def test_motion_blur_spreads_an_edge_over_the_path(rig4):
    half = lambda p, n: np.where(p[:, 0] < 0, 0.05, 0.85)  # noqa: E731
    still = render_signal(rig4, "left", [_card(_pose(), half)], samples_per_side=4)
    path = tuple(_pose(x) for x in np.linspace(-3.0, 3.0, 4))  # 8 mm of travel in 4 steps
    moving = render_signal(rig4, "left", [_card(_pose(), half, motion=path)], samples_per_side=4)
    row = still.signal_e.shape[0] // 2

    def width(profile):
        lo, hi = profile.min(), profile.max()
        inside = (profile > lo + 0.1 * (hi - lo)) & (profile < hi - 0.1 * (hi - lo))
        return np.count_nonzero(inside)

    w_still = width(still.signal_e[row, 150:250])
    w_moving = width(moving.signal_e[row, 150:250])
    px_per_mm = rig4.left.camera.K[0, 0] / 700.0
    # four poses 2 mm apart spread the edge over about 6 mm of the image
    assert w_moving > w_still + 0.6 * 6.0 * px_per_mm
    # the mean signal (the light collected) is the same
    assert moving.signal_e[row, 150:250].mean() == pytest.approx(
        still.signal_e[row, 150:250].mean(), rel=0.02
    )


def test_motion_poses_must_agree_in_number(rig4):
    a = _card(_pose(-60.0), _checker, motion=(_pose(-60.0), _pose(-59.0)))
    b = _card(_pose(60.0), _checker, motion=(_pose(60.0), _pose(61.0), _pose(62.0)))
    with pytest.raises(ValueError, match="number of poses"):
        render_signal(rig4, "left", [a, b])


def test_a_specular_lamp_makes_a_highlight_at_the_mirror_point(rig4):
    lamp_pos = np.array([60.0, -40.0, 0.0])  # its mirror point (30, -20, 700) is on the card
    aim = np.array([0.0, 0.0, 700.0])
    card = [_card(_pose(), material=Material(albedo=0.3, specular=0.6, shininess=300.0))]
    matte = [_card(_pose(), material=Material(albedo=0.3))]
    lights = {
        s: Lighting(ambient=0.0, background=0.0, lamps=(Lamp(lamp_pos, aim, 1.0, 0.0, False, s),))
        for s in (False, True)
    }
    glossy = render_signal(rig4, "left", card, lights[True]).signal_e
    plain = render_signal(rig4, "left", card, lights[False]).signal_e
    assert np.allclose(plain, render_signal(rig4, "left", matte, lights[True]).signal_e)
    lobe = glossy - plain
    assert lobe.min() >= -1e-6 and lobe.max() > 0.2 * plain.max()
    # the highlight lies where the lamp's mirror image (in the card's plane) is seen
    mirrored = np.array([lamp_pos[0], lamp_pos[1], 2 * 700.0 - lamp_pos[2]])
    q = rig4.left.camera.project((mirrored * 700.0 / mirrored[2])[None])[0]
    peak = np.unravel_index(np.argmax(lobe), lobe.shape)
    assert np.hypot(peak[1] - q[0], peak[0] - q[1]) < 2.0


def test_a_backplate_stands_in_for_the_room_behind_an_object(rig4):
    room = [_card(RigidTransform(np.eye(3), [0.0, 0.0, 900.0], "world", "wall"), _checker)]
    small = trimesh.creation.box(extents=(20.0, 20.0, 20.0))
    thing = SceneObject(small, _pose(z=650.0), Material(albedo=0.5), "thing")
    plate = render_signal(rig4, "left", room)
    both = render_signal(rig4, "left", [thing, *room])
    over = render_signal(rig4, "left", [thing], window=(120, 80, 280, 220), backplate=plate)
    x0, y0, x1, y1 = over.window
    ref = both.signal_e[y0:y1, x0:x1]
    away = over.coverage == 0
    # the room seen past the object is the plate's, depth and all
    seen = plate.depth_mm[y0:y1, x0:x1][away]
    assert np.isfinite(seen).sum() > 1000
    assert np.allclose(over.depth_mm[away], seen, atol=0.01, equal_nan=True)
    diff = np.abs(over.signal_e - ref) / ref.max()
    assert np.median(diff[away]) < 1e-4 and np.median(diff[over.coverage == 1]) < 1e-3
    assert over.signal_e.mean() == pytest.approx(ref.mean(), rel=5e-3)
    with pytest.raises(ValueError, match="whole image"):
        render_signal(rig4, "left", [thing], window=(0, 0, 10, 10), backplate=over)


def test_surfaces_without_refine_edges_are_not_supersampled_again(rig4):
    plain = Material(albedo_fn=_checker, refine_edges=False)
    # a wall behind fills the view: every pixel's first samples hit a surface that opts out
    wall = SceneObject(
        trimesh.creation.box(extents=(2000.0, 2000.0, 2.0)),
        RigidTransform(np.eye(3), [0.0, 0.0, 900.0], "world", "wall"),
        Material(albedo=0.3, refine_edges=False),
    )
    objects = [_card(_pose(), material=plain), wall]
    coarse = render_signal(rig4, "left", objects, refine_samples_per_side=1)
    skipped = render_signal(rig4, "left", objects, refine_samples_per_side=6)
    refined = render_signal(
        rig4, "left", [_card(_pose(), _checker), wall], refine_samples_per_side=6
    )
    assert np.array_equal(coarse.signal_e, skipped.signal_e)
    assert not np.array_equal(coarse.signal_e, refined.signal_e)


def _shadow_scene():
    """A card 0.7 m away in front of a wall at 0.9 m, lit by a lamp above the rig: the
    card's shadow falls on the wall below the card, apart from it in the image."""
    wall_mesh = trimesh.creation.box(extents=(1500.0, 1200.0, 10.0))
    wall = SceneObject(
        wall_mesh,
        RigidTransform(np.eye(3), [0.0, 0.0, 905.0], "world", "obj"),
        Material(albedo=0.7),
        "wall",
    )
    card = _card(RigidTransform(np.eye(3), [0.0, -40.0, 700.0], "world", "card"), _checker)
    lamp = Lamp(np.array([0.0, -300.0, 400.0]), np.array([0.0, 0.0, 900.0]), 1.0, 0.0)
    return card, wall, Lighting(ambient=0.3, lamps=(lamp,))


def test_render_over_backplate_is_the_full_render_with_the_shadow(rig4):
    card, wall, lighting = _shadow_scene()
    full = render_signal(rig4, "left", [card, wall], lighting)
    plate = render_signal(rig4, "left", [wall], lighting)
    comp, windows = render_over_backplate(rig4, "left", [card], [wall], lighting, plate)
    assert comp.window == full.window
    # two windows: the card and, apart from it, its shadow on the wall
    assert len(windows) == 2
    diff = np.abs(comp.signal_e - full.signal_e) / full.signal_e.max()
    assert np.median(diff) < 1e-4
    assert np.percentile(diff, 99.5) < 0.05
    assert comp.signal_e.mean() == pytest.approx(full.signal_e.mean(), rel=2e-3)
    # the shadow is there: without it (the plain backplate) the wall is brighter
    on_wall = full.depth_mm > 850.0
    shadow = on_wall & ((plate.signal_e - full.signal_e) > 0.2 * plate.signal_e)
    x0, y0, x1, y1 = windows[1]
    assert shadow[y0:y1, x0:x1].sum() > 0.95 * shadow.sum() > 100
    assert np.abs(comp.signal_e - full.signal_e)[shadow].max() < 0.05 * full.signal_e.max()


def test_render_over_backplate_without_change_is_the_backplate(rig4):
    card, wall, lighting = _shadow_scene()
    plate = render_signal(rig4, "left", [wall], lighting)
    behind = _card(RigidTransform(np.eye(3), [0.0, 0.0, -500.0], "world", "card"), _checker)
    comp, windows = render_over_backplate(rig4, "left", [behind], [wall], lighting, plate)
    assert windows == ()
    assert np.array_equal(comp.signal_e, plate.signal_e)
    with pytest.raises(ValueError, match="whole image"):
        part = render_signal(rig4, "left", [wall], lighting, window=(0, 0, 50, 50))
        render_over_backplate(rig4, "left", [card], [wall], lighting, part)


def test_frames_over_one_backplate_follow_the_moving_object_and_every_lamp(rig4):
    # the backplate's shadow rays are made once per lamp and kept: a second frame with the
    # card moved, and frames under two lamps, must still be the full render of their scene
    card, wall, lighting = _shadow_scene()
    moved = _card(RigidTransform(np.eye(3), [30.0, -10.0, 720.0], "world", "card"), _checker)
    lamp = lighting.lamps[0]
    other = Lamp(np.array([250.0, 200.0, 450.0]), lamp.aim_world, 1.0, 0.0)
    two_lamps = Lighting(ambient=lighting.ambient, lamps=(lamp, other))
    for light in (lighting, two_lamps):
        plate = render_signal(rig4, "left", [wall], light)
        for obj in (card, moved):
            full = render_signal(rig4, "left", [obj, wall], light)
            comp, _ = render_over_backplate(rig4, "left", [obj], [wall], light, plate)
            diff = np.abs(comp.signal_e - full.signal_e) / full.signal_e.max()
            assert np.percentile(diff, 99.5) < 0.05
            assert comp.signal_e.mean() == pytest.approx(full.signal_e.mean(), rel=2e-3)
            # every shadow is there (each lamp's shadow rays its own)
            shadow = (full.depth_mm > 850.0) & (
                (plate.signal_e - full.signal_e) > 0.1 * plate.signal_e
            )
            assert shadow.sum() > 100
            assert np.abs(comp.signal_e - full.signal_e)[shadow].max() < 0.05 * full.signal_e.max()


def test_a_render_does_not_depend_on_how_many_rays_a_pass_traces(rig4, monkeypatch):
    # the sub-pixel samples are drawn from one stream pass after pass
    card = _card(_pose(), _checker)
    lighting = Lighting(ambient=0.5)
    one = render_signal(rig4, "left", [card], lighting)
    monkeypatch.setattr(sampling, "CHUNK_RAYS", 1 << 11)
    many = render_signal(rig4, "left", [card], lighting)
    assert np.array_equal(one.signal_e, many.signal_e)
