"""Fringe-scan renders: decoded against their ground truth, against render_view, hidden
surfaces stay hidden."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from probescan.sim import objects as O
from probescan.sim import render
from probescan.sim import volume as V
from probescan.sim.materials import Lamp, Lighting, Material
from probescan.sim.render import render_view, visible_points
from probescan.sim.rig import paper_rig
from probescan.sim.sampling import antithetic
from probescan.sim.scan import SCAN_LIGHTING, render_pattern_images, render_scan
from probescan.structured_light.decode import decode
from probescan.structured_light.patterns import render_patterns
from probescan.structured_light.presets import phase_shift_graycode

SEQUENCE = phase_shift_graycode(1024, 768)


@pytest.fixture(scope="module")
def rig4():
    return paper_rig(binning=4.0)


@pytest.fixture(scope="module")
def plane_scan(rig4):
    """The plate behind the volume's centre with a sphere in front of it: the sphere
    casts a shadow on the plate."""
    vol = V.measuring_volume(rig4)
    R = vol.T_world_volume.R
    plate = O.place(O.plane(), vol.point_world([0.0, 0.0, 0.3])[0], R)
    ball = O.place(O.sphere(), vol.point_world([0.2, -0.2, -0.6])[0], R)
    return render_scan(rig4, [plate, ball], SEQUENCE, seed=3)


def test_decoded_plane_matches_the_truth(plane_scan):
    assert len(plane_scan.left) == len(plane_scan.right) == len(SEQUENCE.frames)
    assert plane_scan.object_names == ("plane", "sphere")
    for images, truth in (
        (plane_scan.left, plane_scan.truth_left),
        (plane_scan.right, plane_scan.truth_right),
    ):
        maps = decode(images, SEQUENCE)
        plate = truth.lit & ~truth.mixed & (truth.object_index == 0)
        assert plate.sum() > 50000
        # the decoder drops pixels that straddle a Gray-stripe edge (bit contrast < 5):
        # 3 % at binning 4, where a pixel spans 2.2 projector pixels
        assert maps.valid[plate].mean() > 0.95
        ok = plate & maps.valid
        du = maps.u[ok] - truth.u_px[ok]
        dv = maps.v[ok] - truth.v_px[ok]
        assert np.sqrt(np.mean(du**2)) < 0.1 and np.sqrt(np.mean(dv**2)) < 0.1
        assert abs(du.mean()) < 0.01 and abs(dv.mean()) < 0.01  # no bias
        # the sphere's shadow on the plate: seen, unlit, and decoded as invalid
        shadow = ~truth.lit & ~truth.mixed & (truth.object_index == 0)
        assert shadow.sum() > 500
        assert not maps.valid[shadow].any()
        assert np.isnan(truth.u_px[shadow]).all() and np.isfinite(truth.p_world[shadow]).all()


def test_truth_lies_on_the_surfaces(plane_scan, rig4):
    truth = plane_scan.truth_left
    hit = truth.object_index >= 0
    p = truth.p_world[hit]
    assert np.isnan(truth.p_world[~hit]).all()
    # the true point is on the pixel's ray and projects to (u, v) in the projector
    cam = rig4.left
    q = cam.camera.project(cam.T_world_cam.inverse().apply(p))
    rows, cols = np.nonzero(hit)
    np.testing.assert_allclose(q, np.column_stack([cols, rows]), atol=1e-6)
    lit = truth.lit[hit]
    pr = rig4.projector
    q_proj = pr.camera.project(pr.T_world_proj.inverse().apply(p[lit]))
    np.testing.assert_allclose(q_proj[:, 0], truth.u_px[hit][lit], atol=1e-9)
    np.testing.assert_allclose(q_proj[:, 1], truth.v_px[hit][lit], atol=1e-9)


def test_scan_equals_render_view_frame_by_frame(monkeypatch):
    """The linear re-shading gives render_view's images when both draw the same
    sub-pixel samples: every frame, without refinement; with it, the pixels refined by
    one and not the other differ (Gray-stripe edges, which render_view refines)."""
    rig8 = paper_rig(binning=8.0)
    obj = O.default_object("dumbbell", rig8)
    patterns = render_patterns(SEQUENCE)
    white, black = SEQUENCE.index_of("white"), SEQUENCE.index_of("black")
    gray = next(i for i, f in enumerate(SEQUENCE.frames) if type(f).__name__ == "GrayFrame")
    phase = next(i for i, f in enumerate(SEQUENCE.frames) if type(f).__name__ == "PhaseFrame")
    plain = render_scan(rig8, [obj], SEQUENCE, seed=0, noise_scale=0.0, refine_samples_per_side=2)
    refined = render_scan(rig8, [obj], SEQUENCE, seed=0, noise_scale=0.0)
    monkeypatch.setattr(render, "stratified", antithetic)

    def view(k, refine):
        lighting = Lighting(ambient=SCAN_LIGHTING.ambient, pattern=patterns[k])
        return render_view(
            rig8,
            "right",
            obj.scene_objects,
            lighting,
            seed=0,
            noise_scale=0.0,
            refine_samples_per_side=refine,
        ).image.astype(int)

    for k in (white, black, phase, gray):
        diff = np.abs(view(k, 2) - plain.right[k])
        assert diff.max() <= 1 and np.mean(diff == 0) > 0.999  # float rounding only
    for k, same in ((white, 0.98), (black, 0.98), (gray, 0.95)):
        diff = np.abs(view(k, 6) - refined.right[k])
        assert np.mean(diff == 0) > same and np.mean(diff <= 8) > 0.999


def test_dumbbell_truth_on_scanned_pixels(rig4):
    obj = O.default_object("dumbbell", rig4)
    seq = phase_shift_graycode(1024, 768, steps=4, directions=("vertical",))
    scan = render_scan(rig4, [obj], seq, seed=1)
    truth = scan.truth_left
    hit = truth.object_index >= 0
    assert hit.sum() > 5000
    d = obj.truth.distance_mm(truth.p_world[hit])
    assert np.abs(d).max() < 0.0006  # the spheres' and bar's tessellation
    # every sphere pixel is on its own sphere
    for k, sphere in enumerate(obj.truth.spheres):
        on = truth.object_index == scan.object_names.index(obj.scene_objects[k].name)
        assert np.abs(sphere.distance_mm(truth.p_world[on])).max() < 0.0006
    maps = decode(scan.left, seq)
    assert maps.valid[hit & truth.lit & ~truth.mixed].mean() > 0.95
    assert np.isnan(maps.v).all()  # one direction only


def test_bore_inside_is_not_reconstructable(rig4):
    """Left pixels that decode on the bore's inside see points the right camera cannot
    see, so no stereo match can put a point there."""
    obj = O.default_object("bore-block", rig4)
    scan = render_scan(rig4, [obj], SEQUENCE, seed=2)
    truth = scan.truth_left
    maps = decode(scan.left, SEQUENCE)
    p_obj = (
        obj.T_world_obj.inverse().apply(truth.p_world.reshape(-1, 3)).reshape(truth.p_world.shape)
    )
    rho = np.hypot(p_obj[..., 0], p_obj[..., 1])
    inside = (truth.object_index == 0) & (rho < obj.truth.bore_radius_mm + 1e-3)
    inside &= p_obj[..., 2] > 5.0
    seen_inside = inside & maps.valid
    assert seen_inside.sum() > 20  # the left camera sees the far wall, lit
    right = visible_points(rig4, "right", obj.scene_objects, truth.p_world[seen_inside])
    assert not right.any()


def test_deterministic_noise_and_bad_input(rig4):
    rig8 = paper_rig(binning=8.0)
    obj = O.default_object("plane", rig8)
    seq = phase_shift_graycode(1024, 768, steps=3, directions=("horizontal",))
    a = render_scan(rig8, [obj], seq, seed=5)
    b = render_scan(rig8, [obj], seq, seed=5)
    c = render_scan(rig8, [obj], seq, seed=6)
    assert all(
        np.array_equal(x, y) for x, y in zip(a.left + a.right, b.left + b.right, strict=True)
    )
    assert not np.array_equal(a.left[0], c.left[0])
    assert not np.array_equal(a.left[0], a.right[0])
    with pytest.raises(ValueError, match="1280x720 projector"):
        render_scan(rig8, [obj], phase_shift_graycode(1280, 720), seed=0)
    with pytest.raises(ValueError, match="pattern must be None"):
        render_scan(rig8, [obj], seq, seed=0, lighting=Lighting(pattern=np.zeros((768, 1024))))


def test_scan_has_the_lamps_highlights_as_render_view(monkeypatch):
    """A glossy plate under a lamp with ``specular``: the scan's frame is render_view's
    image (same samples, no refinement), highlight included."""
    rig8 = paper_rig(binning=8.0)
    vol = V.measuring_volume(rig8)
    glossy = Material(albedo=0.4, specular=0.8, shininess=20.0)
    plate = O.place(O.plane(material=glossy), vol.point_world([0.0, 0.0, 0.0])[0],
                    vol.T_world_volume.R)  # fmt: skip
    centre = vol.point_world([0.0, 0.0, 0.0])[0]
    lamp = Lamp(rig8.rig_centre_world + [0.0, -60.0, 0.0], centre, irradiance=2.0,
                shadows=False, specular=True)  # fmt: skip
    dark = np.zeros((768, 1024), np.uint8)
    images = {}
    for specular in (True, False):
        room = Lighting(ambient=0.05, lamps=(dataclasses.replace(lamp, specular=specular),))
        _, right = render_pattern_images(rig8, [plate], [dark], seed=0, noise_scale=0.0,
                                         lighting=room, refine_samples_per_side=2)  # fmt: skip
        images[specular] = right[0].astype(int)
    assert images[True].max() > images[False].max() + 20  # the highlight is there
    monkeypatch.setattr(render, "stratified", antithetic)
    view = render_view(rig8, "right", plate.scene_objects,
                       Lighting(ambient=0.05, pattern=dark, lamps=(lamp,)), seed=0,
                       noise_scale=0.0, refine_samples_per_side=2).image.astype(int)  # fmt: skip
    diff = np.abs(view - images[True])
    assert diff.max() <= 1 and np.mean(diff == 0) > 0.999  # float rounding only
