"""Image formation of the virtual rig by ray casting real geometry.

For every camera pixel, ``samples_per_side**2`` stratified sub-pixel rays are unprojected
through the camera's own distortion model (so lens distortion is exact) and cast against
the scene's triangle meshes with Embree (embreex, the engine behind trimesh's ray module).
Each hit is re-intersected with its triangle's plane in float64, so texture look-ups
happen at exact sub-pixel hit points. Shading: albedo (constant, an analytic function of
the hit point in the object's frame, or a UV texture), Lambertian reflection of ambient
light and of the projector (pattern through its gamma, DMD pixels blurred by the lens and
its defocus, shadowing by a ray to the projector centre, optional inverse-square
fall-off), an optional Blinn-Phong specular lobe. Then the camera: the pixel's box
integral (the mean of its sub-pixel samples), diffraction + aberration PSF and thin-lens
defocus from each pixel's depth, cos^4 vignetting, Poisson-Gaussian sensor noise, full
well, black level, gain and quantisation.

Radiometry is relative: irradiance is in the unit of :attr:`Lighting.ambient` (1 = room
light of the default exposure) and :attr:`SensorConfig.exposure_e` turns the radiance of
an albedo-1 Lambertian surface under unit irradiance into electrons.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import weakref
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from probescan.geometry.transform import RigidTransform
from probescan.sim.rays import camera_ray_maps, world_centre_rays, world_rays
from probescan.sim.rig import SimCamera, SimProjector, SimRig
from probescan.sim.sensor import sensor_readout

# Rays traced and shaded per pass: a pass's temporaries (a few MB) stay in the core's
# cache; a board view renders a quarter quicker than with 512 K rays a pass, and the
# sub-pixel samples do not depend on it (drawn from one stream, pass after pass).
_CHUNK_RAYS = 1 << 16
_SHADOW_OFFSET_MM = 0.01
_BLUR_LEVEL_STEP_PX = 0.2
_BLUR_MAX_LEVELS = 10
_PATTERN_UPSAMPLE = 2
_SAMPLER_SEED = 0x5EED
_REFINE_ALBEDO = 0.005
_REFINE_LIGHT_CURVATURE = 0.02
# Faces meeting at a crease of less than ~1e-3 rad (a finely tessellated smooth surface,
# such as a warped board) shade alike to < 0.1 %, below the albedo threshold: no edge.
_REFINE_CREASE = 1e-3

AlbedoFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``albedo(p_obj (N, 3) mm, n_obj (N, 3)) -> (N,)`` in [0, 1], evaluated at hit points."""


@dataclass(frozen=True, eq=False)
class Material:
    """How a surface reflects light.

    Parameters
    ----------
    albedo : float
        Diffuse reflectance in [0, 1], used where neither ``albedo_fn`` nor ``texture``
        is given.
    albedo_fn : AlbedoFunction, optional
        Analytic albedo of the hit point in the object's frame, with the object-frame
        normal of the face hit (e.g. a chessboard printed on one face only).
    texture : ndarray of shape (H, W), float, optional
        Albedo image, looked up by bilinear interpolation at the hit's UV.
    uv : ndarray of shape (V, 2), optional
        Texture coordinates per mesh vertex (u right, v up, in [0, 1]: OBJ's convention);
        required with ``texture``.
    specular : float
        Weight of the Blinn-Phong lobe (of the projector's light, and of lamps with
        ``specular`` set).
    shininess : float
        Blinn-Phong exponent.
    refine_edges : bool
        Pixels on this surface's edges get the adaptive supersampling; False for surfaces
        whose edges need no accuracy (a hand, a sleeve), to save their refinement: a pixel
        is refined only when one of its first samples hits a surface with
        ``refine_edges`` (or none hits anything).
    """

    albedo: float = 0.8
    albedo_fn: AlbedoFunction | None = None
    texture: np.ndarray | None = None
    uv: np.ndarray | None = None
    specular: float = 0.0
    shininess: float = 50.0
    refine_edges: bool = True

    def __post_init__(self) -> None:
        if (self.texture is None) != (self.uv is None):
            raise ValueError("a texture needs uv coordinates and uv needs a texture")
        if self.texture is not None:
            tex = np.asarray(self.texture, dtype=np.float32)
            if tex.ndim != 2:
                raise ValueError(f"texture must be a 2-D albedo image, got shape {tex.shape}")
            object.__setattr__(self, "texture", tex)
            object.__setattr__(self, "uv", np.asarray(self.uv, dtype=np.float64))


@dataclass(frozen=True, eq=False)
class SceneObject:
    """A rigid mesh placed in the world.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Geometry in the object's own frame, mm; face normals point out of the object.
    T_world_obj : RigidTransform
        Pose, ``dst="world"``.
    material : Material
    name : str
    motion : tuple of RigidTransform
        Poses over the exposure (motion blur), ``dst="world"``; empty for an object at
        rest. The renderer spreads each pixel's sub-pixel samples over them (sample s of
        pixel p sees time ``(s + p) mod K``), so a moving object is blurred at no extra
        cost; every moving object of a scene has the same number K of poses.
        ``T_world_obj`` stays the pose of the ground truth (e.g. mid-exposure).
    """

    mesh: trimesh.Trimesh
    T_world_obj: RigidTransform
    material: Material = Material()
    name: str = ""
    motion: tuple[RigidTransform, ...] = ()

    def __post_init__(self) -> None:
        if self.T_world_obj.dst != "world":
            raise ValueError(f"object pose must map into 'world', got {self.T_world_obj.name}")
        if any(T.dst != "world" for T in self.motion):
            raise ValueError(f"object {self.name!r}: motion poses must map into 'world'")
        object.__setattr__(self, "motion", tuple(self.motion))
        if len(self.mesh.faces) == 0:
            raise ValueError(f"object {self.name!r} has an empty mesh")
        if self.material.uv is not None and len(self.material.uv) != len(self.mesh.vertices):
            raise ValueError(
                f"object {self.name!r}: uv has {len(self.material.uv)} rows, "
                f"mesh has {len(self.mesh.vertices)} vertices"
            )


@dataclass(frozen=True, eq=False)
class Lamp:
    """A room lamp: a point source with a beam, lighting surfaces by Lambert's law.

    The irradiance on a surface point at distance d from the lamp, at angle alpha off the
    beam axis, whose normal makes the angle i with the direction to the lamp, is
    ``irradiance * (aim_distance / d)^2 * cos(alpha)^beam_exponent * cos(i)`` (zero
    behind the lamp and on faces turned away), so the light falls off across a scene as it
    does under a real lamp.

    Parameters
    ----------
    position_world : ndarray of shape (3,), mm
        The lamp's centre.
    aim_world : ndarray of shape (3,), mm
        The point the beam axis passes through.
    irradiance : float
        Irradiance on a surface facing the lamp at ``aim_world``, in the scene's unit
        (:attr:`Lighting.ambient` = 1 is room light).
    beam_exponent : float
        Intensity falls as cos(alpha)^m off the axis: 0 is a bare bulb, 1 a diffusing
        panel (Lambertian emitter), larger values a spot.
    shadows : bool
        Test each lit point with a ray to the lamp (objects cast shadows).
    specular : bool
        The lamp also lights the Blinn-Phong lobe of glossy materials (a highlight of
        ``material.specular * E * cos(n, h)^shininess``, E the lamp's irradiance at the
        point, shadowed as its diffuse light): the spot a lamp makes on a laminated print.
        Off by default, so only the projector makes highlights.
    """

    position_world: np.ndarray
    aim_world: np.ndarray
    irradiance: float = 1.0
    beam_exponent: float = 1.0
    shadows: bool = True
    specular: bool = False

    def __post_init__(self) -> None:
        p = np.asarray(self.position_world, dtype=np.float64).reshape(3)
        a = np.asarray(self.aim_world, dtype=np.float64).reshape(3)
        if not np.linalg.norm(a - p) > 0:
            raise ValueError("a lamp must be aimed at a point other than its own position")
        if self.irradiance < 0 or self.beam_exponent < 0:
            raise ValueError(f"lamp irradiance and beam exponent must be >= 0: {self}")
        object.__setattr__(self, "position_world", p)
        object.__setattr__(self, "aim_world", a)

    def irradiance_at(self, p_world: np.ndarray, n_world: np.ndarray) -> np.ndarray:
        """Unshadowed irradiance of surface points.

        Parameters
        ----------
        p_world : ndarray of shape (N, 3), mm
        n_world : ndarray of shape (N, 3)
            Unit normals on the side the surface is seen from.

        Returns
        -------
        ndarray of shape (N,)
        """
        p_world = np.asarray(p_world, dtype=np.float64).reshape(-1, 3)
        n_world = np.asarray(n_world, dtype=np.float64).reshape(-1, 3)
        to_lamp = self.position_world - p_world
        d2 = _rowdot(to_lamp, to_lamp)
        inv_d = 1.0 / np.sqrt(d2)
        axis = self.aim_world - self.position_world
        d0 = np.sqrt(axis @ axis)
        # cos(i) / d^2 = (n . l) / d^3 and cos(alpha) = -(l . axis) / (d d0), l = to_lamp
        e = _rowdot(n_world, to_lamp)
        np.maximum(e, 0.0, out=e)
        e *= inv_d / d2
        if self.beam_exponent > 0:
            a = axis / d0
            cos_a = to_lamp[:, 0] * a[0] + to_lamp[:, 1] * a[1] + to_lamp[:, 2] * a[2]
            cos_a *= -inv_d
            np.maximum(cos_a, 0.0, out=cos_a)
            e *= cos_a if self.beam_exponent == 1 else cos_a**self.beam_exponent
        return (self.irradiance * d0 * d0) * e


@dataclass(frozen=True, eq=False)
class Lighting:
    """The light in the scene.

    Parameters
    ----------
    ambient : float
        Uniform diffuse irradiance (room light), the scene's irradiance unit.
    pattern : ndarray of shape (h, w), optional
        Image shown by the projector at its native resolution: uint8 (0..255) or float in
        [0, 1]; None switches the projector off.
    falloff : bool
        Projector irradiance falls as 1/distance^2 (1 at its focus distance).
    shadows : bool
        Test each lit point with a ray to the projector centre.
    background : float
        Radiance seen by rays that hit nothing.
    lamps : tuple of Lamp
        Point lamps added to the ambient light (their light falls off across the scene).
    """

    ambient: float = 1.0
    pattern: np.ndarray | None = None
    falloff: bool = True
    shadows: bool = True
    background: float = 0.02
    lamps: tuple[Lamp, ...] = ()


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


def _stratified(rng: np.random.Generator, n_pixels: int, n: int) -> np.ndarray:
    """Offsets (P, n*n, 2) in the pixel, one uniformly placed sample per 1/n x 1/n cell."""
    cells = (np.arange(n) + 0.5) / n - 0.5
    gx, gy = np.meshgrid(cells, cells)
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    return grid[None] + (rng.random((n_pixels, n * n, 2)) - 0.5) / n


# ---------------------------------------------------------------------------- scene
class _Scene:
    """All objects in one Embree scene, in coordinates shifted to ``origin_world``
    (float32 keeps ~1e-4 mm there; hits are re-solved in float64 anyway)."""

    def __init__(self, objects: Sequence[SceneObject], origin_world: np.ndarray):
        if not objects:
            raise ValueError("the scene has no objects")
        self.objects = list(objects)
        self.origin = np.asarray(origin_world, dtype=np.float64)
        verts, faces, offsets = [], [], [0]
        n_vert = 0
        for obj in self.objects:
            verts.append(obj.T_world_obj.apply(obj.mesh.vertices) - self.origin)
            faces.append(np.asarray(obj.mesh.faces, dtype=np.int64) + n_vert)
            n_vert += len(obj.mesh.vertices)
            offsets.append(offsets[-1] + len(obj.mesh.faces))
        self.vertices = np.concatenate(verts)
        self.faces = np.concatenate(faces)
        self.face_offsets = np.array(offsets)
        tri = self.vertices[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self.normals = n / np.linalg.norm(n, axis=1, keepdims=True)
        self.plane_offset = np.einsum("ij,ij->i", self.normals, tri[:, 0])
        self.embree = rtcore_scene.EmbreeScene()
        TriangleMesh(
            scene=self.embree,
            vertices=self.vertices.astype(np.float32),
            indices=self.faces.astype(np.int32),
        )

    def first_hit(self, o_rel: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Triangle index (-1: none) and exact ray parameter t (inf: none) of each ray.

        ``o_rel`` (N, 3) or (3,) origins relative to ``self.origin``, ``d`` (N, 3)
        directions (any length: the hit is ``o + t d``).
        """
        o_rel = np.asarray(o_rel, dtype=np.float64)
        shared = o_rel.ndim == 1
        o32 = np.broadcast_to(o_rel.astype(np.float32), d.shape)
        tri = self.embree.run(np.ascontiguousarray(o32), d.astype(np.float32)).astype(np.int64)
        t = np.full(len(d), np.inf)
        hit = np.flatnonzero(tri >= 0)
        th = tri[hit]
        n = self.normals[th]
        dh = d[hit]
        den = n[:, 0] * dh[:, 0] + n[:, 1] * dh[:, 1] + n[:, 2] * dh[:, 2]
        if shared:
            num = self.plane_offset[th] - (
                n[:, 0] * o_rel[0] + n[:, 1] * o_rel[1] + n[:, 2] * o_rel[2]
            )
        else:
            oh = o_rel[hit]
            num = self.plane_offset[th] - (
                n[:, 0] * oh[:, 0] + n[:, 1] * oh[:, 1] + n[:, 2] * oh[:, 2]
            )
        ok = np.abs(den) > 1e-12
        t[hit[ok]] = num[ok] / den[ok]
        tri[hit[~ok]] = -1
        return tri, t

    def blocked(self, o_rel: np.ndarray, d: np.ndarray, t_max: float = 1.0 - 1e-6) -> np.ndarray:
        """Whether anything lies on each segment ``o + t d``, 0 < t < ``t_max`` (shadow
        rays: Embree's any-hit query, which stops at the first blocker found; ``t_max``
        infinite: whether the ray hits anything at all)."""
        o32 = np.ascontiguousarray(o_rel, dtype=np.float32)
        d32 = np.ascontiguousarray(d, dtype=np.float32)
        tfar = np.full(len(d), t_max, dtype=np.float32)
        return self.embree.run(o32, d32, dists=tfar, query="OCCLUDED") >= 0

    def object_of(self, tri: np.ndarray) -> np.ndarray:
        return np.searchsorted(self.face_offsets, tri, side="right") - 1


# -------------------------------------------------------------------------- shading
def _affine(R: np.ndarray, t: np.ndarray | None, p: np.ndarray) -> np.ndarray:
    """``p @ R.T + t`` for large (N, 3) arrays, by columns: faster than matmul with a
    transposed 3x3 and free of BLAS threads (which stall when cores are shared)."""
    out = np.empty_like(p, dtype=np.float64)
    for i in range(3):
        out[:, i] = p[:, 0] * R[i, 0] + p[:, 1] * R[i, 1] + p[:, 2] * R[i, 2]
        if t is not None:
            out[:, i] += t[i]
    return out


def _apply(T: RigidTransform, p: np.ndarray) -> np.ndarray:
    return _affine(T.R, T.t, p)


def _rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear look-up of ``img`` at pixel coordinates (x, y), pixel centres at integers.

    Coordinates are clamped to the image, so a look-up far outside returns the border
    pixels' value (callers pad with zeros where outside must be dark).
    """
    h, w = img.shape
    xc = np.clip(x, 0.0, w - 1.0)
    yc = np.clip(y, 0.0, h - 1.0)
    x0 = np.minimum(xc.astype(np.int64), w - 2)
    y0 = np.minimum(yc.astype(np.int64), h - 2)
    fx = xc - x0
    fy = yc - y0
    flat = img.ravel()
    i = y0 * w + x0
    top = flat[i] + fx * (flat[i + 1] - flat[i])
    bottom = flat[i + w] + fx * (flat[i + w + 1] - flat[i + w])
    return top + fy * (bottom - top)


def _gaussian(img: np.ndarray, sigma: float) -> np.ndarray:
    if sigma < 1e-3:
        return img
    return cv2.GaussianBlur(
        img, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REPLICATE
    )


def _blur_levels(sigma_min: float, sigma_max: float) -> np.ndarray:
    n = int(
        np.clip(np.ceil((sigma_max - sigma_min) / _BLUR_LEVEL_STEP_PX) + 1, 1, _BLUR_MAX_LEVELS)
    )
    return np.linspace(sigma_min, sigma_max, n) if n > 1 else np.array([sigma_min])


def _interp_levels(levels: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the level below ``sigma`` and the weight of the level above it."""
    if len(levels) == 1:
        return np.zeros(sigma.shape, np.int64), np.zeros(sigma.shape)
    pos = np.clip((sigma - levels[0]) / (levels[1] - levels[0]), 0, len(levels) - 1)
    i0 = np.minimum(np.floor(pos).astype(np.int64), len(levels) - 2)
    return i0, pos - i0


def _blur_varying(img: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Gaussian blur whose sigma varies per output pixel, by blending a stack of blurs."""
    levels = _blur_levels(float(sigma.min()), float(sigma.max()))
    stack = [_gaussian(img, s) for s in levels]
    if len(stack) == 1:
        return stack[0]
    i0, f = _interp_levels(levels, sigma)
    out = np.zeros_like(img)
    for k in range(len(levels) - 1):
        m = i0 == k
        out[m] = (1 - f[m]) * stack[k][m] + f[m] * stack[k + 1][m]
    return out


class _ProjectorLight:
    """The projector's pattern as linear light, DMD pixels as boxes (upsampled x2),
    blurred by its lens at a stack of defocus levels spanning the scene's depths."""

    def __init__(self, projector: SimProjector, pattern: np.ndarray, scene: _Scene):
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
        black = 1.0 / c.contrast_ratio
        linear = black + (1.0 - black) * value**c.gamma
        u = _PATTERN_UPSAMPLE
        pad = 8 * u
        up = np.pad(np.repeat(np.repeat(linear, u, axis=0), u, axis=1), pad).astype(np.float32)
        self.projector = projector
        self.pad = pad
        T_proj_world = projector.T_world_proj.inverse()
        z = T_proj_world.apply(scene.vertices + scene.origin)[:, 2]
        z = z[z > c.focal_mm * 1.5]
        zr = (z.min(), z.max()) if len(z) else (c.focus_distance_mm, c.focus_distance_mm)
        sig = self._sigma_dmd(np.array([*zr, c.focus_distance_mm]))
        lo = float(sig[2]) if zr[0] <= c.focus_distance_mm <= zr[1] else float(sig[:2].min())
        self.levels = _blur_levels(lo, float(sig[:2].max()))
        self.stack = [_gaussian(up, s * u).astype(np.float64) for s in self.levels]
        self.T_proj_world = T_proj_world

    def _sigma_dmd(self, z_mm: np.ndarray) -> np.ndarray:
        c = self.projector.config
        return np.hypot(c.blur_sigma_px, self.projector.coc_px(z_mm) / 4.0)

    def sample(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Relative emitted intensity towards each point (pattern, gamma, blur) and the
        point's distance from the projector centre (mm)."""
        p = _apply(self.T_proj_world, p_world)
        q = self.projector.camera.project(p)
        front = p[:, 2] > 0
        q = np.where(front[:, None], q, -1e6)
        u = _PATTERN_UPSAMPLE
        x = q[:, 0] * u + (u - 1) / 2 + self.pad
        y = q[:, 1] * u + (u - 1) / 2 + self.pad
        i0, f = _interp_levels(self.levels, self._sigma_dmd(np.maximum(p[:, 2], 1e-6)))
        value = np.zeros(len(p))
        for k, img in enumerate(self.stack):
            wgt = np.where(i0 == k, 1 - f, 0.0) + np.where(i0 == k - 1, f, 0.0)
            m = wgt > 0
            if np.any(m):
                value[m] += wgt[m] * _bilinear(img, x[m], y[m])
        return value, np.linalg.norm(p, axis=1)


def _albedo(
    obj: SceneObject,
    p_obj: np.ndarray,
    n_obj: np.ndarray,
    local_face: np.ndarray,
) -> np.ndarray:
    mat = obj.material
    if mat.albedo_fn is not None:
        return np.asarray(mat.albedo_fn(p_obj, n_obj), dtype=np.float64)
    if mat.texture is not None:
        tri = obj.mesh.vertices[obj.mesh.faces[local_face]]
        bary = trimesh.triangles.points_to_barycentric(tri, p_obj)
        uv = np.einsum("ij,ijk->ik", bary, mat.uv[obj.mesh.faces[local_face]])
        th, tw = mat.texture.shape
        x = np.clip(uv[:, 0] * tw - 0.5, 0, tw - 1)
        y = np.clip((1.0 - uv[:, 1]) * th - 0.5, 0, th - 1)
        return _bilinear(mat.texture, x, y)
    return np.full(len(p_obj), float(mat.albedo))


def _shade(
    scene: _Scene,
    tri: np.ndarray,
    p_rel: np.ndarray,
    d: np.ndarray,
    lighting: Lighting,
    light: _ProjectorLight | None,
) -> np.ndarray:
    """Radiance of hit points (relative coordinates ``p_rel``, ray directions ``d``)."""
    n = scene.normals[tri]
    facing = _rowdot(n, d) > 0
    n[facing] *= -1.0  # the side of the face the ray came from
    p_world = p_rel + scene.origin
    obj_idx = scene.object_of(tri)
    albedo = np.empty(len(tri))
    spec = np.zeros(len(tri))
    shin = np.ones(len(tri))
    for k, obj in enumerate(scene.objects):
        m = slice(None) if len(scene.objects) == 1 else obj_idx == k
        local = tri[m] - scene.face_offsets[k]
        n_obj = obj.mesh.face_normals[local]
        n_obj[facing[m]] *= -1.0
        albedo[m] = _albedo(obj, _apply(obj.T_world_obj.inverse(), p_world[m]), n_obj, local)
        spec[m] = obj.material.specular
        shin[m] = obj.material.shininess
    irradiance = np.full(len(tri), float(lighting.ambient))
    radiance_spec = np.zeros(len(tri))
    for lamp in lighting.lamps:
        e = lamp.irradiance_at(p_world, n)
        if lamp.shadows:
            lit = np.flatnonzero(e > 0)
            o = p_rel[lit] + _SHADOW_OFFSET_MM * n[lit]
            e[lit[scene.blocked(o, lamp.position_world - scene.origin - o)]] = 0.0
        irradiance += e
        if lamp.specular:
            s = np.flatnonzero((e > 0) & (spec > 0))
            if len(s):
                to_lamp = lamp.position_world - scene.origin - p_rel[s]
                h = to_lamp / np.linalg.norm(to_lamp, axis=1, keepdims=True)
                h -= d[s] / np.linalg.norm(d[s], axis=1, keepdims=True)
                h /= np.linalg.norm(h, axis=1, keepdims=True)
                nh = np.clip(_rowdot(n[s], h), 0, 1)
                radiance_spec[s] += spec[s] * e[s] * nh ** shin[s]
    if light is not None:
        to_proj = light.projector.T_world_proj.t - scene.origin - p_rel
        dist = np.linalg.norm(to_proj, axis=1)
        l_dir = to_proj / dist[:, None]
        cos_i = _rowdot(n, l_dir)
        lit = np.flatnonzero(cos_i > 0)
        value, _ = light.sample(p_world[lit])
        lit_m = value > 0
        lit, value = lit[lit_m], value[lit_m]
        if lighting.shadows and len(lit):
            o = p_rel[lit] + _SHADOW_OFFSET_MM * n[lit]
            _, t_block = scene.first_hit(o, to_proj[lit])
            free = t_block >= 1.0 - 1e-9
            lit, value = lit[free], value[free]
        e = light.projector.config.irradiance * value
        if lighting.falloff:
            e = e * (light.projector.config.focus_distance_mm / dist[lit]) ** 2
        irradiance[lit] += e * cos_i[lit]
        has_spec = spec[lit] > 0
        if np.any(has_spec):
            s = lit[has_spec]
            v_dir = -d[s] / np.linalg.norm(d[s], axis=1, keepdims=True)
            h = l_dir[s] + v_dir
            h /= np.linalg.norm(h, axis=1, keepdims=True)
            nh = np.clip(_rowdot(n[s], h), 0, 1)
            radiance_spec[s] += spec[s] * e[has_spec] * nh ** shin[s]
    return albedo * irradiance + radiance_spec, albedo, irradiance, n


# --------------------------------------------------------------------------- render
@dataclass
class _Samples:
    """Per-sample results of :func:`_trace`, each of shape (P, S) (normal: (P, S, 3))."""

    radiance: np.ndarray
    hit: np.ndarray
    depth: np.ndarray
    albedo: np.ndarray
    irradiance: np.ndarray
    normal: np.ndarray
    obj: np.ndarray


def _trace(
    cam: SimCamera,
    scene: _Scene | Sequence[_Scene],
    lighting: Lighting,
    light: _ProjectorLight | None,
    pixels: np.ndarray,
    offsets: np.ndarray,
    backplate: tuple[np.ndarray, np.ndarray] | None = None,
) -> _Samples:
    """Trace and shade the samples ``offsets`` (P, S, 2) of ``pixels``.

    ``scene`` may be a sequence of K scenes, the same objects at K instants of the
    exposure: sample s of pixel p is traced in scene ``(s + p) mod K`` (motion blur).
    ``backplate`` (radiance, depth), each (H * W,), is what a sample that hits nothing
    sees at its pixel (default: the lighting's background, no depth)."""
    scenes = [scene] if isinstance(scene, _Scene) else list(scene)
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
            rad[g], albedo[g], irradiance[g], normal[g] = _shade(
                sc, tri[idx], o_rel + t[idx, None] * dk[idx], dk[idx], lighting, light
            )
            obj[g] = sc.object_of(tri[idx])
            # v has z = 1, so t is the camera-frame depth
            depth[g] = t[idx]
        hit[rows] = hit_k
    shape = (n_pix, n_s)
    return _Samples(
        rad.reshape(shape),
        hit.reshape(shape),
        depth.reshape(shape),
        albedo.reshape(shape),
        irradiance.reshape(shape),
        normal.reshape(shape + (3,)),
        obj.reshape(shape),
    )


def _needs_refinement(smp: _Samples) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: whether its samples straddle a geometric edge (coverage, object or face
    orientation changes of more than a shallow crease), and the spread of their albedo."""
    geometric = np.any(smp.hit != smp.hit[:, :1], axis=1)
    geometric |= np.any(smp.obj != smp.obj[:, :1], axis=1)
    crease = np.abs(smp.normal - smp.normal[:, :1]).max(axis=2) > _REFINE_CREASE
    geometric |= np.any(crease, axis=1)
    return geometric, smp.albedo.max(axis=1) - smp.albedo.min(axis=1)


def _refine_set(geometric, albedo_spread, albedo, light, h, w) -> np.ndarray:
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


def _render_signal(
    cam: SimCamera,
    scene: _Scene | Sequence[_Scene],
    lighting: Lighting,
    light: _ProjectorLight | None,
    n: int,
    n_refine: int,
    window: tuple[int, int, int, int] | None = None,
    backplate: tuple[np.ndarray, np.ndarray] | None = None,
    reuse: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Expected electrons, depth, coverage and (pre-optics) radiance of the pixels of
    ``window`` (x0, y0, x1, y1; the whole image when None), each of shape
    (y1 - y0, x1 - x0); ``backplate`` as :func:`_trace`'s.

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
    first_scene = scene if isinstance(scene, _Scene) else scene[0]
    # object index + 1 (0: no hit) -> may its edges be refined
    refinable = np.array(
        [True] + [o.material.refine_edges for o in first_scene.objects], dtype=bool
    )
    # the sub-pixel sample positions are fixed (not drawn from the noise seed): a scene
    # renders to the same noise-free signal every time
    sampler = np.random.default_rng(_SAMPLER_SEED)

    def store(rows, smp: _Samples):
        radiance[rows] = smp.radiance.mean(axis=1)
        coverage[rows] = smp.hit.sum(axis=1) / smp.hit.shape[1]
        cnt = np.isfinite(smp.depth).sum(axis=1)
        with np.errstate(invalid="ignore"):
            depth[rows] = np.where(
                cnt > 0, np.nansum(smp.depth, axis=1) / np.maximum(cnt, 1), np.nan
            )

    def pix(rows):
        return all_pixels[rows]

    chunk = max(1, _CHUNK_RAYS // (n * n))
    for p0 in range(0, len(traced), chunk):
        rows = traced[p0 : p0 + chunk]
        offsets = _stratified(sampler, len(rows), n)
        smp = _trace(cam, scene, lighting, light, pix(rows), offsets, backplate)
        store(rows, smp)
        albedo[rows] = smp.albedo.mean(axis=1)
        irradiance[rows] = smp.irradiance.mean(axis=1)
        geometric[rows], albedo_spread[rows] = _needs_refinement(smp)
        if not refinable.all():
            eligible[rows] = np.any(refinable[smp.obj + 1] & (smp.obj >= 0), axis=1) | np.all(
                smp.obj < 0, axis=1
            )
    if n_refine > n:
        # adaptive supersampling: pixels on edges are integrated again with n_refine^2
        # stratified samples
        todo = _refine_set(geometric, albedo_spread, albedo, irradiance, h, w)
        todo = todo[eligible[todo]]
        chunk = max(1, _CHUNK_RAYS // (n_refine * n_refine))
        for p0 in range(0, len(todo), chunk):
            rows = todo[p0 : p0 + chunk]
            offsets = _stratified(sampler, len(rows), n_refine)
            store(rows, _trace(cam, scene, lighting, light, pix(rows), offsets, backplate))
    radiance = radiance.reshape(h, w).astype(np.float32)
    depth = depth.reshape(h, w)
    focus = cam.config.optics.focus_distance_mm
    sigma = np.hypot(cam.psf_sigma_px, cam.coc_px(np.where(np.isnan(depth), focus, depth)) / 4)
    blurred = _blur_varying(radiance, sigma.astype(np.float32))
    sensor = cam.config.sensor
    signal = blurred.astype(np.float64) * sensor.exposure_e
    if sensor.vignetting:
        signal *= camera_ray_maps(cam.camera)[2][y0:y1, x0:x1]
    return signal, depth, coverage.reshape(h, w), radiance


def _render_camera(
    cam: SimCamera,
    scene: _Scene | Sequence[_Scene],
    lighting: Lighting,
    light: _ProjectorLight | None,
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


_SCENE_CACHE_SIZE = 8
_SCENES: collections.OrderedDict = collections.OrderedDict()
_SCENES_LOCK = threading.Lock()


def _scene(objects: Sequence[SceneObject], origin: np.ndarray) -> _Scene:
    """The Embree scene of ``objects``, built once for the same objects (the same
    instances: objects are immutable) and origin, and kept for the next renders of them
    (a scan's patterns, a room's views, the part a probe touches); the least recently
    used of :data:`_SCENE_CACHE_SIZE` scenes is dropped."""
    origin = np.asarray(origin, dtype=np.float64)
    key = (tuple(objects), origin.tobytes())
    with _SCENES_LOCK:
        if key in _SCENES:
            _SCENES.move_to_end(key)
            return _SCENES[key]
    scene = _Scene(objects, origin)
    with _SCENES_LOCK:
        _SCENES[key] = scene
        while len(_SCENES) > _SCENE_CACHE_SIZE:
            _SCENES.popitem(last=False)
    return scene


def _motion_scenes(objects: Sequence[SceneObject], origin: np.ndarray) -> list[_Scene]:
    """One scene per instant of the exposure (a single scene when nothing moves)."""
    counts = {len(o.motion) for o in objects if o.motion}
    if not counts:
        return [_scene(objects, origin)]
    if len(counts) > 1:
        raise ValueError(f"moving objects must share one number of poses, got {sorted(counts)}")
    n_poses = counts.pop()
    return [
        _Scene(
            [
                dataclasses.replace(o, T_world_obj=o.motion[k], motion=()) if o.motion else o
                for o in objects
            ],
            origin,
        )
        for k in range(n_poses)
    ]


def _prepare(sim_rig: SimRig, objects: Sequence[SceneObject], lighting: Lighting):
    scenes = _motion_scenes(objects, sim_rig.rig_centre_world)
    light = None
    if lighting.pattern is not None:
        light = _ProjectorLight(sim_rig.projector, lighting.pattern, scenes[0])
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
    cam = _camera(sim_rig, which)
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
    p_rel = _apply(cam.T_world_cam, p_cam) - origin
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
        for scene in _motion_scenes(objects, origin):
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
    for scene in _motion_scenes(objects, origin):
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
        As :func:`render_view`.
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
    cam = _camera(sim_rig, which)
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


def _camera(sim_rig: SimRig, which: str) -> SimCamera:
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
        _camera(sim_rig, which),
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
    cam = _camera(sim_rig, which)
    p_world = np.asarray(p_world, dtype=np.float64).reshape(-1, 3)
    p_cam = cam.T_world_cam.inverse().apply(p_world)
    q = cam.camera.project(p_cam)
    w, h = cam.camera.image_size
    inside = np.all(np.isfinite(q), axis=1)
    inside &= (q[:, 0] >= -0.5) & (q[:, 0] <= w - 0.5) & (q[:, 1] >= -0.5) & (q[:, 1] <= h - 0.5)
    scene = _scene(objects, sim_rig.rig_centre_world)
    o_rel = cam.T_world_cam.t - scene.origin
    d = p_world - cam.T_world_cam.t
    _, t = scene.first_hit(o_rel, d)
    dist = np.linalg.norm(d, axis=1)
    return inside & (t >= 1.0 - tol_mm / dist)
