"""Shading of the points the camera rays hit, one implementation for every renderer:
albedo (constant, an analytic function of the hit point in the object's frame, or a UV
texture), Lambertian reflection of ambient light, of lamps and of the projector (shadowing
by a ray to each point light, optional inverse-square fall-off of the projector's light),
Blinn-Phong specular lobes.

:func:`shade` returns the terms apart, the room's light and the projector's: the images of
:mod:`probescan.sim.render` sum their radiance (:meth:`Shading.radiance`);
:mod:`probescan.sim.scan` keeps the projector's as a gain that multiplies each frame's value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import trimesh

from probescan.sim.arrays import apply_rigid, bilinear, rowdot
from probescan.sim.materials import Lighting, SceneObject
from probescan.sim.raycast import RayScene
from probescan.sim.rig import SimProjector

SHADOW_OFFSET_MM = 0.01
"""Shadow rays start this far off the surface, along its normal."""


class ProjectedLight(Protocol):
    """The projector's light as :func:`shade` asks for it
    (:class:`~probescan.sim.projection.ProjectorLight`, a scan's frames)."""

    projector: SimProjector

    def field(self, p_world: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple]:
        """At points ``p_world`` (M, 3) mm: where the light reaches them (> 0), (M,); the
        scale of its irradiance there, (M,); and arrays (M, ...) to keep for the lit ones."""


def surface_albedo(
    obj: SceneObject,
    p_obj: np.ndarray,
    n_obj: np.ndarray,
    local_face: np.ndarray,
) -> np.ndarray:
    """Albedo (N,) of hit points ``p_obj`` (N, 3) mm in the object's frame, with the
    object-frame normals ``n_obj`` (N, 3) of the faces hit (indices ``local_face`` (N,)
    into its mesh): the material's function, texture (bilinear at the hit's UV) or
    constant."""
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
        return bilinear(mat.texture, x, y)
    return np.full(len(p_obj), float(mat.albedo))


@dataclass
class Shading:
    """The shading terms of N hit points; M of them lit by the projector.

    Attributes
    ----------
    normal : ndarray of shape (N, 3)
        Unit face normals, on the side the ray came from.
    obj : ndarray of shape (N,), int
        Index of the scene object hit.
    albedo : ndarray of shape (N,)
    room : ndarray of shape (N,)
        Irradiance of the ambient light and the lamps (shadowed where they cast shadows).
    room_specular : ndarray of shape (N,)
        Radiance of the lamps' highlights (lamps with ``specular``).
    lit : ndarray of shape (M,), int
        The points the projector lights: facing it, in its field, not shadowed.
    projector : ndarray of shape (M,)
        The projector's irradiance on a surface facing it at each lit point, times the
        field's scale (fall-off applied when the lighting has it).
    cos_i : ndarray of shape (M,)
        Cosine of the incidence of the projector's light.
    projector_specular : ndarray of shape (M,)
        Radiance of the projector's highlight (0 on matte surfaces).
    field : tuple of ndarray
        The field's arrays of the lit points.
    """

    normal: np.ndarray
    obj: np.ndarray
    albedo: np.ndarray
    room: np.ndarray
    room_specular: np.ndarray
    lit: np.ndarray
    projector: np.ndarray
    cos_i: np.ndarray
    projector_specular: np.ndarray
    field: tuple

    def radiance(self) -> tuple[np.ndarray, np.ndarray]:
        """Radiance (N,) and total irradiance (N,) of the points."""
        irradiance = self.room.copy()
        irradiance[self.lit] += self.projector * self.cos_i
        specular = self.room_specular.copy()
        specular[self.lit] += self.projector_specular
        return self.albedo * irradiance + specular, irradiance


def _lobe(n: np.ndarray, l_dir: np.ndarray, d: np.ndarray, shininess: np.ndarray) -> np.ndarray:
    """Blinn-Phong factor ``cos(n, h)^shininess`` (N,), ``h`` halfway between the unit
    directions to the light ``l_dir`` and to the camera (against ray directions ``d``)."""
    h = l_dir - d / np.linalg.norm(d, axis=1, keepdims=True)
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    nh = np.clip(rowdot(n, h), 0, 1)
    return nh**shininess


def shade(
    scene: RayScene,
    tri: np.ndarray,
    p_rel: np.ndarray,
    d: np.ndarray,
    lighting: Lighting,
    light: ProjectedLight | None,
) -> Shading:
    """Shade hit points.

    Parameters
    ----------
    scene : RayScene
    tri : ndarray of shape (N,), int
        Triangle hit.
    p_rel : ndarray of shape (N, 3), mm
        Hit points, relative to ``scene.origin``.
    d : ndarray of shape (N, 3)
        Ray directions (any length).
    lighting : Lighting
    light : ProjectedLight, optional
        The projector's light; None: off.

    Returns
    -------
    Shading
    """
    n = scene.normals[tri]
    facing = rowdot(n, d) > 0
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
        albedo[m] = surface_albedo(
            obj, apply_rigid(obj.T_world_obj.inverse(), p_world[m]), n_obj, local
        )
        spec[m] = obj.material.specular
        shin[m] = obj.material.shininess
    room = np.full(len(tri), float(lighting.ambient))
    room_specular = np.zeros(len(tri))
    for lamp in lighting.lamps:
        e = lamp.irradiance_at(p_world, n)
        if lamp.shadows:
            on = np.flatnonzero(e > 0)
            o = p_rel[on] + SHADOW_OFFSET_MM * n[on]
            e[on[scene.blocked(o, lamp.position_world - scene.origin - o)]] = 0.0
        room += e
        if lamp.specular:
            s = np.flatnonzero((e > 0) & (spec > 0))
            if len(s):
                to_lamp = lamp.position_world - scene.origin - p_rel[s]
                l_dir = to_lamp / np.linalg.norm(to_lamp, axis=1, keepdims=True)
                room_specular[s] += spec[s] * e[s] * _lobe(n[s], l_dir, d[s], shin[s])
    lit = np.zeros(0, np.int64)
    e = cos_i = highlight = np.zeros(0)
    field: tuple = ()
    if light is not None:
        to_proj = light.projector.T_world_proj.t - scene.origin - p_rel
        dist = np.linalg.norm(to_proj, axis=1)
        l_dir = to_proj / dist[:, None]
        cos_all = rowdot(n, l_dir)
        lit = np.flatnonzero(cos_all > 0)
        reach, scale, field = light.field(p_world[lit])
        keep = reach > 0
        lit, scale, field = lit[keep], scale[keep], tuple(a[keep] for a in field)
        if lighting.shadows and len(lit):
            o = p_rel[lit] + SHADOW_OFFSET_MM * n[lit]
            _, t_block = scene.first_hit(o, to_proj[lit])
            free = t_block >= 1.0 - 1e-9
            lit, scale, field = lit[free], scale[free], tuple(a[free] for a in field)
        e = light.projector.config.irradiance * scale
        if lighting.falloff:
            e = e * (light.projector.config.focus_distance_mm / dist[lit]) ** 2
        cos_i = cos_all[lit]
        highlight = np.zeros(len(lit))
        has_spec = spec[lit] > 0
        if np.any(has_spec):
            s = lit[has_spec]
            highlight[has_spec] = spec[s] * e[has_spec] * _lobe(n[s], l_dir[s], d[s], shin[s])
    return Shading(n, obj_idx, albedo, room, room_specular, lit, e, cos_i, highlight, field)
