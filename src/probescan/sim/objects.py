"""Test objects of the virtual rig, each with the exact truth the scans are compared with.

Every object is built in its own frame ``obj`` with **z into the object**: the face meant
for the scanner is at the object's front (small z, outward normal -z), as for the boards
of :mod:`probescan.sim.boards`; placed with the identity rotation in the rig's frame it
faces the rig. An object is a :class:`SimObject`: the meshes the renderer casts rays
against and a truth that gives the signed distance of any point to the surface
(positive outside), exact for the analytic shapes; for the propeller blade it is the
exact distance to the rendered mesh itself.

The spheres are tessellated finely enough that the rendered surface lies within
0.0005 mm of the true sphere (icosphere, see :func:`sphere`), and their vertices are
pushed out so that the surface's mean radius is the true one: the truth's radius and
centre are those of the least-squares sphere of the rendered surface to 1e-5 mm.
Cylinders (bars, bores, the hub) use 256 or more sections (sagitta < 0.001 mm).

The truths are :mod:`probescan.sim.truths`; the measuring volume and the placements facing
the rig are :mod:`probescan.sim.volume`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from probescan.geometry.transform import RigidTransform
from probescan.sim.materials import Material, SceneObject
from probescan.sim.rig import SimRig
from probescan.sim.truths import (
    BladeTruth,
    BoreBlockTruth,
    DumbbellTruth,
    PlaneTruth,
    SphereTruth,
    Truth,
)
from probescan.sim.volume import facing

MATTE = Material(albedo=0.7)
"""Matte grey of a part sprayed for scanning."""

_SPHERE_SAGITTA_MM = 0.0005
_CYLINDER_SECTIONS = 256


def _obj_pose(T_world_obj: RigidTransform | None) -> RigidTransform:
    if T_world_obj is None:
        return RigidTransform.identity("world", "obj")
    if T_world_obj.dst != "world" or T_world_obj.src != "obj":
        raise ValueError(f"object poses map 'obj' to 'world', got {T_world_obj.name}")
    return T_world_obj


@dataclass(frozen=True, eq=False)
class SimObject:
    """A test object: what the renderer sees and the truth to compare with.

    Parameters
    ----------
    name : str
    scene_objects : list of SceneObject
        Meshes for :func:`~probescan.sim.render.render_view` and
        :func:`~probescan.sim.scan.render_scan`, all at the pose ``truth.T_world_obj``.
    truth : PlaneTruth, SphereTruth, DumbbellTruth, BoreBlockTruth or BladeTruth
        ``distance_mm(p_world) -> (N,)``, signed, positive outside; shape parameters.
    """

    name: str
    scene_objects: list[SceneObject]
    truth: Truth

    @property
    def T_world_obj(self) -> RigidTransform:
        return self.truth.T_world_obj

    @property
    def bounds_obj(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds of the meshes in the object frame, mm."""
        b = np.array([s.mesh.bounds for s in self.scene_objects])
        return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


def place(
    obj: SimObject,
    position_world: np.ndarray,
    R_world_obj: np.ndarray | Rotation | None = None,
) -> SimObject:
    """The object moved to a new pose (the meshes and the truth together).

    Parameters
    ----------
    obj : SimObject
    position_world : array of shape (3,), mm
        Where the object frame's origin goes.
    R_world_obj : ndarray (3, 3) or scipy Rotation, optional
        Orientation; default the identity (the object's z along the world's z, i.e.
        facing the left camera). :func:`facing` gives orientations facing the rig.
    """
    if R_world_obj is None:
        R = np.eye(3)
    elif isinstance(R_world_obj, Rotation):
        R = R_world_obj.as_matrix()
    else:
        R = np.asarray(R_world_obj, dtype=np.float64)
    T = RigidTransform(R, np.asarray(position_world, dtype=np.float64), "world", "obj")
    scene = [dataclasses.replace(s, T_world_obj=T) for s in obj.scene_objects]
    return SimObject(obj.name, scene, dataclasses.replace(obj.truth, T_world_obj=T))


def _scene(meshes: Sequence[tuple[str, trimesh.Trimesh]], T, material) -> list[SceneObject]:
    return [SceneObject(mesh, T, material, name) for name, mesh in meshes]


def plane(
    size_mm: tuple[float, float] = (300.0, 200.0),
    *,
    thickness_mm: float = 10.0,
    material: Material = MATTE,
    T_world_obj: RigidTransform | None = None,
) -> SimObject:
    """A flat plate whose front face z = 0 is the measured plane (VDI/VDE 2634-2's
    flatness standard: longer than half the volume's diagonal)."""
    T = _obj_pose(T_world_obj)
    w, h = size_mm
    mesh = trimesh.creation.box(
        extents=(w, h, thickness_mm),
        transform=trimesh.transformations.translation_matrix([0.0, 0.0, thickness_mm / 2]),
    )
    return SimObject(
        "plane", _scene([("plane", mesh)], T, material), PlaneTruth(T, (w, h, thickness_mm))
    )


def sphere_mesh(radius_mm: float, *, max_sagitta_mm: float = _SPHERE_SAGITTA_MM) -> trimesh.Trimesh:
    """An icosphere whose surface lies within ``max_sagitta_mm`` of the true sphere,
    its vertices pushed out so that the area-weighted mean radius is ``radius_mm``.

    Subdivision level s deviates at most 7.1e-5 R 4^(6 - s) inwards (measured): R = 25 mm
    needs s = 7 (327,680 faces, 0.00045 mm).
    """
    level = 1
    while 7.2e-5 * radius_mm * 4.0 ** (6 - level) > max_sagitta_mm:
        level += 1
    vertices, faces = _unit_sphere(level)
    return trimesh.Trimesh(vertices * radius_mm, faces, process=False)


@functools.lru_cache(maxsize=4)
def _unit_sphere(level: int) -> tuple[np.ndarray, np.ndarray]:
    """Icosphere vertices scaled to a mean radius of 1, and faces (read-only)."""
    unit = trimesh.creation.icosphere(subdivisions=level, radius=1.0)
    vertices = unit.vertices / _mean_radius(unit.triangles)
    faces = np.asarray(unit.faces)
    for a in (vertices, faces):
        a.setflags(write=False)
    return vertices, faces


def _mean_radius(tri: np.ndarray, n: int = 4) -> float:
    """Area-weighted mean distance of flat triangles' points from the origin (midpoint
    rule on n^2 sub-triangles' centroids)."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    keep = i + j < n
    b = np.concatenate(
        [
            np.stack([(i[keep] + 1 / 3), (j[keep] + 1 / 3)], axis=1) / n,  # upright
            np.stack(
                [(i[keep & (i + j < n - 1)] + 2 / 3), (j[keep & (i + j < n - 1)] + 2 / 3)], axis=1
            )
            / n,  # inverted
        ]
    )
    p = (
        tri[:, None, 0]
        + b[None, :, 0, None] * (tri[:, None, 1] - tri[:, None, 0])
        + b[None, :, 1, None] * (tri[:, None, 2] - tri[:, None, 0])
    )
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return float(np.sum(area[:, None] * np.linalg.norm(p, axis=2)) / (area.sum() * len(b)))


def sphere(
    radius_mm: float = 25.0,
    *,
    material: Material = MATTE,
    T_world_obj: RigidTransform | None = None,
) -> SimObject:
    """The probing-error sphere: 50 mm diameter by default, 0.139 of the paper rig's
    volume diagonal (VDI/VDE 2634-2 asks for 0.1-0.2)."""
    T = _obj_pose(T_world_obj)
    return SimObject(
        "sphere",
        _scene([("sphere", sphere_mesh(radius_mm))], T, material),
        SphereTruth(T, float(radius_mm)),
    )


def dumbbell(
    centre_distance_mm: float = 150.0,
    radius_mm: float = 20.0,
    *,
    bar_radius_mm: float = 6.0,
    material: Material = MATTE,
    T_world_obj: RigidTransform | None = None,
) -> SimObject:
    """The sphere-spacing standard: two spheres (40 mm diameter, 0.11 of the volume
    diagonal) 150 mm apart (0.42 of the diagonal; VDI/VDE 2634-2 asks for >= 0.3) on
    a bar along the object's x axis."""
    if not bar_radius_mm < radius_mm < centre_distance_mm / 2:
        raise ValueError("need bar radius < sphere radius < half the centre distance")
    T = _obj_pose(T_world_obj)
    half = centre_distance_mm / 2
    meshes = []
    for side, s in (("left", -1.0), ("right", 1.0)):
        mesh = sphere_mesh(radius_mm)
        meshes.append((f"dumbbell {side} sphere", mesh.apply_translation([s * half, 0, 0])))
    # the bar ends inside the spheres, short of their far halves
    inset = np.sqrt(radius_mm**2 - bar_radius_mm**2) - 1.0
    bar = trimesh.creation.cylinder(
        radius=bar_radius_mm,
        segment=[[-half + inset, 0, 0], [half - inset, 0, 0]],
        sections=_CYLINDER_SECTIONS,
    )
    meshes.append(("dumbbell bar", bar))
    return SimObject(
        "dumbbell",
        _scene(meshes, T, material),
        DumbbellTruth(T, float(centre_distance_mm), float(radius_mm), float(bar_radius_mm)),
    )


def bore_block_mesh(
    size_mm: tuple[float, float, float], bore_radius_mm: float, bore_depth_mm: float
) -> trimesh.Trimesh:
    """A block with a blind bore, as one watertight mesh with no T-junctions: the
    front face is fanned between the bore's mouth and the outline (through the corners)."""
    w, h, d = size_mm
    r, depth = bore_radius_mm, bore_depth_mm
    if not (0 < r < min(w, h) / 2 and 0 < depth < d):
        raise ValueError("the bore must fit inside the block")
    corners = np.arctan2([h, h, -h, -h], [w, -w, -w, w]) % (2 * np.pi)
    theta = np.unique(np.concatenate([np.linspace(0, 2 * np.pi, 512, endpoint=False), corners]))
    c, s = np.cos(theta), np.sin(theta)
    reach = np.minimum(w / 2 / np.maximum(np.abs(c), 1e-300), h / 2 / np.maximum(np.abs(s), 1e-300))
    n = len(theta)
    ring = np.stack([r * c, r * s], axis=1)
    outline = np.stack([reach * c, reach * s], axis=1)
    verts = np.concatenate(
        [
            np.column_stack([ring, np.zeros(n)]),  # mouth, 0..n
            np.column_stack([ring, np.full(n, depth)]),  # bore bottom rim
            np.column_stack([outline, np.zeros(n)]),  # front outline
            np.column_stack([outline, np.full(n, d)]),  # back outline
            [[0.0, 0.0, depth], [0.0, 0.0, d]],  # bottom and back centres
        ]
    )
    k = np.arange(n)
    k1 = (k + 1) % n
    mouth, rim, front, back = k, n + k, 2 * n + k, 3 * n + k
    mouth1, rim1, front1, back1 = k1, n + k1, 2 * n + k1, 3 * n + k1
    bottom_c, back_c = 4 * n, 4 * n + 1
    faces = np.concatenate(
        [
            np.stack([mouth, front, front1], 1),  # front annulus
            np.stack([mouth, front1, mouth1], 1),
            np.stack([mouth, mouth1, rim1], 1),  # bore wall
            np.stack([mouth, rim1, rim], 1),
            np.stack([rim, rim1, np.full(n, bottom_c)], 1),  # bore bottom
            np.stack([front, back, back1], 1),  # sides
            np.stack([front, back1, front1], 1),
            np.stack([back, np.full(n, back_c), back1], 1),  # back
        ]
    )
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def bore_block(
    size_mm: tuple[float, float, float] = (100.0, 80.0, 75.0),
    *,
    bore_radius_mm: float = 8.0,
    bore_depth_mm: float = 60.0,
    material: Material = MATTE,
    T_world_obj: RigidTransform | None = None,
) -> SimObject:
    """A block with a blind bore in its front face: 16 mm wide and 60 mm deep, so that
    at the rig's 12 deg toe-in each camera sees only the far side of the bore's wall and
    no point deeper than its mouth is seen by both cameras."""
    T = _obj_pose(T_world_obj)
    mesh = bore_block_mesh(size_mm, bore_radius_mm, bore_depth_mm)
    return SimObject(
        "bore-block",
        _scene([("bore-block", mesh)], T, material),
        BoreBlockTruth(T, tuple(map(float, size_mm)), float(bore_radius_mm), float(bore_depth_mm)),
    )


@dataclass(frozen=True)
class BladeConfig:
    """The propeller blade of the paper's case study, after a marine propeller's blade
    on a stub of its hub.

    Span along the object's x from ``root_radius_mm`` (inside the hub) to
    ``tip_radius_mm``; z is the propeller's axis (into the object). Sections are NACA
    four-digit profiles (mean line with ``camber`` at 40 % chord, closed trailing edge)
    of chord ``c(s) = root_chord + bulge sin(pi s) - (root_chord - tip_chord) s``
    (s = 0 at the root, 1 at the tip), thickness ratio linear from ``root_thickness`` to
    ``tip_thickness``, pitched (twisted) linearly from ``root_pitch_deg`` to
    ``tip_pitch_deg`` about the span and skewed by ``skew_mm s^2`` along the chord.
    The hub is a cylinder of ``hub_radius_mm`` about z with a flange of
    ``flange_radius_mm`` in front: the flange overhangs the blade's root (an optical
    undercut: the blade's face under it is hidden from the cameras and the projector).
    """

    root_radius_mm: float = 25.0
    tip_radius_mm: float = 200.0
    root_chord_mm: float = 50.0
    tip_chord_mm: float = 25.0
    chord_bulge_mm: float = 25.0
    camber: float = 0.05
    root_thickness: float = 0.14
    tip_thickness: float = 0.05
    root_pitch_deg: float = 50.0
    tip_pitch_deg: float = 18.0
    skew_mm: float = 15.0
    hub_radius_mm: float = 28.0
    hub_z_mm: tuple[float, float] = (-28.0, 30.0)
    flange_radius_mm: float = 48.0
    flange_thickness_mm: float = 8.0
    span_stations: int = 176
    chord_points: int = 100


def _naca(xi: np.ndarray, camber: float, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean line and half thickness (chord units) of a NACA 4-digit section, max camber
    at 40 % chord, closed trailing edge."""
    p = 0.4
    yc = np.where(
        xi < p,
        camber / p**2 * (2 * p * xi - xi**2),
        camber / (1 - p) ** 2 * (1 - 2 * p + 2 * p * xi - xi**2),
    )
    yt = (
        5
        * thickness
        * (0.2969 * np.sqrt(xi) - 0.1260 * xi - 0.3516 * xi**2 + 0.2843 * xi**3 - 0.1036 * xi**4)
    )
    return yc, yt


def blade_meshes(config: BladeConfig = BladeConfig()) -> tuple[trimesh.Trimesh, trimesh.Trimesh]:
    """The blade and the hub with its flange, two watertight meshes in the object frame."""
    c = config
    n = c.chord_points
    r = np.linspace(c.root_radius_mm, c.tip_radius_mm, c.span_stations)
    s = (r - r[0]) / (r[-1] - r[0])
    chord = (
        c.root_chord_mm
        + c.chord_bulge_mm * np.sin(np.pi * s)
        - (c.root_chord_mm - c.tip_chord_mm) * s
    )
    pitch = np.deg2rad(c.root_pitch_deg + (c.tip_pitch_deg - c.root_pitch_deg) * s)
    thick = c.root_thickness + (c.tip_thickness - c.root_thickness) * s
    # nearly uniform along the chord, mildly clustered at the edges: triangles of about
    # 1 x 0.5 mm everywhere (the truth is this mesh, so the edges need no finer cells)
    t = np.arange(n + 1) / n
    xi = 0.75 * t + 0.125 * (1 - np.cos(np.pi * t))
    # one ring per station: upper surface TE -> LE, then lower surface LE -> TE (open)
    ring_xi = np.concatenate([xi[::-1], xi[1:n]])
    upper = np.concatenate([np.ones(n + 1, bool), np.zeros(n - 1, bool)])
    m = len(ring_xi)
    verts = np.empty((len(r), m, 3))
    for j in range(len(r)):
        yc, yt = _naca(ring_xi, c.camber, thick[j])
        a = (ring_xi - 0.5) * chord[j] + c.skew_mm * s[j] ** 2
        b = chord[j] * np.where(upper, yc + yt, yc - yt)
        cb, sb = np.cos(pitch[j]), np.sin(pitch[j])
        verts[j] = np.column_stack([np.full(m, r[j]), a * cb + b * sb, a * sb - b * cb])
    idx = np.arange(len(r) * m).reshape(len(r), m)
    k, k1 = np.arange(m), (np.arange(m) + 1) % m
    faces = [
        np.concatenate(
            [
                np.stack([idx[j, k], idx[j, k1], idx[j + 1, k1]], 1),
                np.stack([idx[j, k], idx[j + 1, k1], idx[j + 1, k]], 1),
            ]
        )
        for j in range(len(r) - 1)
    ]
    # caps: strips between the upper and lower point of each chord position
    up = n - np.arange(n + 1)  # ring index of upper point i (i = 0: LE, n: TE)
    lo = np.concatenate([[n], n + np.arange(1, n), [0]])  # lower point i
    i = np.arange(n)
    cap = np.concatenate(
        [
            np.stack([up[i], up[i + 1], lo[i + 1]], 1)[up[i + 1] != lo[i + 1]],
            np.stack([up[i], lo[i + 1], lo[i]], 1)[up[i] != lo[i]],
        ]
    )
    faces.append(idx[-1][cap[:, ::-1]])
    faces.append(idx[0][cap])
    blade = trimesh.Trimesh(verts.reshape(-1, 3), np.concatenate(faces), process=False)
    if blade.volume < 0:
        blade.invert()
    z0, z1 = c.hub_z_mm
    front = z0 - c.flange_thickness_mm
    profile = np.array(
        [
            [0.0, front],
            [c.flange_radius_mm, front],
            [c.flange_radius_mm, z0],
            [c.hub_radius_mm, z0],
            [c.hub_radius_mm, z1],
            [0.0, z1],
        ]
    )
    hub = trimesh.creation.revolve(profile, sections=512)
    return blade, hub


def blade(
    config: BladeConfig = BladeConfig(),
    *,
    material: Material = MATTE,
    T_world_obj: RigidTransform | None = None,
) -> SimObject:
    """The propeller blade on its hub stub (:class:`BladeConfig`): 175 mm from the hub
    to the tip, with the flange's undercut over the root. The truth is the exact
    distance to the blade's mesh and the analytic hub (:class:`BladeTruth`)."""
    T = _obj_pose(T_world_obj)
    blade_mesh, hub = blade_meshes(config)
    return SimObject(
        "blade",
        _scene([("blade", blade_mesh), ("hub", hub)], T, material),
        BladeTruth(T, blade_mesh, config),
    )


OBJECT_NAMES = ("plane", "sphere", "dumbbell", "blade", "bore-block")

_FACTORIES = {
    "plane": plane,
    "sphere": sphere,
    "dumbbell": dumbbell,
    "blade": blade,
    "bore-block": bore_block,
}


def default_object(name: str, sim_rig: SimRig) -> SimObject:
    """One of :data:`OBJECT_NAMES` with its defaults, its bounding box centred at the
    rig's convergence point, facing the rig (the placement ``probescan scan --sim``
    uses). The blade is turned 20 deg about its span so its root face is seen at a
    gentler angle."""
    if name not in _FACTORIES:
        raise ValueError(f"unknown object {name!r}; known: {', '.join(OBJECT_NAMES)}")
    obj = _FACTORIES[name]()
    target = sim_rig.convergence_point_world
    R = facing(sim_rig, target, tilt_x_deg=-20.0 if name == "blade" else 0.0)
    centre_obj = obj.bounds_obj.mean(axis=0)
    return place(obj, target - R @ centre_obj, R)
