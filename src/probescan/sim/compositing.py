"""Moving objects over a room rendered once: the pixels the objects change (where they are
seen, where they shadow the room from a point light) traced again with every object, the
optics blurring them with the rest, pasted into the room's signal."""

from __future__ import annotations

import threading
import weakref
from collections.abc import Sequence

import cv2
import numpy as np

from probescan.sim.arrays import apply_rigid
from probescan.sim.materials import Lighting, SceneObject
from probescan.sim.raycast import motion_scenes
from probescan.sim.rays import camera_ray_maps, world_centre_rays
from probescan.sim.render import SignalWindow, camera_of, render_signal
from probescan.sim.rig import SimCamera, SimRig


def _footprint_window(
    cam: SimCamera, objects: Sequence[SceneObject], pad_px: int
) -> tuple[int, int, int, int] | None:
    """Pixel bounds of the objects' vertices (every pose of their motion) seen by ``cam``,
    padded; None when they lie outside the image."""
    p_world = np.concatenate(
        [T.apply(o.mesh.vertices) for o in objects for T in (o.motion or (o.T_world_obj,))]
    )
    p_cam = cam.T_world_cam.inverse().apply(p_world)
    w, h = cam.camera.image_size
    front = p_cam[:, 2] > 1.0
    if not np.any(front):
        return None
    if not np.all(front):
        # something crosses the camera's plane: no bounds from a projection
        return (0, 0, w, h)
    q = cam.camera.project(p_cam)
    q = q[np.all(np.isfinite(q), axis=1)]
    if len(q) == 0:
        return None
    lo = np.floor(q.min(axis=0)) - pad_px
    hi = np.ceil(q.max(axis=0)) + pad_px + 1
    x0, y0 = int(max(lo[0], 0)), int(max(lo[1], 0))
    x1, y1 = int(min(hi[0], w)), int(min(hi[1], h))
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


_SHADOW_DILATE_PX = 3

_SHADOW_RAYS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_SHADOW_RAYS_LOCK = threading.Lock()


def _backplate_shadow_rays(
    cam: SimCamera, backplate: SignalWindow, light_world: np.ndarray, origin: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The shadow rays of :func:`_shadow_mask` from the backplate's surface points to one
    light: pixel indices (N,), origins and directions (N, 3) float32 relative to
    ``origin``. They depend on the backplate, the camera and the light alone, so they are
    made once and kept with the backplate (dropped with it) for every later frame."""
    key = (cam.T_world_cam.as_matrix().tobytes(), cam.camera.K.tobytes(),
           cam.camera.dist.tobytes(), np.asarray(light_world, np.float64).tobytes(),
           np.asarray(origin, np.float64).tobytes())  # fmt: skip
    with _SHADOW_RAYS_LOCK:
        kept = _SHADOW_RAYS.setdefault(backplate, {})
        if key in kept:
            return kept[key]
    centre, _, _ = camera_ray_maps(cam.camera)
    z = backplate.depth_mm.ravel().astype(np.float64)
    rows = np.flatnonzero(np.isfinite(z) & np.isfinite(centre[:, 0]))
    p_cam = np.stack([centre[rows, 0] * z[rows], centre[rows, 1] * z[rows], z[rows]], axis=1)
    p_rel = apply_rigid(cam.T_world_cam, p_cam) - origin
    rays = (
        rows,
        p_rel.astype(np.float32),
        (np.asarray(light_world, np.float64) - origin - p_rel).astype(np.float32),
    )
    for a in rays:
        a.setflags(write=False)
    with _SHADOW_RAYS_LOCK:
        kept[key] = rays
    return rays


def _shadow_mask(
    cam: SimCamera,
    objects: Sequence[SceneObject],
    backplate: SignalWindow,
    lights_world: Sequence[np.ndarray],
    origin: np.ndarray,
) -> np.ndarray | None:
    """The pixels, (H, W) bool, where ``objects`` shadow the backplate's surfaces from the point
    lights ``lights_world``: each pixel's surface point (its centre ray at the backplate's
    depth) is tested with a ray to each light against the objects alone (every pose of
    their motion), the shadowed pixels dilated by 3 px (a pixel whose mean depth misses a
    shadow its samples catch lies next to pixels that catch it); None when nothing is
    shadowed."""
    w, h = cam.camera.image_size
    mask = np.zeros(h * w, np.uint8)
    for light in lights_world:
        rows, o32, d32 = _backplate_shadow_rays(cam, backplate, light, origin)
        if len(rows) == 0:
            continue
        shadowed = np.zeros(len(rows), bool)
        for scene in motion_scenes(objects, origin):
            shadowed |= scene.blocked(o32, d32)
        mask[rows[shadowed]] = 1
    if not mask.any():
        return None
    return _dilate(mask.reshape(h, w), _SHADOW_DILATE_PX)


def _dilate(mask: np.ndarray, px: int) -> np.ndarray:
    k = 2 * px + 1
    return cv2.dilate(mask.astype(np.uint8), np.ones((k, k), np.uint8)) > 0


def _bounds(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


_COVER_DILATE_PX = 2


def _seen_mask(
    cam: SimCamera,
    objects: Sequence[SceneObject],
    window: tuple[int, int, int, int],
    origin: np.ndarray,
) -> np.ndarray:
    """Pixels of ``window`` whose centre ray hits ``objects`` (any pose of their
    motion), dilated by 2 px (a pixel's samples lie within 0.5 px of its centre, and
    its neighbours decide its refinement): (H, W) bool."""
    W, H = cam.camera.image_size
    x0, y0, x1, y1 = window
    pixels = (np.arange(y0, y1)[:, None] * W + np.arange(x0, x1)[None, :]).ravel()
    d = world_centre_rays(cam)[pixels]
    ok = np.isfinite(d[:, 0])
    d[~ok] = (0.0, 0.0, 1.0)
    hit = np.zeros(len(pixels), bool)
    for scene in motion_scenes(objects, origin):
        o = np.broadcast_to((cam.T_world_cam.t - scene.origin).astype(np.float32), d.shape)
        hit |= scene.blocked(o, d, t_max=np.inf) & ok
    mask = np.zeros(H * W, np.uint8)
    mask[pixels[hit]] = 1
    return _dilate(mask.reshape(H, W), _COVER_DILATE_PX)


def _box(window: tuple[int, int, int, int], H: int, W: int) -> np.ndarray:
    x0, y0, x1, y1 = window
    out = np.zeros((H, W), bool)
    out[y0:y1, x0:x1] = True
    return out


def _overlap(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def render_over_backplate(
    sim_rig: SimRig,
    which: str,
    moving: Sequence[SceneObject],
    static: Sequence[SceneObject],
    lighting: Lighting,
    backplate: SignalWindow,
    *,
    samples_per_side: int = 2,
    refine_samples_per_side: int = 6,
    pad_px: int = 8,
) -> tuple[SignalWindow, tuple[tuple[int, int, int, int], ...]]:
    """The full image's signal of ``static`` with ``moving`` added, re-rendering only the
    pixels that ``moving`` changes, over a render of ``static`` alone made once.

    Without interreflections, objects change a render of a scene in two places only:
    where they are seen (pixels whose centre ray hits them, dilated by 2 px) and where
    they shadow the rest from a point light (the room's lamps with ``shadows``, the
    projector's centre when a pattern is on and ``lighting.shadows``; found by a shadow
    ray from each backplate pixel's surface point, dilated by 3 px). Those pixels are
    traced again with every object, ``moving`` and ``static``, with the sampling and
    refinement of :func:`render_signal`; the other pixels keep the backplate's radiance
    and depth (the scene there is the same); the optics blur them together in the
    windows around the changed pixels (one when they overlap, else two; ``pad_px`` wider
    than the changed pixels), which are pasted into the backplate's signal. The result
    is the render of the whole scene, up to the sub-pixel sample positions (drawn again
    where traced) -- unlike the plain ``backplate`` argument of :func:`render_signal`,
    which leaves what the objects do to the room out.

    Parameters
    ----------
    sim_rig, which, lighting, samples_per_side, refine_samples_per_side
        As :func:`~probescan.sim.render.render_view`.
    moving : sequence of SceneObject
        What differs from the backplate's scene (a hand-held board, its hand).
    static : sequence of SceneObject
        The backplate's scene (the room), the same instances every call.
    backplate : SignalWindow
        :func:`render_signal` of ``static`` under ``lighting``, the whole image, with the
        same sampling.
    pad_px : int
        Margin of the blurred windows around the changed pixels.

    Returns
    -------
    (SignalWindow, tuple of (int, int, int, int))
        The whole image's signal (``window`` the whole image), and the windows rendered
        again.

    Raises
    ------
    ValueError
        When the backplate does not cover the whole image.
    """
    cam = camera_of(sim_rig, which)
    W, H = cam.camera.image_size
    if backplate.window != (0, 0, W, H):
        raise ValueError(f"a backplate must cover the whole image, got {backplate.window}")
    lights = [lamp.position_world for lamp in lighting.lamps if lamp.shadows]
    if lighting.pattern is not None and lighting.shadows:
        lights.append(sim_rig.projector.T_world_proj.t)
    origin = sim_rig.rig_centre_world
    changed = np.zeros((H, W), bool)
    footprint = _footprint_window(cam, moving, pad_px) if moving else None
    if footprint is not None:
        changed |= _seen_mask(cam, moving, footprint, origin)
    shadow = _shadow_mask(cam, moving, backplate, lights, origin) if moving else None
    if shadow is not None:
        changed |= shadow
    seen = None if footprint is None else changed & _box(footprint, H, W)
    windows: list[tuple[int, int, int, int]] = []
    for mask in (seen, shadow):
        win = None if mask is None else _bounds(mask)
        if win is None:
            continue
        # the optics spread the changed pixels' light over their neighbours
        win = (max(win[0] - pad_px, 0), max(win[1] - pad_px, 0), min(win[2] + pad_px, W),
               min(win[3] + pad_px, H))  # fmt: skip
        for w in [w for w in windows if _overlap(w, win)]:
            windows.remove(w)
            win = (min(w[0], win[0]), min(w[1], win[1]), max(w[2], win[2]), max(w[3], win[3]))
        windows.append(win)
    signal = backplate.signal_e.copy()
    depth = backplate.depth_mm.copy()
    coverage = backplate.coverage.copy()
    radiance = backplate.radiance.copy()
    objects = (*moving, *static)
    for win in windows:
        sig = render_signal(
            sim_rig,
            which,
            objects,
            lighting,
            window=win,
            samples_per_side=samples_per_side,
            refine_samples_per_side=refine_samples_per_side,
            backplate=backplate,
            retrace=changed,
        )
        x0, y0, x1, y1 = sig.window
        signal[y0:y1, x0:x1] = sig.signal_e
        depth[y0:y1, x0:x1] = sig.depth_mm
        coverage[y0:y1, x0:x1] = sig.coverage
        radiance[y0:y1, x0:x1] = sig.radiance
    return SignalWindow(signal, depth, coverage, (0, 0, W, H), radiance), tuple(windows)
