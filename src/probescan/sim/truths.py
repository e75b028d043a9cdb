"""The exact truth of the virtual rig's test objects: the signed distance of any point to
the surface (positive outside), analytic for the planes, spheres, bars and bores, and the
exact distance to the rendered mesh itself for the propeller blade."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import trimesh

from probescan.geometry.transform import RigidTransform
from probescan.inspection.mesh_distance import MeshIndex

if TYPE_CHECKING:
    from probescan.sim.objects import BladeConfig


def _points(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    return p


@dataclass(frozen=True, eq=False)
class PlaneTruth:
    """A flat plate: the box ``|x| <= w/2, |y| <= h/2, 0 <= z <= t`` of its frame.

    The measured surface is the front face z = 0 (outward normal -z).
    """

    T_world_obj: RigidTransform
    size_mm: tuple[float, float, float]

    def distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance to the plate (positive outside), exact, (N,) mm."""
        w, h, t = self.size_mm
        p = self.T_world_obj.inverse().apply(_points(p_world)) - (0.0, 0.0, t / 2)
        return _box_sdf(p, np.array([w, h, t]) / 2)

    @property
    def normal_world(self) -> np.ndarray:
        """Outward normal of the front face, world frame."""
        return -self.T_world_obj.R[:, 2]

    @property
    def point_world(self) -> np.ndarray:
        """Centre of the front face, world frame, mm."""
        return self.T_world_obj.t.copy()

    def front_distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance to the (unbounded) front plane, positive in front, (N,) mm."""
        return (_points(p_world) - self.point_world) @ self.normal_world


@dataclass(frozen=True, eq=False)
class SphereTruth:
    """A sphere of ``radius_mm`` centred at the origin of its frame."""

    T_world_obj: RigidTransform
    radius_mm: float

    @property
    def centre_world(self) -> np.ndarray:
        return self.T_world_obj.t.copy()

    def distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance to the sphere (positive outside), exact, (N,) mm."""
        return np.linalg.norm(_points(p_world) - self.T_world_obj.t, axis=1) - self.radius_mm


@dataclass(frozen=True, eq=False)
class DumbbellTruth:
    """Two spheres of ``radius_mm`` at x = -L/2 and +L/2 of the frame, joined by a bar
    (a cylinder of ``bar_radius_mm`` along x between them)."""

    T_world_obj: RigidTransform
    centre_distance_mm: float
    radius_mm: float
    bar_radius_mm: float

    @property
    def centres_world(self) -> np.ndarray:
        """(2, 3) sphere centres, world frame, mm."""
        half = self.centre_distance_mm / 2
        return self.T_world_obj.apply(np.array([[-half, 0.0, 0.0], [half, 0.0, 0.0]]))

    @property
    def spheres(self) -> tuple[SphereTruth, SphereTruth]:
        return tuple(
            SphereTruth(RigidTransform(self.T_world_obj.R, c, "world", "obj"), self.radius_mm)
            for c in self.centres_world
        )

    def distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance to the dumbbell (positive outside; exact outside the body),
        (N,) mm."""
        p = self.T_world_obj.inverse().apply(_points(p_world))
        half = self.centre_distance_mm / 2
        d = [np.linalg.norm(p - (s * half, 0.0, 0.0), axis=1) - self.radius_mm for s in (-1, 1)]
        radial = np.hypot(p[:, 1], p[:, 2]) - self.bar_radius_mm
        axial = np.abs(p[:, 0]) - half
        q = np.stack([radial, axial], axis=1)
        bar = np.minimum(q.max(axis=1), 0.0) + np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return np.minimum(np.minimum(d[0], d[1]), bar)


@dataclass(frozen=True, eq=False)
class BoreBlockTruth:
    """A block ``|x| <= w/2, |y| <= h/2, 0 <= z <= d`` with a blind bore of
    ``bore_radius_mm`` along z from the front face z = 0 down to ``bore_depth_mm``."""

    T_world_obj: RigidTransform
    size_mm: tuple[float, float, float]
    bore_radius_mm: float
    bore_depth_mm: float

    def distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance to the block's surface (positive outside), exact, (N,) mm.

        The minimum over the surface's pieces: the front face less the bore's mouth,
        the other five faces, the bore's wall and its bottom.
        """
        p = self.T_world_obj.inverse().apply(_points(p_world))
        w, h, d = self.size_mm
        r, depth = self.bore_radius_mm, self.bore_depth_mm
        half = np.array([w / 2, h / 2, d / 2])
        c = p - (0.0, 0.0, d / 2)
        dist = np.full(len(p), np.inf)
        for axis in range(3):
            for sign in (-1.0, 1.0):
                q = np.clip(c, -half, half)
                q[:, axis] = sign * half[axis]
                if axis == 2 and sign < 0:  # the front face, less the bore's mouth
                    rho = np.hypot(q[:, 0], q[:, 1])
                    mouth = rho < r
                    scale = r / np.maximum(rho[mouth], 1e-300)
                    q[mouth, 0] *= scale
                    q[mouth, 1] *= scale
                    q[mouth & (rho == 0), 0] = r
                dist = np.minimum(dist, np.linalg.norm(c - q, axis=1))
        rho = np.hypot(p[:, 0], p[:, 1])
        dz = np.maximum.reduce([np.zeros(len(p)), -p[:, 2], p[:, 2] - depth])
        dist = np.minimum(dist, np.hypot(rho - r, dz))  # the wall
        dist = np.minimum(dist, np.hypot(np.maximum(rho - r, 0.0), p[:, 2] - depth))  # bottom
        inside = np.all(np.abs(c) < half, axis=1) & ~((rho < r) & (p[:, 2] < depth))
        return np.where(inside, -dist, dist)


@dataclass(frozen=True, eq=False)
class BladeTruth:
    """The propeller blade (a mesh) on its hub stub (two coaxial cylinders about z).

    Distances to the blade are exact to its mesh (what the renderer casts rays
    against: :class:`~probescan.inspection.mesh_distance.MeshIndex`), signed by the
    angle-weighted pseudo-normal at the closest point.
    The hub and flange are analytic (their 512-section meshes lie within 0.001 mm).
    """

    T_world_obj: RigidTransform
    mesh: trimesh.Trimesh
    config: BladeConfig

    def distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance to the blade and hub (positive outside; exact outside the
        body), (N,) mm."""
        p = self.T_world_obj.inverse().apply(_points(p_world))
        c = self.config
        z0, z1 = c.hub_z_mm
        rho = np.hypot(p[:, 0], p[:, 1])
        hub = _cylinder_sdf(rho, p[:, 2], c.hub_radius_mm, z0, z1)
        flange = _cylinder_sdf(rho, p[:, 2], c.flange_radius_mm, z0 - c.flange_thickness_mm, z0)
        return np.minimum(_mesh_index(self.mesh).signed_distance(p), np.minimum(hub, flange))

    def hub_distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance to the hub and its flange alone, (N,) mm."""
        p = self.T_world_obj.inverse().apply(_points(p_world))
        c = self.config
        z0, z1 = c.hub_z_mm
        rho = np.hypot(p[:, 0], p[:, 1])
        hub = _cylinder_sdf(rho, p[:, 2], c.hub_radius_mm, z0, z1)
        flange = _cylinder_sdf(rho, p[:, 2], c.flange_radius_mm, z0 - c.flange_thickness_mm, z0)
        return np.minimum(hub, flange)


def _cylinder_sdf(rho: np.ndarray, z: np.ndarray, radius: float, z0: float, z1: float):
    """Exact signed distance to the solid cylinder rho <= radius, z0 <= z <= z1."""
    q = np.stack([rho - radius, np.abs(z - (z0 + z1) / 2) - (z1 - z0) / 2], axis=1)
    return np.minimum(q.max(axis=1), 0.0) + np.linalg.norm(np.maximum(q, 0.0), axis=1)


def _box_sdf(p: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


@functools.lru_cache(maxsize=16)
def _mesh_index_cached(mesh_id: int, mesh: trimesh.Trimesh) -> MeshIndex:
    return MeshIndex(mesh)


def _mesh_index(mesh: trimesh.Trimesh) -> MeshIndex:
    return _mesh_index_cached(id(mesh), mesh)


Truth = PlaneTruth | SphereTruth | DumbbellTruth | BoreBlockTruth | BladeTruth
