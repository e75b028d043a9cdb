"""The hand-held touch probe as meshes: the flag prism, its neck, the handle, the stylus with
its bent, sharp tip, and the hand that holds it.

All meshes are in the flag frame (:mod:`probescan.flag.model`): origin at the centre of the
top face, z along the prism axis out of the top, lateral face 1 towards +x. Below the
prism (z from 0 to -height) come a neck, the handle (where the hand grips), a straight
stylus and a bent end that carries the tip, so the tip can reach under overhangs:

====================  =========================================================
part                  geometry (flag frame, mm)
====================  =========================================================
flag                  hexagonal prism, side = face width (30), height 45
neck                  cylinder r 6, z -45 to -52
handle                cylinder r 12, z -52 to -118 (the grip), rounded ends
stylus                cylinder r 2.5, z -118 to -138
bent end              cone r 2.5 to 0.3, 14 mm long, 35 deg off the axis towards +x
tip                   :data:`P_TIP_FLAG`, the cone's apex (a sharp point)
====================  =========================================================

The hand (:func:`hand_mesh`) wraps four fingers around the handle and lays the thumb
along it towards the flag; a palm block and a forearm leave the handle on one side. A
grip reaching high puts the thumb (and sometimes the index's knuckle) over the lower
part of the flag's faces: the occlusion a real hand gives.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import trimesh

NECK_RADIUS_MM = 6.0
HANDLE_RADIUS_MM = 12.0
HANDLE_TOP_MM = -52.0
HANDLE_BOTTOM_MM = -118.0
STYLUS_RADIUS_MM = 2.5
STYLUS_BOTTOM_MM = -138.0
BEND_DEG = 35.0
BEND_LENGTH_MM = 14.0
FOREARM_MM = 70.0

P_TIP_FLAG = np.array(
    [
        BEND_LENGTH_MM * np.sin(np.radians(BEND_DEG)),
        0.0,
        STYLUS_BOTTOM_MM - BEND_LENGTH_MM * np.cos(np.radians(BEND_DEG)),
    ]
)
"""The tip's apex in the flag frame, mm: (8.03, 0, -149.47). A documented constant of the
virtual probe; a real probe's tip comes from its tip calibration."""
P_TIP_FLAG.setflags(write=False)

SKIN_ALBEDO = (0.35, 0.6)
"""Diffuse reflectance of skin in the near infrared-free visible band (dark to light)."""


def prism_mesh(side_mm: float, height_mm: float) -> trimesh.Trimesh:
    """The flag's hexagonal prism: top hexagon at z = 0, bottom at z = -height.

    Lateral face k (1 to 6) is the quad whose outward normal has azimuth 60 (k - 1) deg
    (its vertices at azimuths 60 (k - 1) -+ 30 deg, at the circumradius ``side_mm``).
    Faces are split in two triangles; normals point outwards.
    """
    az = np.radians(60.0 * np.arange(6) - 30.0)
    ring = side_mm * np.stack([np.cos(az), np.sin(az)], axis=1)
    top = np.column_stack([ring, np.zeros(6)])
    bottom = np.column_stack([ring, np.full(6, -height_mm)])
    vertices = np.concatenate([top, bottom, [[0, 0, 0], [0, 0, -height_mm]]])
    faces = []
    for k in range(6):
        a, b = k, (k + 1) % 6
        faces += [[a, 6 + a, 6 + b], [a, 6 + b, b]]
        faces += [[12, a, b], [13, 6 + b, 6 + a]]
    mesh = trimesh.Trimesh(vertices, np.array(faces), process=False)
    mesh.fix_normals()
    return mesh


def _segment(p0, p1, r0: float, r1: float, sections: int = 24) -> trimesh.Trimesh:
    """A (truncated) cone from p0 (radius r0) to p1 (radius r1), closed at both ends."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    z = axis / length
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    a = 2 * np.pi * np.arange(sections) / sections
    circle = np.cos(a)[:, None] * x + np.sin(a)[:, None] * y
    ring0 = p0 + r0 * circle
    ring1 = p1 + r1 * circle
    vertices = np.concatenate([ring0, ring1, [p0, p1]])
    c0, c1 = 2 * sections, 2 * sections + 1
    faces = []
    for k in range(sections):
        j = (k + 1) % sections
        faces += [[k, j, sections + j], [k, sections + j, sections + k]]
        faces += [[c0, j, k], [c1, sections + k, sections + j]]
    # (x, y, z) is right-handed and the rings run from x to y: every face winds outward
    return trimesh.Trimesh(vertices, np.array(faces), process=False)


@functools.lru_cache(maxsize=1)
def _unit_sphere() -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and faces (F, 3) of the unit icosphere the ellipsoids are made of,
    read-only (a hand has six ellipsoids and a probing plan tries hundreds of hands)."""
    sphere = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.array(sphere.vertices), np.array(sphere.faces)
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


def _ellipsoid(centre, axes: np.ndarray, radii) -> trimesh.Trimesh:
    """An ellipsoid with semi-axes ``radii`` along the columns of ``axes``."""
    unit, faces = _unit_sphere()
    v = (unit * np.asarray(radii, float)) @ np.asarray(axes, float).T + centre
    return trimesh.Trimesh(v, faces.copy(), process=False)


def probe_body_mesh() -> trimesh.Trimesh:
    """Neck, handle, stylus and bent tip (everything of the probe but the flag), flag frame."""
    parts = [
        _segment([0, 0, -44.0], [0, 0, HANDLE_TOP_MM + 0.5], NECK_RADIUS_MM, NECK_RADIUS_MM),
        _segment(
            [0, 0, HANDLE_TOP_MM], [0, 0, HANDLE_BOTTOM_MM], HANDLE_RADIUS_MM, HANDLE_RADIUS_MM, 32
        ),
        _segment(
            [0, 0, HANDLE_BOTTOM_MM + 1.0],
            [0, 0, STYLUS_BOTTOM_MM],
            STYLUS_RADIUS_MM,
            STYLUS_RADIUS_MM,
            16,
        ),
        _segment([0, 0, STYLUS_BOTTOM_MM + 0.5], P_TIP_FLAG, STYLUS_RADIUS_MM, 0.05, 16),
    ]
    return trimesh.util.concatenate(parts)


@dataclass(frozen=True)
class Grip:
    """How the hand holds the handle.

    Parameters
    ----------
    azimuth_deg : float
        Direction (about the flag's z, from +x) in which the palm and forearm leave the
        handle.
    thumb_top_mm : float
        z of the thumb's tip in the flag frame: below -45 it stays on the handle, above
        it lies over the bottom of the faces around ``azimuth_deg + 180``.
    forearm_drop_deg : float
        Angle of the forearm below the plane normal to the probe's axis.
    """

    azimuth_deg: float = 0.0
    thumb_top_mm: float = -55.0
    forearm_drop_deg: float = 40.0


def hand_mesh(grip: Grip) -> trimesh.Trimesh:
    """A hand around the handle, flag frame: four fingers, thumb, palm, forearm.

    The fingers are flattened rings (ellipsoids) round the handle at four heights; the
    palm an ellipsoid on the ``azimuth_deg`` side; the thumb a capsule on the opposite
    side running up along the handle to ``thumb_top_mm``; the forearm a cone from the
    palm, :data:`FOREARM_MM` long (the rest of the arm is out of the scene), leaving at
    ``forearm_drop_deg`` below the horizontal.
    """
    a = np.radians(grip.azimuth_deg)
    out = np.array([np.cos(a), np.sin(a), 0.0])
    side = np.array([-np.sin(a), np.cos(a), 0.0])
    z = np.array([0.0, 0.0, 1.0])
    r_ring = HANDLE_RADIUS_MM + 4.5
    parts = []
    for zc in (-68.0, -81.0, -94.0, -106.0):
        parts.append(_ellipsoid([0, 0, zc], np.stack([out, side, z], 1), [r_ring, r_ring, 5.5]))
    palm_c = (HANDLE_RADIUS_MM + 14.0) * out + np.array([0, 0, -85.0])
    parts.append(_ellipsoid(palm_c, np.stack([out, side, z], 1), [16.0, 30.0, 34.0]))
    thumb_base = -(HANDLE_RADIUS_MM + 5.0) * out + np.array([0, 0, -80.0])
    thumb_tip = -(HANDLE_RADIUS_MM + 4.0) * out + np.array([0, 0, grip.thumb_top_mm])
    if grip.thumb_top_mm > -45.0:
        # over the flag the thumb lies on its faces (inradius 26 mm at the default size)
        thumb_tip = -(26.0 + 5.5) * out + np.array([0, 0, grip.thumb_top_mm])
    parts.append(_segment(thumb_base, thumb_tip, 8.0, 7.0, 16))
    parts.append(_ellipsoid(thumb_tip, np.stack([out, side, z], 1), [6.0, 7.5, 9.0]))
    drop = np.radians(grip.forearm_drop_deg)
    arm_dir = np.cos(drop) * out - np.sin(drop) * z
    arm_start = palm_c + 10.0 * out
    parts.append(_segment(arm_start, arm_start + FOREARM_MM * arm_dir, 27.0, 30.0, 24))
    return trimesh.util.concatenate(parts)
