"""The projector's light: its pattern as linear light (gamma, contrast), DMD pixels as boxes
(upsampled x2), blurred by its lens at a stack of defocus levels spanning the scene's
depths, looked up at the points it lights."""

from __future__ import annotations

import numpy as np

from probescan.sim.arrays import apply_rigid, bilinear
from probescan.sim.optics import blur_levels, gaussian, interp_levels
from probescan.sim.raycast import RayScene
from probescan.sim.rig import SimProjector

PATTERN_UPSAMPLE = 2
"""DMD pixels are blurred as boxes of this many samples a side."""


class ProjectorField:
    """The projector's defocus levels over a scene and the DMD coordinates of points.

    Parameters
    ----------
    projector : SimProjector
    scene : RayScene
        The scene whose depth range (in the projector's frame) the levels span.
    """

    def __init__(self, projector: SimProjector, scene: RayScene):
        c = projector.config
        self.projector = projector
        self.pad = 8 * PATTERN_UPSAMPLE
        self.T_proj_world = projector.T_world_proj.inverse()
        z = self.T_proj_world.apply(scene.vertices + scene.origin)[:, 2]
        z = z[z > c.focal_mm * 1.5]
        zr = (z.min(), z.max()) if len(z) else (c.focus_distance_mm, c.focus_distance_mm)
        sig = self.sigma_dmd(np.array([*zr, c.focus_distance_mm]))
        lo = float(sig[2]) if zr[0] <= c.focus_distance_mm <= zr[1] else float(sig[:2].min())
        self.levels = blur_levels(lo, float(sig[:2].max()))

    def sigma_dmd(self, z_mm: np.ndarray) -> np.ndarray:
        """Blur sigma (DMD pixels) of the light reaching depths ``z_mm`` (projector frame)."""
        c = self.projector.config
        return np.hypot(c.blur_sigma_px, self.projector.coc_px(z_mm) / 4.0)

    def coords(self, p_world: np.ndarray):
        """Upsampled, padded DMD coordinates x, y (N,) of points ``p_world`` (N, 3) mm, the
        index of their defocus level below and the weight of the level above."""
        p = apply_rigid(self.T_proj_world, p_world)
        q = self.projector.camera.project(p)
        q = np.where((p[:, 2] > 0)[:, None], q, -1e6)
        u = PATTERN_UPSAMPLE
        x = q[:, 0] * u + (u - 1) / 2 + self.pad
        y = q[:, 1] * u + (u - 1) / 2 + self.pad
        i0, f = interp_levels(self.levels, self.sigma_dmd(np.maximum(p[:, 2], 1e-6)))
        return x, y, i0, f


class ProjectorLight(ProjectorField):
    """The projector showing one pattern.

    Parameters
    ----------
    projector : SimProjector
    pattern : ndarray of shape (h, w)
        uint8 (0..255) or float in [0, 1], at the projector's resolution.
    scene : RayScene

    Raises
    ------
    ValueError
        A pattern of another size than the projector's, or of another dtype.
    """

    def __init__(self, projector: SimProjector, pattern: np.ndarray, scene: RayScene):
        c = projector.config
        pat = np.asarray(pattern)
        if pat.shape != (c.height_px, c.width_px):
            raise ValueError(
                f"projector pattern is {pat.shape[1]}x{pat.shape[0]}, the projector is "
                f"{c.width_px}x{c.height_px}"
            )
        if pat.dtype == np.uint8:
            value = pat.astype(np.float64) / 255.0
        elif np.issubdtype(pat.dtype, np.floating):
            value = np.clip(pat.astype(np.float64), 0.0, 1.0)
        else:
            raise ValueError(f"projector pattern must be uint8 or float, got {pat.dtype}")
        super().__init__(projector, scene)
        black = 1.0 / c.contrast_ratio
        linear = black + (1.0 - black) * value**c.gamma
        u = PATTERN_UPSAMPLE
        up = np.pad(np.repeat(np.repeat(linear, u, axis=0), u, axis=1), self.pad)
        up = up.astype(np.float32)
        self.stack = [gaussian(up, s * u).astype(np.float64) for s in self.levels]

    def value(self, p_world: np.ndarray) -> np.ndarray:
        """Relative emitted intensity towards points ``p_world`` (N, 3) mm (pattern, gamma,
        blur): (N,), 0 outside the projector's field."""
        x, y, i0, f = self.coords(p_world)
        value = np.zeros(len(p_world))
        for k, img in enumerate(self.stack):
            wgt = np.where(i0 == k, 1 - f, 0.0) + np.where(i0 == k - 1, f, 0.0)
            m = wgt > 0
            if np.any(m):
                value[m] += wgt[m] * bilinear(img, x[m], y[m])
        return value

    def field(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple]:
        """For :func:`~probescan.sim.shading.shade`: the pattern's value at the points,
        (N,), both where the light reaches and as the scale of its irradiance; no extras."""
        value = self.value(p_world)
        return value, value, ()
