"""What a rendered scene is made of: materials, objects placed in the world, lamps and the
projector's light.

Radiometry is relative: irradiance is in the unit of :attr:`Lighting.ambient` (1 = room
light of the default exposure) and :attr:`SensorConfig.exposure_e` turns the radiance of
an albedo-1 Lambertian surface under unit irradiance into electrons.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from probescan.geometry.transform import RigidTransform
from probescan.sim.arrays import rowdot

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
        d2 = rowdot(to_lamp, to_lamp)
        inv_d = 1.0 / np.sqrt(d2)
        axis = self.aim_world - self.position_world
        d0 = np.sqrt(axis @ axis)
        # cos(i) / d^2 = (n . l) / d^3 and cos(alpha) = -(l . axis) / (d d0), l = to_lamp
        e = rowdot(n_world, to_lamp)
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
