"""The renderer against the physics it claims: noise model, sensor limits, projector
geometry, shadows, distortion, blur, textures."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from probescan.camera.model import Camera
from probescan.geometry.transform import RigidTransform
from probescan.sim.materials import Lighting, Material, SceneObject
from probescan.sim.rays import sample_rays
from probescan.sim.realism import edge_stats
from probescan.sim.render import render_stereo, render_view
from probescan.sim.rig import PAPER_LEFT, PAPER_RIGHT, ProjectorConfig, SensorConfig, paper_rig
from probescan.sim.sensor import sensor_readout


def _plane(T_world_obj, size=(600.0, 500.0), material=None):
    """A thin slab whose front face is z = 0 of its frame (normal -z)."""
    mesh = trimesh.creation.box(
        extents=(*size, 2.0), transform=trimesh.transformations.translation_matrix([0, 0, 1.0])
    )
    return SceneObject(mesh, T_world_obj, material or Material(albedo=0.8))


def _half_plane_albedo(p_obj, n_obj):
    # dark above y = 0, white below, on the front face
    return np.where(p_obj[:, 1] < 0, 0.05, 0.85)


def _facing(rig, distance):
    """Pose of a plane facing the left camera at ``distance`` on its axis."""
    return RigidTransform(np.eye(3), [0.0, 0.0, distance], "world", "obj")


@pytest.fixture(scope="module")
def rig4():
    return paper_rig(binning=4.0)


@pytest.mark.parametrize(
    ("camera", "tol_px"),
    [
        (PAPER_LEFT.binned(4.0).camera(), 1e-4),
        (
            Camera(
                [[400.0, 0, 161.3], [0, 400.0, 118.7], [0, 0, 1]],
                [-0.3, 0.12, 1e-3, -2e-3, 0],
                (320, 240),
            ),
            1e-3,
        ),
    ],
)
def test_sample_rays_reproject_exactly(camera, tol_px):
    w, h = camera.image_size
    rng = np.random.default_rng(0)
    pix = rng.integers(0, w * h, 500)
    pix[:4] = [0, w - 1, w * (h - 1), w * h - 1]  # the corners, where distortion is largest
    off = rng.uniform(-0.5, 0.5, (500, 4, 2))
    q = np.stack([pix % w, pix // w], axis=1)[:, None, :] + off
    back = camera.project(sample_rays(camera, pix, off))
    assert np.abs(back - q.reshape(-1, 2)).max() < tol_px


@pytest.mark.parametrize("noise_scale", [1.0, 0.5])
def test_noise_variance_follows_poisson_gaussian(noise_scale):
    sensor = SensorConfig(bit_depth=12, full_well_e=10000.0, read_noise_e=12.0)
    rng = np.random.default_rng(1)
    g = sensor.gain
    # 30 e- is drawn from the Poisson law itself, the others from its normal approximation
    for level_e in (30.0, 150.0, 1000.0, 4000.0, 8000.0):
        img = sensor_readout(
            sensor, np.full((300, 300), level_e), rng=rng, noise_scale=noise_scale
        ).astype(np.float64)
        expected_mean = (level_e + sensor.black_level_e) * g
        expected_var = noise_scale**2 * g**2 * (level_e + sensor.read_noise_e**2) + 1 / 12
        assert img.mean() == pytest.approx(expected_mean, abs=4 * np.sqrt(expected_var / img.size))
        assert img.var() == pytest.approx(expected_var, rel=0.04)


def test_rendered_noise_matches_model_per_pixel(rig4):
    obj = _plane(_facing(rig4, 700.0), material=Material(albedo_fn=_half_plane_albedo))
    r = render_view(rig4, "left", [obj], seed=3)
    s = rig4.left.config.sensor
    g = s.gain
    ok = r.signal_e < 0.95 * s.full_well_e
    predicted = (r.signal_e[ok] + s.black_level_e) * g
    sd = np.sqrt(g**2 * (r.signal_e[ok] + s.read_noise_e**2) + 1 / 12)
    z = (r.image[ok] - predicted) / sd
    assert abs(z.mean()) < 0.02
    assert z.std() == pytest.approx(1.0, abs=0.03)


def test_saturation_and_quantisation():
    rng = np.random.default_rng(2)
    for bits, dtype in ((8, np.uint8), (12, np.uint16)):
        sensor = SensorConfig(bit_depth=bits)
        signal = np.linspace(0, 2 * sensor.full_well_e, 4000).reshape(40, 100)
        img = sensor_readout(sensor, signal, rng=rng, noise_scale=0.0)
        assert img.dtype == dtype
        expected = np.clip(
            np.rint((np.minimum(signal, sensor.full_well_e) + sensor.black_level_e) * sensor.gain),
            0,
            sensor.max_dn,
        )
        np.testing.assert_array_equal(img, expected)
        assert img.max() == sensor.max_dn
        noisy = sensor_readout(sensor, signal, rng=rng)
        assert noisy.max() == sensor.max_dn
        assert np.all(noisy[signal > 1.2 * sensor.full_well_e] == sensor.max_dn)


def test_render_is_deterministic_given_the_seed(rig4):
    obj = _plane(_facing(rig4, 650.0), material=Material(albedo_fn=_half_plane_albedo))
    a = render_view(rig4, "left", [obj], seed=5)
    b = render_view(rig4, "left", [obj], seed=5)
    c = render_view(rig4, "left", [obj], seed=6)
    np.testing.assert_array_equal(a.image, b.image)
    assert np.any(a.image != c.image)
    np.testing.assert_array_equal(a.signal_e, c.signal_e)
    # the stereo render (two threads) gives the same noise-free signal as one camera alone,
    # and the same images on every call
    left, right = render_stereo(rig4, [obj], seed=5)
    np.testing.assert_array_equal(left.signal_e, a.signal_e)
    again = render_stereo(rig4, [obj], seed=5)
    np.testing.assert_array_equal(again[0].image, left.image)
    np.testing.assert_array_equal(again[1].image, right.image)
    assert np.any(left.image != right.image)


def _projector_point_in_camera(rig, cam, q_proj, plane_z):
    """Where the ray of projector pixel q_proj meets the plane z = plane_z (world), as
    seen by camera ``cam``."""
    proj = rig.projector
    v = proj.T_world_proj.rotate(proj.camera.unproject(np.asarray(q_proj, float)[None])[0])
    o = proj.T_world_proj.t
    p = o + (plane_z - o[2]) / v[2] * v
    return cam.camera.project(cam.T_world_cam.inverse().apply(p[None]))[0]


def test_projector_pixel_lights_the_predicted_camera_pixel(rig4):
    pattern = np.zeros((768, 1024), np.uint8)
    u0, v0 = 600, 300
    pattern[v0 - 1 : v0 + 2, u0 - 1 : u0 + 2] = 255  # a 3x3 block centred on (u0, v0)
    obj = _plane(_facing(rig4, 720.0))
    light = Lighting(ambient=0.0, pattern=pattern, background=0.0)
    for cam, r in zip(
        rig4.cameras, render_stereo(rig4, [obj], light, seed=0, noise_scale=0.0), strict=True
    ):
        q = _projector_point_in_camera(rig4, cam, (u0, v0), 720.0)
        s = r.signal_e.astype(np.float64)
        s -= np.median(s)  # the projector's black level lights everything a little
        x0, y0 = int(round(q[0])), int(round(q[1]))
        win = s[y0 - 6 : y0 + 7, x0 - 6 : x0 + 7]
        ys, xs = np.mgrid[y0 - 6 : y0 + 7, x0 - 6 : x0 + 7]
        centroid = np.array([(win * xs).sum(), (win * ys).sum()]) / win.sum()
        assert np.linalg.norm(centroid - q) < 0.05, (cam.name, centroid, q)
        assert win.max() > 50 * np.abs(s[:20, :20]).max() + 1


def test_occluder_casts_the_predicted_shadow(rig4):
    plane_z = 760.0
    box_c = np.array([60.0, 10.0, 600.0])
    box_half = np.array([25.0, 20.0, 10.0])
    occluder = SceneObject(
        trimesh.creation.box(extents=2 * box_half),
        RigidTransform(np.eye(3), box_c, "world", "obj"),
        Material(0.5),
    )
    objects = [_plane(_facing(rig4, plane_z)), occluder]
    light = Lighting(ambient=0.05, pattern=np.full((768, 1024), 255, np.uint8))
    r = render_view(rig4, "left", objects, light, seed=0, noise_scale=0.0)
    cam = rig4.left
    w, h = cam.camera.image_size
    v = cam.camera.pixel_rays_grid().reshape(-1, 3)
    p = v * (plane_z / v[:, 2:3])  # left camera = world

    def hits_box(o, d):
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (box_c - box_half - o) / d
            t2 = (box_c + box_half - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        return (tmax >= np.maximum(tmin, 0)) & (tmin <= 1)

    seen_box = hits_box(np.zeros(3), p).reshape(h, w)
    shadow = hits_box(p, rig4.T_world_proj.t - p).reshape(h, w) & ~seen_box
    lit = ~shadow & ~seen_box
    from scipy.ndimage import binary_erosion

    shadow_core, lit_core = binary_erosion(shadow, iterations=3), binary_erosion(lit, iterations=3)
    assert shadow_core.sum() > 200, "the test scene casts no shadow in view"
    s = r.signal_e
    threshold = 0.5 * (np.median(s[shadow_core]) + np.median(s[lit_core]))
    assert np.median(s[lit_core]) > 8 * np.median(s[shadow_core])
    assert np.mean(s[shadow_core] < threshold) > 0.999
    assert np.mean(s[lit_core] > threshold) > 0.999


def _edge_rows(signal, cols, level_lo, level_hi, rows):
    """Sub-pixel row of a dark-above, bright-below edge in each column, by the area of the
    transition (exact for a pixel-integrated edge under any symmetric blur)."""
    r0, r1 = rows
    band = signal[r0:r1, cols].astype(np.float64)
    return r0 - 0.5 + np.sum((level_hi - band) / (level_hi - level_lo), axis=0)


def test_straight_edge_curves_as_the_lens_predicts():
    strong = dataclasses.replace(PAPER_LEFT, dist=(-0.35, 0.15, 0.0, 0.0, 0.0))
    rig = paper_rig(left=strong, right=PAPER_RIGHT, binning=2.0)
    rig = paper_rig(
        left=dataclasses.replace(
            rig.left.config, sensor=dataclasses.replace(rig.left.config.sensor, vignetting=False)
        ),
        right=rig.right.config,
    )
    y_edge = -105.0  # a horizontal straight edge near the top of the image
    obj = _plane(
        RigidTransform(np.eye(3), [0.0, y_edge, 700.0], "world", "obj"),
        material=Material(albedo_fn=_half_plane_albedo),
    )
    r = render_view(rig, "left", [obj], seed=0, noise_scale=0.0)
    cols = np.arange(20, 780, 8)
    x_line = np.linspace(-400, 400, 4001)
    q_line = rig.left.camera.project(
        np.stack([x_line, np.full_like(x_line, y_edge), np.full_like(x_line, 700.0)], 1)
    )
    predicted = np.interp(cols, q_line[:, 0], q_line[:, 1])
    band = (int(predicted.min()) - 12, int(predicted.max()) + 13)
    measured = _edge_rows(r.signal_e, cols, 0.05 * 8000, 0.85 * 8000, band)
    assert np.ptp(predicted) > 4, "the lens should bend this edge by several pixels"
    assert np.sqrt(np.mean((measured - predicted) ** 2)) < 0.03  # 6x6 sampling: ~0.02


def _ideal_edge_image(y_edge, sigma, shape, lo, hi):
    """Rows of a horizontal step at y_edge blurred by a Gaussian and integrated over each
    pixel's box (closed form: the integral of the normal CDF)."""
    from scipy.stats import norm

    def integral(u):
        return u * norm.cdf(u) + norm.pdf(u)

    r = np.arange(shape[0], dtype=np.float64)
    a, b = (r - 0.5 - y_edge) / sigma, (r + 0.5 - y_edge) / sigma
    frac = (integral(b) - integral(a)) * sigma
    col = lo + (hi - lo) * frac
    return np.repeat(col[:, None], shape[1], axis=1)


def test_defocus_widens_edges_as_the_thin_lens_predicts():
    rig = paper_rig(binning=2.0)
    widths = {}
    for z in (700.0, 420.0):
        obj = _plane(
            RigidTransform(np.eye(3), [0.0, 0.0, z], "world", "obj"),
            material=Material(albedo_fn=_half_plane_albedo),
        )
        r = render_view(rig, "left", [obj], seed=0, noise_scale=0.0)
        y = rig.left.camera.project(np.array([[0.0, 0.0, z]]))[0]
        corners = np.array([[380.0, y[1]], [420.0, y[1]]])
        widths[z] = edge_stats(r.signal_e, corners, (2, 1)).median_px
        sigma = float(np.hypot(rig.left.psf_sigma_px, rig.left.coc_px(np.array(z)) / 4))
        ideal = _ideal_edge_image(y[1], sigma, r.signal_e.shape, 0.05, 0.85)
        predicted = edge_stats(ideal, corners, (2, 1)).median_px
        assert widths[z] == pytest.approx(predicted, rel=0.05), (z, widths[z], predicted)
    assert widths[420.0] > 1.5 * widths[700.0]


def test_uv_texture_is_looked_up_at_the_hit_point(rig4):
    # a 200 x 200 mm quad facing the camera, its texture dark on the left half (u < 0.5)
    verts = np.array([[-100, -100, 0], [100, -100, 0], [100, 100, 0], [-100, 100, 0]], float)
    faces = np.array([[0, 2, 1], [0, 3, 2]])
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float)
    texture = np.full((64, 64), 0.9)
    texture[:, :32] = 0.1
    obj = SceneObject(
        trimesh.Trimesh(verts, faces, process=False),
        RigidTransform(np.eye(3), [10.0, 0.0, 650.0], "world", "obj"),
        Material(texture=texture, uv=uv),
    )
    r = render_view(rig4, "left", [obj], seed=0, noise_scale=0.0)
    x_edge = rig4.left.camera.project(np.array([[10.0, 0.0, 650.0]]))[0]
    row = r.signal_e[int(round(x_edge[1]))].astype(np.float64)
    lo, hi = (
        np.median(row[int(x_edge[0]) - 30 : int(x_edge[0]) - 10]),
        np.median(row[int(x_edge[0]) + 10 : int(x_edge[0]) + 30]),
    )
    assert hi > 5 * lo
    half = 0.5 * (lo + hi)
    i = int(x_edge[0]) - 10 + int(np.argmax(row[int(x_edge[0]) - 10 :] > half))
    crossing = i - 1 + (half - row[i - 1]) / (row[i] - row[i - 1])
    # the texture is bilinear between texel centres: its 50 % point is the u = 0.5 line
    assert crossing == pytest.approx(x_edge[0], abs=0.1)


def test_specular_highlight_at_the_mirror_point(rig4):
    plane_z = 700.0
    light = Lighting(ambient=0.0, pattern=np.full((768, 1024), 255, np.uint8), background=0.0)
    T = _facing(rig4, plane_z)
    diffuse = render_view(
        rig4, "left", [_plane(T, material=Material(albedo=0.3))], light, seed=0, noise_scale=0.0
    )
    shiny = render_view(
        rig4,
        "left",
        [_plane(T, material=Material(albedo=0.3, specular=0.5, shininess=400.0))],
        light,
        seed=0,
        noise_scale=0.0,
    )
    lobe = shiny.signal_e.astype(np.float64) - diffuse.signal_e
    assert lobe.min() >= -1e-3
    # mirror the projector centre in the plane; the camera sees the highlight on that line
    c = rig4.T_world_proj.t
    mirrored = np.array([c[0], c[1], 2 * plane_z - c[2]])
    p = mirrored * (plane_z / mirrored[2])
    q = rig4.left.camera.project(p[None])[0]
    peak = np.unravel_index(np.argmax(lobe), lobe.shape)
    assert np.hypot(peak[1] - q[0], peak[0] - q[1]) < 2.0


def test_projector_config_sets_the_throw():
    rig = paper_rig(projector=ProjectorConfig(throw_ratio=1.5))
    assert rig.projector.camera.fx == pytest.approx(1024 * 1.5)
