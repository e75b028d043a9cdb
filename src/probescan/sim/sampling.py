"""A camera pixel's sub-pixel samples: their positions (stratified, jittered), tracing and
shading them (motion blur: each sample at one instant of the exposure), and the tests that
pick the pixels integrated again with more samples (adaptive supersampling at edges).

For every camera pixel, ``samples_per_side**2`` stratified sub-pixel rays are unprojected
through the camera's own distortion model (so lens distortion is exact) and cast against the
scene (:mod:`probescan.sim.raycast`); each hit is shaded (:func:`~probescan.sim.shading.shade`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from probescan.sim.materials import Lighting
from probescan.sim.raycast import RayScene
from probescan.sim.rays import world_rays
from probescan.sim.rig import SimCamera
from probescan.sim.shading import ProjectedLight, shade

CHUNK_RAYS = 1 << 16
"""Rays traced and shaded per pass: a pass's temporaries (a few MB) stay in the core's
cache; a board view renders a quarter quicker than with 512 K rays a pass, and the
sub-pixel samples do not depend on it (drawn from one stream, pass after pass)."""
SAMPLER_SEED = 0x5EED
"""Seeds the sub-pixel sample positions (fixed, not drawn from the noise seed: a scene
renders to the same noise-free signal every time)."""
_REFINE_ALBEDO = 0.005
_REFINE_LIGHT_CURVATURE = 0.02
# Faces meeting at a crease of less than ~1e-3 rad (a finely tessellated smooth surface,
# such as a warped board) shade alike to < 0.1 %, below the albedo threshold: no edge.
_REFINE_CREASE = 1e-3


def passes(pixels: np.ndarray, samples_per_side: int) -> Iterator[np.ndarray]:
    """``pixels`` (P,) in the consecutive runs traced in one pass of :data:`CHUNK_RAYS`
    rays, ``samples_per_side**2`` per pixel."""
    chunk = max(1, CHUNK_RAYS // (samples_per_side * samples_per_side))
    for p0 in range(0, len(pixels), chunk):
        yield pixels[p0 : p0 + chunk]


def stratified(rng: np.random.Generator, n_pixels: int, n: int) -> np.ndarray:
    """Offsets (P, n*n, 2) in the pixel, one uniformly placed sample per 1/n x 1/n cell."""
    cells = (np.arange(n) + 0.5) / n - 0.5
    gx, gy = np.meshgrid(cells, cells)
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    return grid[None] + (rng.random((n_pixels, n * n, 2)) - 0.5) / n


def antithetic(rng: np.random.Generator, n_pixels: int, n: int) -> np.ndarray:
    """Offsets (P, n*n, 2): one jittered sample per 1/n x 1/n cell of the pixel, the
    jitter of each cell mirrored in the opposite cell, so that every pixel's samples
    have their centroid exactly at its centre.

    :func:`stratified` jitters every cell independently: each
    pixel's sample centroid then lies 0.072 / (n / 2) px RMS off its centre (per axis),
    which moves the phase every pixel sees by that much: 0.16 projector px RMS at
    binning 4. Mirrored jitter leaves a linear signal's box integral exact and turns
    the jitter's effect on a fringe into a change of amplitude, not of phase.
    """
    cells = (np.arange(n) + 0.5) / n - 0.5
    gx, gy = np.meshgrid(cells, cells)
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    half = (n * n) // 2
    jitter = np.zeros((n_pixels, n * n, 2))
    jitter[:, :half] = (rng.random((n_pixels, half, 2)) - 0.5) / n
    jitter[:, n * n - half :] = -jitter[:, half - 1 :: -1] if half else jitter[:, :0]
    return grid[None] + jitter


@dataclass
class Samples:
    """Per-sample results of :func:`trace_samples`, each of shape (P, S) (normal: (P, S, 3))."""

    radiance: np.ndarray
    hit: np.ndarray
    depth: np.ndarray
    albedo: np.ndarray
    irradiance: np.ndarray
    normal: np.ndarray
    obj: np.ndarray


def trace_samples(
    cam: SimCamera,
    scene: RayScene | Sequence[RayScene],
    lighting: Lighting,
    light: ProjectedLight | None,
    pixels: np.ndarray,
    offsets: np.ndarray,
    backplate: tuple[np.ndarray, np.ndarray] | None = None,
) -> Samples:
    """Trace and shade the samples ``offsets`` (P, S, 2) of ``pixels``.

    ``scene`` may be a sequence of K scenes, the same objects at K instants of the
    exposure: sample s of pixel p is traced in scene ``(s + p) mod K`` (motion blur).
    ``backplate`` (radiance, depth), each (H * W,), is what a sample that hits nothing
    sees at its pixel (default: the lighting's background, no depth)."""
    scenes = [scene] if isinstance(scene, RayScene) else list(scene)
    n_pix, n_s = offsets.shape[:2]
    d = world_rays(cam, pixels, offsets)
    valid = np.isfinite(d[:, 0])
    d[~valid] = (0.0, 0.0, 1.0)
    if backplate is None:
        rad = np.full(len(d), float(lighting.background))
        depth = np.full(len(d), np.nan)
    else:
        rad = np.repeat(backplate[0][pixels].astype(np.float64), n_s)
        depth = np.repeat(backplate[1][pixels].astype(np.float64), n_s)
    albedo = np.zeros(len(d))
    irradiance = np.zeros(len(d))
    normal = np.zeros((len(d), 3))
    obj = np.full(len(d), -1)
    hit = np.zeros(len(d), bool)
    if len(scenes) == 1:
        groups = [np.arange(len(d))]
    else:
        when = ((np.arange(n_s)[None, :] + pixels[:, None]) % len(scenes)).ravel()
        groups = [np.flatnonzero(when == k) for k in range(len(scenes))]
    for sc, rows in zip(scenes, groups, strict=True):
        o_rel = cam.T_world_cam.t - sc.origin
        dk = d[rows]
        tri, t = sc.first_hit(o_rel, dk)
        hit_k = (tri >= 0) & (t > 0) & valid[rows]
        idx = np.flatnonzero(hit_k)
        if len(idx):
            g = rows[idx]
            sh = shade(sc, tri[idx], o_rel + t[idx, None] * dk[idx], dk[idx], lighting, light)
            rad[g], irradiance[g] = sh.radiance()
            albedo[g], normal[g], obj[g] = sh.albedo, sh.normal, sh.obj
            # v has z = 1, so t is the camera-frame depth
            depth[g] = t[idx]
        hit[rows] = hit_k
    shape = (n_pix, n_s)
    return Samples(
        rad.reshape(shape),
        hit.reshape(shape),
        depth.reshape(shape),
        albedo.reshape(shape),
        irradiance.reshape(shape),
        normal.reshape(shape + (3,)),
        obj.reshape(shape),
    )


def needs_refinement(smp: Samples) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: whether its samples straddle a geometric edge (coverage, object or face
    orientation changes of more than a shallow crease), and the spread of their albedo."""
    geometric = np.any(smp.hit != smp.hit[:, :1], axis=1)
    geometric |= np.any(smp.obj != smp.obj[:, :1], axis=1)
    crease = np.abs(smp.normal - smp.normal[:, :1]).max(axis=2) > _REFINE_CREASE
    geometric |= np.any(crease, axis=1)
    return geometric, smp.albedo.max(axis=1) - smp.albedo.min(axis=1)


def refine_set(geometric, albedo_spread, albedo, light, h, w) -> np.ndarray:
    """Pixels to integrate again: geometric edges and their neighbours, albedo edges
    (within a pixel or across its 3x3 neighbourhood: a pixel whose few samples all missed
    an edge is caught there), and sharp changes of the light (second differences; a
    smooth fringe has little curvature and is integrated exactly enough by the first
    samples)."""
    kernel = np.ones((3, 3), np.uint8)
    geo = cv2.dilate(geometric.reshape(h, w).astype(np.uint8), kernel) > 0
    a = albedo.reshape(h, w).astype(np.float32)
    a_range = cv2.dilate(a, kernel) - cv2.erode(a, kernel)
    a_scale = max(float(a.max()), 1e-12)
    tex = (a_range > _REFINE_ALBEDO * a_scale) | (
        albedo_spread.reshape(h, w) > _REFINE_ALBEDO * a_scale
    )
    e = light.reshape(h, w).astype(np.float32)
    curv = np.maximum(
        np.abs(cv2.filter2D(e, -1, np.array([[1.0, -2.0, 1.0]], np.float32))),
        np.abs(cv2.filter2D(e, -1, np.array([[1.0], [-2.0], [1.0]], np.float32))),
    )
    e_scale = max(float(np.percentile(e, 99.5)), 1e-12)
    sharp = cv2.dilate((curv > _REFINE_LIGHT_CURVATURE * e_scale).astype(np.uint8), kernel) > 0
    return np.flatnonzero((geo | tex | sharp).ravel())
