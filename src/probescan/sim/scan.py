"""Structured-light scans on the virtual rig: every frame of a pattern sequence, both cameras.

The renderer's projected light is linear in the pattern: a sub-pixel sample's radiance is
``albedo * (ambient + lamps) + gain * value``, where ``gain`` (albedo, incidence, fall-off, shadow,
specular lobe) depends on the geometry only and ``value`` is a look-up in the blurred
pattern. Every frame of our sequences varies along one projector axis (or not at all),
so the blurred pattern is a product of two 1-D profiles (Gaussian blur is separable) and
each camera pixel's box integral is a fixed linear map of the frame's 1-D profile. So
the rays, hits, shadow rays and projector look-ups are traced once per camera into a
sparse matrix; each frame then costs a sparse product, the camera blur and the sensor.

The shading is :func:`~probescan.sim.shading.shade`, as in
:func:`~probescan.sim.render.render_view`, with two choices of its own
(tested: given the same samples, each frame equals render_view's image wherever both refine
the same pixels, e.g. the whole white frame):

- sub-pixel jitter mirrored between opposite cells
  (:func:`~probescan.sim.sampling.antithetic`), so that each
  pixel's samples are centred on it and fringe phase is not shifted per pixel;
- the pixels that get ``refine_samples_per_side**2`` samples are chosen once for the
  scan: geometric and albedo edges and the sharp light of the white and black frames
  (projector and lamp shadows, the field's edges), not each frame's own light. Gray-stripe
  edges are therefore integrated with ``samples_per_side**2`` samples (the bit decision
  does not need more); phase frames are smooth and need no refinement.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
import scipy.sparse as sp

from probescan.sim.arrays import apply_rigid, rowdot
from probescan.sim.materials import Lighting, SceneObject
from probescan.sim.objects import SimObject
from probescan.sim.optics import blur_varying, defocus_sigma, gaussian
from probescan.sim.projection import PATTERN_UPSAMPLE, ProjectorField
from probescan.sim.raycast import RayScene
from probescan.sim.rays import camera_ray_maps, world_rays
from probescan.sim.rig import SimCamera, SimRig
from probescan.sim.sampling import (
    SAMPLER_SEED,
    Samples,
    antithetic,
    needs_refinement,
    passes,
    refine_set,
)
from probescan.sim.sensor import sensor_readout
from probescan.sim.shading import SHADOW_OFFSET_MM, shade
from probescan.structured_light.frames import GrayFrame, PhaseFrame
from probescan.structured_light.patterns import render_patterns
from probescan.structured_light.sequence import PatternSequence

SCAN_LIGHTING = Lighting(ambient=0.05)
"""A dimmed room: the projector's full white is 20 times the room light (a plate of
albedo 0.7 facing it at 700 mm gives 62 % of the full well in the white frame)."""

_MIXED_DEPTH_PIXELS = 10.0


@dataclass(frozen=True, eq=False)
class PixelTruth:
    """What each pixel of one camera really sees, from the ray through its centre.

    Attributes
    ----------
    p_world : ndarray (H, W, 3), float64, mm
        The surface point hit; NaN where the ray hits nothing.
    u_px, v_px : ndarray (H, W), float64, projector pixels
        Projector column and row of that point (pixel centres at integers, as decoding
        returns them); NaN where nothing is hit or the point is not lit: facing away
        from the projector, in its shadow or outside its image.
    lit : ndarray (H, W), bool
        Hit and lit (u, v finite).
    object_index : ndarray (H, W), int16
        Index of the scene object hit (in :attr:`ScanImages.object_names`), -1 for none.
    mixed : ndarray (H, W), bool
        The pixel or one of its 8 neighbours straddles an edge (in its first sub-pixel
        samples, or between the pixel centres' truths): scene and background, two
        objects, lit and shadowed, or a depth jump of more than 10 pixel footprints.
        Decoded values there may mix two surfaces.
    """

    p_world: np.ndarray
    u_px: np.ndarray
    v_px: np.ndarray
    lit: np.ndarray
    object_index: np.ndarray
    mixed: np.ndarray


@dataclass(frozen=True, eq=False)
class ScanImages:
    """One simulated capture of a whole pattern sequence.

    Attributes
    ----------
    left, right : list of ndarray (H, W), uint8 or uint16
        One camera image per frame of ``sequence``, in its order.
    sequence : PatternSequence
    truth_left, truth_right : PixelTruth
    object_names : tuple of str
        Names of the scene objects, indexed by ``PixelTruth.object_index``.
    """

    left: list[np.ndarray]
    right: list[np.ndarray]
    sequence: PatternSequence
    truth_left: PixelTruth
    truth_right: PixelTruth
    object_names: tuple[str, ...]


def render_scan(
    sim_rig: SimRig,
    objects: Sequence[SceneObject | SimObject],
    sequence: PatternSequence,
    *,
    seed: int,
    noise_scale: float = 1.0,
    lighting: Lighting = SCAN_LIGHTING,
    samples_per_side: int = 2,
    refine_samples_per_side: int = 6,
) -> ScanImages:
    """Render both cameras' images of every frame of a structured-light sequence.

    Parameters
    ----------
    sim_rig : SimRig
    objects : sequence of SceneObject or SimObject
        The scene (a SimObject stands for its ``scene_objects``).
    sequence : PatternSequence
        Its projector size must be the projector's; the projector shows
        ``render_patterns(sequence)`` (8 bit).
    seed : int
        Seeds the sensor noise; each camera and frame gets its own stream.
    noise_scale : float
        Scales every noise source (0: noiseless, still quantised).
    lighting : Lighting
        Room light and lamps, fall-off, shadows and background; its ``pattern`` must be
        None (the sequence sets the pattern). Default :data:`SCAN_LIGHTING`.
    samples_per_side, refine_samples_per_side : int
        As in :func:`~probescan.sim.render.render_view`; the refined pixels are chosen
        once for the scan (see the module's note).

    Returns
    -------
    ScanImages

    Raises
    ------
    ValueError
        The sequence's projector size differs from the rig's projector, or ``lighting``
        has a pattern.
    """
    size = (sim_rig.projector.config.width_px, sim_rig.projector.config.height_px)
    if tuple(sequence.projector_size) != size:
        raise ValueError(
            f"the sequence is for a {sequence.projector_size[0]}x{sequence.projector_size[1]} "
            f"projector, the rig's is {size[0]}x{size[1]}"
        )
    if lighting.pattern is not None:
        raise ValueError("lighting.pattern must be None: the sequence sets the patterns")
    patterns = render_patterns(sequence)
    directions = [
        f.direction if isinstance(f, GrayFrame | PhaseFrame) else "columns" for f in sequence.frames
    ]
    left, right, truth_left, truth_right, names = _render_frames(
        sim_rig, objects, patterns, directions, seed, noise_scale, lighting,
        samples_per_side, refine_samples_per_side,
    )  # fmt: skip
    return ScanImages(left, right, sequence, truth_left, truth_right, names)


def pattern_direction(image: np.ndarray) -> str | None:
    """``"columns"`` when a projector image (H, W) varies along its columns only (every
    row the same; also a uniform image), ``"rows"`` when along its rows only, else None."""
    image = np.asarray(image)
    if np.all(image == image[:1, :]):
        return "columns"
    if np.all(image == image[:, :1]):
        return "rows"
    return None


def render_pattern_images(
    sim_rig: SimRig,
    objects: Sequence[SceneObject | SimObject],
    patterns: Sequence[np.ndarray],
    *,
    seed: int,
    noise_scale: float = 1.0,
    lighting: Lighting = SCAN_LIGHTING,
    samples_per_side: int = 2,
    refine_samples_per_side: int = 6,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Both cameras' images of the scene under each of ``patterns``, as :func:`render_scan`
    renders a sequence's frames (the same images for the same patterns and seed).

    Parameters
    ----------
    patterns : sequence of ndarray (H, W), uint8
        Projector images at the projector's size, each varying along one axis only
        (:func:`pattern_direction`): every structured-light frame of
        :mod:`probescan.structured_light` does.

    Returns
    -------
    left, right : list of ndarray (H, W)
        One camera image per pattern, in order.

    Raises
    ------
    ValueError
        A pattern of another size than the projector's, or varying along both axes.
    """
    size = (sim_rig.projector.config.width_px, sim_rig.projector.config.height_px)
    directions = []
    for k, image in enumerate(patterns):
        image = np.asarray(image)
        if image.shape[:2] != (size[1], size[0]) or image.ndim != 2:
            raise ValueError(
                f"pattern {k} is {image.shape}, the projector shows {size[0]}x{size[1]} grey"
            )
        direction = pattern_direction(image)
        if direction is None:
            raise ValueError(f"pattern {k} varies along both axes: the virtual rig renders "
                             "patterns that vary along one")  # fmt: skip
        directions.append(direction)
    left, right, *_ = _render_frames(
        sim_rig, objects, patterns, directions, seed, noise_scale, lighting,
        samples_per_side, refine_samples_per_side,
    )  # fmt: skip
    return left, right


def _render_frames(
    sim_rig, objects, patterns, directions, seed, noise_scale, lighting, samples_per_side,
    refine_samples_per_side,
):  # fmt: skip
    """Both cameras' images of ``patterns`` (each varying along its direction), their pixel
    truths and the scene objects' names."""
    scene_objects = [
        s for o in objects for s in (o.scene_objects if isinstance(o, SimObject) else [o])
    ]
    scene = RayScene(scene_objects, sim_rig.rig_centre_world)
    light = _Light(sim_rig.projector, scene)
    frames = [light.frame(d, img) for d, img in zip(directions, patterns, strict=True)]
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
    # the two cameras in two threads (Embree, the sparse products and the large numpy
    # operations release the GIL); each has its own noise stream
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(
            pool.map(
                lambda cam_rng: _scan_camera(
                    cam_rng[0],
                    scene,
                    lighting,
                    light,
                    frames,
                    cam_rng[1],
                    noise_scale,
                    samples_per_side,
                    refine_samples_per_side,
                ),
                zip(sim_rig.cameras, rngs, strict=True),
            )
        )
    (left, truth_left), (right, truth_right) = results
    names = tuple(s.name for s in scene_objects)
    return left, right, truth_left, truth_right, names


# ----------------------------------------------------------------------------- light
class _Light(ProjectorField):
    """The projector as 1-D profiles: a frame's linear light is ``L(x) B(y)`` (or
    ``B(x) L(y)``), with ``B`` the projector field's box; both blurred at the defocus
    levels of :class:`~probescan.sim.projection.ProjectorField`."""

    def __init__(self, projector, scene: RayScene):
        super().__init__(projector, scene)
        c = projector.config
        self.box = {
            "columns": self._stack(np.ones(c.width_px)),
            "rows": self._stack(np.ones(c.height_px)),
        }

    def _stack(self, linear: np.ndarray) -> np.ndarray:
        """(levels, n) blurred, upsampled, zero-padded profile of linear light."""
        u = PATTERN_UPSAMPLE
        row = np.pad(np.repeat(linear, u), self.pad).astype(np.float32)[None, :]
        return np.stack([gaussian(row, s * u)[0].astype(np.float64) for s in self.levels])

    def frame(self, direction: str, image: np.ndarray) -> tuple[str, np.ndarray]:
        """The direction a frame varies along and its blurred profile stack, flattened."""
        c = self.projector.config
        profile = image[0, :] if direction == "columns" else image[:, 0]
        black = 1.0 / c.contrast_ratio
        linear = black + (1.0 - black) * (profile.astype(np.float64) / 255.0) ** c.gamma
        return direction, self._stack(linear).ravel().astype(np.float32)

    def taps(self, x, y, i0, f):
        """Per point and level slot (2): the level, its weight, and the linear
        interpolation taps (index, weight of the next) along x and along y."""
        last = len(self.levels) - 1
        level = np.stack([i0, np.minimum(i0 + 1, last)], axis=1)
        weight = np.stack([1.0 - f, f], axis=1)
        return (
            level,
            weight,
            _lerp_taps(x, self.box["columns"].shape[1]),
            _lerp_taps(y, self.box["rows"].shape[1]),
        )

    def white(self, level, weight, tx, ty) -> np.ndarray:
        """The white frame's value (the field box, blurred) at the points."""
        bx, by = self.box["columns"], self.box["rows"]
        return np.sum(weight * _lerp(bx, level, tx) * _lerp(by, level, ty), axis=1)

    def field(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple]:
        """For :func:`~probescan.sim.shading.shade`: the white frame's value where the light
        reaches, a unit scale (each frame's value multiplies the gain later), and the taps
        with the white value."""
        level, weight, (x0, fx), (y0, fy) = self.taps(*self.coords(p_world))
        white = self.white(level, weight, (x0, fx), (y0, fy))
        return white, np.ones(len(white)), (level, weight, x0, fx, y0, fy, white)


def _lerp_taps(x: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`probescan.sim.arrays.bilinear`'s clamped taps along one axis."""
    xc = np.clip(x, 0.0, n - 1.0)
    x0 = np.minimum(xc.astype(np.int64), n - 2)
    return x0, xc - x0


def _lerp(stack: np.ndarray, level: np.ndarray, taps) -> np.ndarray:
    x0, fx = taps
    a = stack[level, x0[:, None]]
    return a + fx[:, None] * (stack[level, x0[:, None] + 1] - a)


# ----------------------------------------------------------------------------- camera
@dataclass
class _Factors:
    """Per-sample results of :func:`_trace_factors`, arrays of shape (P, S)."""

    samples: Samples  # for the refinement tests (radiance unused)
    const: np.ndarray  # radiance that does not depend on the pattern
    gain: np.ndarray  # times the pattern's value, the projector's share
    lit: np.ndarray  # gain > 0
    taps: tuple | None  # light.taps of the lit samples
    lit_index: np.ndarray  # flat sample indices of the lit samples
    dark: np.ndarray  # irradiance in the black frame (samples.irradiance: the white frame)


def _trace_factors(cam, scene, lighting, light: _Light, pixels, offsets) -> _Factors:
    """Trace the samples ``offsets`` (P, S, 2) of ``pixels`` and shade them
    (:func:`~probescan.sim.shading.shade`) with the pattern's value left out."""
    n_pix, n_s = offsets.shape[:2]
    d = world_rays(cam, pixels, offsets)
    valid = np.isfinite(d[:, 0])
    d[~valid] = (0.0, 0.0, 1.0)
    o_rel = cam.T_world_cam.t - scene.origin
    tri, t = scene.first_hit(o_rel, d)
    hit = (tri >= 0) & (t > 0) & valid
    n_all = len(d)
    const = np.full(n_all, float(lighting.background))
    gain = np.zeros(n_all)
    albedo_all = np.zeros(n_all)
    irradiance = np.zeros(n_all)
    dark = np.zeros(n_all)
    normal_all = np.zeros((n_all, 3))
    obj_all = np.full(n_all, -1)
    idx = np.flatnonzero(hit)
    taps, lit_index = None, np.zeros(0, np.int64)
    if len(idx):
        sh = shade(scene, tri[idx], o_rel + t[idx, None] * d[idx], d[idx], lighting, light)
        const[idx] = sh.albedo * sh.room + sh.room_specular
        lit, e0, cos_i = sh.lit, sh.projector, sh.cos_i
        level, weight, x0, fx, y0, fy, white = sh.field
        g = sh.albedo[lit] * e0 * cos_i + sh.projector_specular
        irr = sh.room.copy()
        dark[idx] = irr
        dark[idx[lit]] += e0 * white * cos_i / light.projector.config.contrast_ratio
        irr[lit] += e0 * white * cos_i
        lit_index = idx[lit]
        gain[lit_index] = g
        taps = (level, weight, (x0, fx), (y0, fy))
        albedo_all[idx], irradiance[idx], normal_all[idx] = sh.albedo, irr, sh.normal
        obj_all[idx] = sh.obj
    depth = np.where(hit, t, np.nan)
    shape = (n_pix, n_s)
    samples = Samples(
        None,
        hit.reshape(shape),
        depth.reshape(shape),
        albedo_all.reshape(shape),
        irradiance.reshape(shape),
        normal_all.reshape(shape + (3,)),
        obj_all.reshape(shape),
    )
    return _Factors(
        samples,
        const.reshape(shape),
        gain.reshape(shape),
        (gain > 0).reshape(shape),
        taps,
        lit_index,
        dark.reshape(shape),
    )


def _matrices(fac: _Factors, rows_of_pixel: np.ndarray, light: _Light, directions, n_rows):
    """Each direction's sparse map (n_rows, levels * n) from a frame's flattened profile
    stack to the pixels' mean projected radiance (the S samples' mean)."""
    out = {}
    n_s = fac.gain.shape[1]
    if fac.taps is None or len(fac.lit_index) == 0:
        return {d: sp.csr_matrix((n_rows, light.box[d].size), dtype=np.float32) for d in directions}
    level, weight, tx, ty = fac.taps
    g = fac.gain.ravel()[fac.lit_index] / n_s
    row = rows_of_pixel[fac.lit_index // n_s]
    for direction in directions:
        along, across = (tx, ty) if direction == "columns" else (ty, tx)
        other = "rows" if direction == "columns" else "columns"
        width = light.box[direction].shape[1]
        c = g[:, None] * weight * _lerp(light.box[other], level, across)  # (N, 2)
        x0, fx = along
        base = level * width + x0[:, None]
        vals = np.concatenate([(c * (1 - fx[:, None])).ravel(), (c * fx[:, None]).ravel()])
        cols = np.concatenate([base.ravel(), (base + 1).ravel()])
        rows = np.tile(np.repeat(row, 2), 2)
        out[direction] = sp.csr_matrix(
            (vals.astype(np.float32), (rows, cols)), shape=(n_rows, light.box[direction].size)
        )
    return out


def _scan_camera(
    cam: SimCamera,
    scene: RayScene,
    lighting: Lighting,
    light: _Light,
    frames: list[tuple[str, np.ndarray]],
    rng: np.random.Generator,
    noise_scale: float,
    n: int,
    n_refine: int,
) -> tuple[list[np.ndarray], PixelTruth]:
    w, h = cam.camera.image_size
    n_pix = w * h
    directions = sorted({d for d, _ in frames})
    const = np.empty(n_pix)
    depth = np.full(n_pix, np.nan)
    albedo = np.empty(n_pix)
    irradiance = np.empty(n_pix)
    dark = np.empty(n_pix)
    geometric = np.empty(n_pix, bool)
    albedo_spread = np.empty(n_pix)
    mixed = np.empty(n_pix, bool)
    f_px = cam.camera.K[0, 0]
    # fixed sub-pixel samples, drawn chunk by chunk as render_view does
    sampler = np.random.default_rng(SAMPLER_SEED)

    def store(pixels, fac: _Factors):
        smp = fac.samples
        const[pixels] = fac.const.mean(axis=1)
        cnt = smp.hit.sum(axis=1)
        with np.errstate(invalid="ignore"):
            depth[pixels] = np.where(
                cnt > 0, np.nansum(smp.depth, axis=1) / np.maximum(cnt, 1), np.nan
            )

    parts = {d: [] for d in directions}
    for pixels in passes(np.arange(n_pix), n):
        fac = _trace_factors(
            cam, scene, lighting, light, pixels, antithetic(sampler, len(pixels), n)
        )
        store(pixels, fac)
        smp = fac.samples
        albedo[pixels] = smp.albedo.mean(axis=1)
        irradiance[pixels] = smp.irradiance.mean(axis=1)
        dark[pixels] = fac.dark.mean(axis=1)
        geometric[pixels], albedo_spread[pixels] = needs_refinement(smp)
        mixed[pixels] = _mixed(fac, f_px)
        local = np.arange(len(pixels))
        for d, m in _matrices(fac, local, light, directions, len(pixels)).items():
            parts[d].append(m)
    A = {d: sp.vstack(parts[d], format="csr") for d in directions}
    if n_refine > n:
        # sharp light in the white frame (projector shadows, the field's edges) or in the
        # black one (lamp shadows, which the projector's white would drown)
        todo = np.union1d(
            refine_set(geometric, albedo_spread, albedo, irradiance, h, w),
            refine_set(geometric, albedo_spread, albedo, dark, h, w),
        )
        keep = np.ones(n_pix, bool)
        keep[todo] = False
        for d in directions:  # drop the first samples' share of the refined pixels
            A[d] = sp.diags(keep.astype(np.float32)) @ A[d]
        for pixels in passes(todo, n_refine):
            offsets = antithetic(sampler, len(pixels), n_refine)
            fac = _trace_factors(cam, scene, lighting, light, pixels, offsets)
            store(pixels, fac)
            for d, m in _matrices(fac, pixels, light, directions, n_pix).items():
                A[d] = A[d] + m
    truth = _pixel_truth(cam, scene, light, lighting, mixed.reshape(h, w))
    sigma = defocus_sigma(cam, depth.reshape(h, w))
    sensor = cam.config.sensor
    gain = np.full((h, w), sensor.exposure_e)
    if sensor.vignetting:
        gain = gain * camera_ray_maps(cam.camera)[2]
    const32 = const.astype(np.float32)
    images = []
    for direction, stack in frames:
        radiance = (const32 + A[direction] @ stack).reshape(h, w)
        signal = blur_varying(radiance, sigma).astype(np.float64) * gain
        images.append(sensor_readout(sensor, signal, rng=rng, noise_scale=noise_scale))
    return images, truth


def _mixed(fac: _Factors, f_px: float) -> np.ndarray:
    smp = fac.samples
    m = np.any(smp.hit != smp.hit[:, :1], axis=1)
    m |= np.any(smp.obj != smp.obj[:, :1], axis=1)
    m |= np.any(fac.lit != fac.lit[:, :1], axis=1)
    hit_depth = np.where(smp.hit, smp.depth, 0.0)
    spread = np.where(smp.hit, smp.depth, -np.inf).max(axis=1) - np.where(
        smp.hit, smp.depth, np.inf
    ).min(axis=1)
    mean = hit_depth.sum(axis=1) / np.maximum(smp.hit.sum(axis=1), 1)
    m |= spread > _MIXED_DEPTH_PIXELS * mean / f_px
    return m


def _pixel_truth(cam, scene, light: _Light, lighting, mixed) -> PixelTruth:
    w, h = cam.camera.image_size
    n_pix = w * h
    p_world = np.full((n_pix, 3), np.nan)
    uv = np.full((n_pix, 2), np.nan)
    obj = np.full(n_pix, -1, np.int16)
    pc = light.projector.config
    o_rel = cam.T_world_cam.t - scene.origin
    for pixels in passes(np.arange(n_pix), 1):
        d = world_rays(cam, pixels, np.zeros((len(pixels), 1, 2)))
        valid = np.isfinite(d[:, 0])
        d[~valid] = (0.0, 0.0, 1.0)
        tri, t = scene.first_hit(o_rel, d)
        hit = np.flatnonzero((tri >= 0) & (t > 0) & valid)
        p_rel = o_rel + t[hit, None] * d[hit]
        p_world[pixels[hit]] = p_rel + scene.origin
        obj[pixels[hit]] = scene.object_of(tri[hit])
        n = scene.normals[tri[hit]]
        n[rowdot(n, d[hit]) > 0] *= -1.0
        to_proj = light.projector.T_world_proj.t - scene.origin - p_rel
        p_proj = apply_rigid(light.T_proj_world, p_rel + scene.origin)
        q = light.projector.camera.project(p_proj)
        ok = (rowdot(n, to_proj) > 0) & (p_proj[:, 2] > 0)
        ok &= (q[:, 0] >= -0.5) & (q[:, 0] < pc.width_px - 0.5)
        ok &= (q[:, 1] >= -0.5) & (q[:, 1] < pc.height_px - 0.5)
        if lighting.shadows and np.any(ok):
            sel = np.flatnonzero(ok)
            o = p_rel[sel] + SHADOW_OFFSET_MM * n[sel]
            _, t_block = scene.first_hit(o, to_proj[sel])
            ok[sel[t_block < 1.0 - 1e-9]] = False
        uv[pixels[hit[ok]]] = q[ok]
    lit = np.isfinite(uv[:, 0]).reshape(h, w)
    # edges where the pixel centres' truth changes between neighbours (the first
    # samples may all miss an edge that passes between them and the centre)
    kernel = np.ones((3, 3), np.uint8)
    label = ((obj.reshape(h, w).astype(np.int32) + 1) * 2 + lit).astype(np.float32)
    edge = cv2.dilate(label, kernel) != cv2.erode(label, kernel)
    z = cam.T_world_cam.inverse().apply(p_world)[:, 2].reshape(h, w)
    z = np.nan_to_num(z, nan=0.0).astype(np.float32)
    edge |= (
        cv2.dilate(z, kernel) - cv2.erode(z, kernel) > _MIXED_DEPTH_PIXELS * z / cam.camera.K[0, 0]
    )
    mixed = (cv2.dilate(mixed.astype(np.uint8), kernel) > 0) | edge
    return PixelTruth(
        p_world.reshape(h, w, 3),
        uv[:, 0].reshape(h, w),
        uv[:, 1].reshape(h, w),
        lit,
        obj.reshape(h, w),
        mixed,
    )
