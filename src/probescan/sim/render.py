"""Image formation of the virtual rig by ray casting real geometry.

Each camera pixel is integrated over its sub-pixel samples (:mod:`probescan.sim.sampling`:
rays through the camera's own distortion model, cast against the scene's meshes by
:mod:`probescan.sim.raycast`, shaded by :mod:`probescan.sim.shading` under the lights of
:mod:`probescan.sim.materials` and :mod:`probescan.sim.projection`), edges integrated
again with more samples. Then the camera: the pixel's box integral (the mean of its
sub-pixel samples), diffraction + aberration PSF and thin-lens defocus from each pixel's
depth (:mod:`probescan.sim.optics`), cos^4 vignetting, Poisson-Gaussian sensor noise,
full well, black level, gain and quantisation (:mod:`probescan.sim.sensor`).
:mod:`probescan.sim.compositing` renders moving objects over a room rendered once.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from probescan.sim.materials import Lighting, SceneObject
from probescan.sim.optics import blur_varying, defocus_sigma
from probescan.sim.projection import ProjectorLight
from probescan.sim.raycast import RayScene, cached_scene, motion_scenes
from probescan.sim.rays import camera_ray_maps
from probescan.sim.rig import SimCamera, SimRig
from probescan.sim.sampling import (
    SAMPLER_SEED,
    Samples,
    needs_refinement,
    passes,
    refine_set,
    stratified,
    trace_samples,
)
from probescan.sim.sensor import sensor_readout


@dataclass(frozen=True, eq=False)
class Render:
    """One rendered camera image and its noise-free intermediates.

    Parameters
    ----------
    image : ndarray of shape (H, W), uint8 or uint16
        What the camera delivers (DN).
    signal_e : ndarray of shape (H, W), float32
        Expected electrons per pixel (after optics and vignetting, before noise and the
        full-well clip).
    depth_mm : ndarray of shape (H, W), float32
        Mean camera-frame z of the sub-pixel hits; NaN where nothing was hit.
    coverage : ndarray of shape (H, W), float32
        Fraction of a pixel's sub-pixel rays that hit the scene.
    """

    image: np.ndarray
    signal_e: np.ndarray
    depth_mm: np.ndarray
    coverage: np.ndarray


def _render_signal(
    cam: SimCamera,
    scene: RayScene | Sequence[RayScene],
    lighting: Lighting,
    light: ProjectorLight | None,
    n: int,
    n_refine: int,
    window: tuple[int, int, int, int] | None = None,
    backplate: tuple[np.ndarray, np.ndarray] | None = None,
    reuse: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Expected electrons, depth, coverage and (pre-optics) radiance of the pixels of
    ``window`` (x0, y0, x1, y1; the whole image when None), each of shape
    (y1 - y0, x1 - x0); ``backplate`` as :func:`~probescan.sim.sampling.trace_samples`'s.

    ``reuse`` (retrace, coverage), each (H * W,), with ``backplate``: only the pixels
    with ``retrace`` set are traced; the others keep the backplate's radiance, depth and
    coverage (the same scene there), and the optics blur them all together."""
    W, H = cam.camera.image_size
    x0, y0, x1, y1 = (0, 0, W, H) if window is None else window
    w, h = x1 - x0, y1 - y0
    n_pix = w * h
    all_pixels = np.arange(n_pix)
    if window is not None:
        all_pixels = (np.arange(y0, y1)[:, None] * W + np.arange(x0, x1)[None, :]).ravel()
    radiance = np.empty(n_pix)
    depth = np.full(n_pix, np.nan)
    coverage = np.empty(n_pix)
    albedo = np.zeros(n_pix)
    irradiance = np.zeros(n_pix)
    geometric = np.zeros(n_pix, bool)
    albedo_spread = np.zeros(n_pix)
    eligible = np.ones(n_pix, bool)
    traced = np.arange(n_pix)
    if reuse is not None:
        traced = np.flatnonzero(reuse[0][all_pixels])
        radiance[:] = backplate[0][all_pixels]
        depth[:] = backplate[1][all_pixels]
        coverage[:] = reuse[1][all_pixels]
        eligible[:] = False
        eligible[traced] = True
    first_scene = scene if isinstance(scene, RayScene) else scene[0]
    # object index + 1 (0: no hit) -> may its edges be refined
    refinable = np.array(
        [True] + [o.material.refine_edges for o in first_scene.objects], dtype=bool
    )
    # the sub-pixel sample positions are fixed (not drawn from the noise seed): a scene
    # renders to the same noise-free signal every time
    sampler = np.random.default_rng(SAMPLER_SEED)

    def store(rows, smp: Samples):
        radiance[rows] = smp.radiance.mean(axis=1)
        coverage[rows] = smp.hit.sum(axis=1) / smp.hit.shape[1]
        cnt = np.isfinite(smp.depth).sum(axis=1)
        with np.errstate(invalid="ignore"):
            depth[rows] = np.where(
                cnt > 0, np.nansum(smp.depth, axis=1) / np.maximum(cnt, 1), np.nan
            )

    def pix(rows):
        return all_pixels[rows]

    for rows in passes(traced, n):
        offsets = stratified(sampler, len(rows), n)
        smp = trace_samples(cam, scene, lighting, light, pix(rows), offsets, backplate)
        store(rows, smp)
        albedo[rows] = smp.albedo.mean(axis=1)
        irradiance[rows] = smp.irradiance.mean(axis=1)
        geometric[rows], albedo_spread[rows] = needs_refinement(smp)
        if not refinable.all():
            eligible[rows] = np.any(refinable[smp.obj + 1] & (smp.obj >= 0), axis=1) | np.all(
                smp.obj < 0, axis=1
            )
    if n_refine > n:
        # adaptive supersampling: pixels on edges are integrated again with n_refine^2
        # stratified samples
        todo = refine_set(geometric, albedo_spread, albedo, irradiance, h, w)
        todo = todo[eligible[todo]]
        for rows in passes(todo, n_refine):
            offsets = stratified(sampler, len(rows), n_refine)
            store(rows, trace_samples(cam, scene, lighting, light, pix(rows), offsets, backplate))
    radiance = radiance.reshape(h, w).astype(np.float32)
    depth = depth.reshape(h, w)
    blurred = blur_varying(radiance, defocus_sigma(cam, depth))
    sensor = cam.config.sensor
    signal = blurred.astype(np.float64) * sensor.exposure_e
    if sensor.vignetting:
        signal *= camera_ray_maps(cam.camera)[2][y0:y1, x0:x1]
    return signal, depth, coverage.reshape(h, w), radiance


def _render_camera(
    cam: SimCamera,
    scene: RayScene | Sequence[RayScene],
    lighting: Lighting,
    light: ProjectorLight | None,
    rng: np.random.Generator,
    noise_scale: float,
    n: int,
    n_refine: int,
) -> Render:
    signal, depth, coverage, _ = _render_signal(cam, scene, lighting, light, n, n_refine)
    image = sensor_readout(cam.config.sensor, signal, rng=rng, noise_scale=noise_scale)
    return Render(
        image, signal.astype(np.float32), depth.astype(np.float32), coverage.astype(np.float32)
    )


def _prepare(sim_rig: SimRig, objects: Sequence[SceneObject], lighting: Lighting):
    scenes = motion_scenes(objects, sim_rig.rig_centre_world)
    light = None
    if lighting.pattern is not None:
        light = ProjectorLight(sim_rig.projector, lighting.pattern, scenes[0])
    return (scenes[0] if len(scenes) == 1 else scenes), light


@dataclass(frozen=True, eq=False)
class SignalWindow:
    """The noise-free signal of a window of one camera's pixels.

    Parameters
    ----------
    signal_e : ndarray of shape (h, w), float64
        Expected electrons (optics, defocus and vignetting applied; no noise, no clip).
    depth_mm : ndarray of shape (h, w), float32
        Mean camera-frame z of the sub-pixel hits; NaN where nothing was hit.
    coverage : ndarray of shape (h, w), float32
        Fraction of each pixel's sub-pixel rays that hit the scene.
    window : (int, int, int, int)
        ``(x0, y0, x1, y1)``: these are the pixels ``[y0:y1, x0:x1]`` of the full image.
    radiance : ndarray of shape (h, w), float32
        Mean radiance of each pixel's samples, before the optics (blur, vignetting): what
        a later render may use as its ``backplate``.
    """

    signal_e: np.ndarray
    depth_mm: np.ndarray
    coverage: np.ndarray
    window: tuple[int, int, int, int]
    radiance: np.ndarray


_WINDOW_BLUR_MARGIN_PX = 12


def render_signal(
    sim_rig: SimRig,
    which: str,
    objects: Sequence[SceneObject],
    lighting: Lighting | None = None,
    *,
    window: tuple[int, int, int, int] | None = None,
    samples_per_side: int = 2,
    refine_samples_per_side: int = 6,
    backplate: SignalWindow | None = None,
    retrace: np.ndarray | None = None,
) -> SignalWindow:
    """The noise-free signal of one camera, of the whole image or of a window of it.

    What :func:`render_view` reads out through
    :func:`~probescan.sim.sensor.sensor_readout`. A window lets a small moving object (a
    hand-held probe) be rendered again and again over a background rendered once: paste
    the window's signal into the background's and read the sensor out. The window is
    traced with a margin of 12 px on each side (inside the image), so the optics' blur at
    its border sees real neighbours, then cropped.

    Parameters
    ----------
    sim_rig, which, objects, lighting, samples_per_side, refine_samples_per_side
        As :func:`render_view`.
    window : (int, int, int, int), optional
        ``(x0, y0, x1, y1)`` pixel bounds, end exclusive, clipped to the image; the whole
        image when None.
    backplate : SignalWindow, optional
        A full-image render of what lies behind ``objects`` (a room): a sample that hits
        none of ``objects`` sees the backplate's radiance and depth at its pixel instead
        of the lighting's background. The objects then need not include the room, whose
        shading is not repeated; what the objects would change in the room (shadows,
        reflected light) is left out.
    retrace : ndarray of shape (H, W), bool, optional
        With ``backplate``: only these pixels are traced; every other pixel keeps the
        backplate's radiance, depth and coverage (for pixels where the backplate's scene
        is what ``objects`` show: :func:`render_over_backplate`), and the optics blur
        them all together.

    Returns
    -------
    SignalWindow

    Raises
    ------
    ValueError
        When the window lies outside the image.
    """
    lighting = lighting or Lighting()
    scene, light = _prepare(sim_rig, objects, lighting)
    cam = camera_of(sim_rig, which)
    W, H = cam.camera.image_size
    if window is None:
        win, traced = (0, 0, W, H), None
    else:
        x0, y0, x1, y1 = (int(v) for v in window)
        win = (max(x0, 0), max(y0, 0), min(x1, W), min(y1, H))
        if win[2] <= win[0] or win[3] <= win[1]:
            raise ValueError(f"window {window} lies outside the {W}x{H} image")
        m = _WINDOW_BLUR_MARGIN_PX
        traced = (max(win[0] - m, 0), max(win[1] - m, 0), min(win[2] + m, W), min(win[3] + m, H))
    plate = None
    if backplate is not None:
        if backplate.window != (0, 0, W, H):
            raise ValueError(f"a backplate must cover the whole image, got {backplate.window}")
        plate = (backplate.radiance.ravel(), backplate.depth_mm.ravel())
    reuse = None
    if retrace is not None:
        if plate is None or np.shape(retrace) != (H, W):
            raise ValueError("retrace needs a backplate and one flag per pixel of the image")
        reuse = (np.asarray(retrace, bool).ravel(), backplate.coverage.ravel())
    signal, depth, coverage, radiance = _render_signal(
        cam,
        scene,
        lighting,
        light,
        samples_per_side,
        refine_samples_per_side,
        traced,
        plate,
        reuse,
    )
    if traced is not None:
        crop = np.s_[
            win[1] - traced[1] : win[3] - traced[1], win[0] - traced[0] : win[2] - traced[0]
        ]
        signal, depth, coverage, radiance = (a[crop] for a in (signal, depth, coverage, radiance))
    return SignalWindow(
        signal, depth.astype(np.float32), coverage.astype(np.float32), win, radiance
    )


def camera_of(sim_rig: SimRig, which: str) -> SimCamera:
    """The rig's ``"left"`` or ``"right"`` camera."""
    if which == "left":
        return sim_rig.left
    if which == "right":
        return sim_rig.right
    raise ValueError(f"camera must be 'left' or 'right', got {which!r}")


def render_view(
    sim_rig: SimRig,
    which: str,
    objects: Sequence[SceneObject],
    lighting: Lighting | None = None,
    *,
    seed: int,
    noise_scale: float = 1.0,
    samples_per_side: int = 2,
    refine_samples_per_side: int = 6,
) -> Render:
    """Render one camera's image of a scene.

    Parameters
    ----------
    sim_rig : SimRig
    which : str
        ``"left"`` or ``"right"``.
    objects : sequence of SceneObject
    lighting : Lighting, optional
        Default ``Lighting()``: room light only, projector off.
    seed : int
        Seeds the sensor noise (renders are otherwise deterministic).
    noise_scale : float
        Scales every noise source; 0 gives the noiseless (but quantised) image.
    samples_per_side : int
        Sub-pixel rays per pixel side (stratified, jittered); 2 gives 4 rays per pixel.
    refine_samples_per_side : int
        Pixels on edges (geometric: coverage, object or face changes; albedo changes of
        more than 0.5 % of the brightest albedo within the pixel or its 3x3
        neighbourhood; projected light whose second difference exceeds 2 % of its bright
        level) are integrated again with this many rays per side; values up to
        ``samples_per_side`` switch the refinement off.

    Returns
    -------
    Render
    """
    lighting = lighting or Lighting()
    scene, light = _prepare(sim_rig, objects, lighting)
    rng = np.random.default_rng(seed)
    return _render_camera(
        camera_of(sim_rig, which),
        scene,
        lighting,
        light,
        rng,
        noise_scale,
        samples_per_side,
        refine_samples_per_side,
    )


def render_stereo(
    sim_rig: SimRig,
    objects: Sequence[SceneObject],
    lighting: Lighting | None = None,
    *,
    seed: int,
    noise_scale: float = 1.0,
    samples_per_side: int = 2,
    refine_samples_per_side: int = 6,
) -> tuple[Render, Render]:
    """Render the left and right images of one synchronised capture.

    Parameters as :func:`render_view`; the two sensors get independent noise streams
    drawn from ``seed``.

    Returns
    -------
    (Render, Render)
        Left, right.
    """
    lighting = lighting or Lighting()
    scene, light = _prepare(sim_rig, objects, lighting)
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
    # the two cameras render in two threads (Embree and the large numpy operations release
    # the GIL); each has its own noise stream, so the result does not depend on the timing
    with ThreadPoolExecutor(max_workers=2) as pool:
        left, right = pool.map(
            lambda cam_rng: _render_camera(
                cam_rng[0],
                scene,
                lighting,
                light,
                cam_rng[1],
                noise_scale,
                samples_per_side,
                refine_samples_per_side,
            ),
            zip(sim_rig.cameras, rngs, strict=True),
        )
    return left, right


def visible_points(
    sim_rig: SimRig,
    which: str,
    objects: Sequence[SceneObject],
    p_world: np.ndarray,
    *,
    tol_mm: float = 0.01,
) -> np.ndarray:
    """Which points on the scene's surfaces a camera sees (inside the image, unoccluded).

    Parameters
    ----------
    sim_rig : SimRig
    which : str
        ``"left"`` or ``"right"``.
    objects : sequence of SceneObject
    p_world : ndarray of shape (N, 3), mm
        Points lying on the objects' surfaces (e.g. board corners).
    tol_mm : float
        A point counts as seen when the camera's ray first hits the scene within this
        distance of it.

    Returns
    -------
    ndarray of shape (N,), bool
    """
    cam = camera_of(sim_rig, which)
    p_world = np.asarray(p_world, dtype=np.float64).reshape(-1, 3)
    p_cam = cam.T_world_cam.inverse().apply(p_world)
    q = cam.camera.project(p_cam)
    w, h = cam.camera.image_size
    inside = np.all(np.isfinite(q), axis=1)
    inside &= (q[:, 0] >= -0.5) & (q[:, 0] <= w - 0.5) & (q[:, 1] >= -0.5) & (q[:, 1] <= h - 0.5)
    scene = cached_scene(objects, sim_rig.rig_centre_world)
    o_rel = cam.T_world_cam.t - scene.origin
    d = p_world - cam.T_world_cam.t
    _, t = scene.first_hit(o_rel, d)
    dist = np.linalg.norm(d, axis=1)
    return inside & (t >= 1.0 - tol_mm / dist)
