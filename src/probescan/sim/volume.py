"""The measuring volume of the paper rig (:func:`measuring_volume`) is the box that both
cameras and the projector see whole: 240 x 180 mm across, 600-800 mm from the
baseline, diagonal 360.6 mm. The VDI/VDE 2634-2 test bodies are sized from it.

:func:`facing` orients an object towards the rig; :func:`acceptance_poses` places the
VDI/VDE 2634-2 test bodies in the volume.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.geometry.transform import RigidTransform
from probescan.sim.rig import SimRig, rig_axes
from probescan.sim.truths import _points


@dataclass(frozen=True, eq=False)
class MeasuringVolume:
    """A box in the rig's working space.

    Parameters
    ----------
    T_world_volume : RigidTransform
        ``dst="world"``, ``src="volume"``: origin at the box's centre, axes those of the
        rig (x along the baseline towards the right camera, y down, z away from the rig).
    size_mm : tuple of float
        Edge lengths along x, y, z.
    """

    T_world_volume: RigidTransform
    size_mm: tuple[float, float, float]

    @property
    def diagonal_mm(self) -> float:
        return float(np.linalg.norm(self.size_mm))

    @property
    def centre_world(self) -> np.ndarray:
        return self.T_world_volume.t.copy()

    def point_world(self, fraction: np.ndarray) -> np.ndarray:
        """Points given as fractions of the half-sizes (-1..1 per axis), (N, 3) world."""
        f = np.atleast_2d(np.asarray(fraction, dtype=np.float64))
        return self.T_world_volume.apply(f * np.asarray(self.size_mm) / 2)

    def corners_world(self) -> np.ndarray:
        """(8, 3) corners, world frame."""
        s = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        return self.point_world(s)

    def contains(self, p_world: np.ndarray) -> np.ndarray:
        """Whether points lie in the box (its faces included, to 1e-9 mm), (N,) bool."""
        p = self.T_world_volume.inverse().apply(_points(p_world))
        return np.all(np.abs(p) <= np.asarray(self.size_mm) / 2 + 1e-9, axis=1)


PAPER_VOLUME_MM = (240.0, 180.0, 200.0)
"""Paper rig: the box 600-800 mm from the baseline that both cameras (10 px margin) and
the projector (5 px margin) see whole; diagonal 360.6 mm."""


def measuring_volume(
    sim_rig: SimRig, *, size_mm: tuple[float, float, float] = PAPER_VOLUME_MM
) -> MeasuringVolume:
    """The measuring volume: a box of ``size_mm`` centred at the rig's convergence point
    with the rig's axes (:data:`PAPER_VOLUME_MM` for the paper rig: 600-800 mm)."""
    T = RigidTransform(rig_axes(sim_rig), sim_rig.convergence_point_world, "world", "volume")
    return MeasuringVolume(T, tuple(map(float, size_mm)))


def facing(
    sim_rig: SimRig,
    position_world: np.ndarray,
    *,
    tilt_x_deg: float = 0.0,
    tilt_y_deg: float = 0.0,
    spin_deg: float = 0.0,
) -> np.ndarray:
    """Orientation ``R_world_obj`` of an object at ``position_world`` facing the rig.

    The object's z axis points from the baseline's midpoint to the position, its x
    axis stays in the plane of the rig's x and that line; then the object is spun
    about its z and tilted about its x and y (degrees, in that order).
    """
    z = np.asarray(position_world, dtype=np.float64) - sim_rig.rig_centre_world
    z = z / np.linalg.norm(z)
    y_rig = rig_axes(sim_rig)[:, 1]
    x = np.cross(y_rig, z)
    x = x / np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z], axis=1)
    turn = Rotation.from_euler("zxy", [spin_deg, tilt_x_deg, tilt_y_deg], degrees=True)
    return R @ turn.as_matrix()


def acceptance_poses(volume: MeasuringVolume, kind: str) -> list[RigidTransform]:
    """Poses ``T_world_obj`` across the volume for a VDI/VDE 2634-2 style test of the
    default :func:`sphere`, :func:`dumbbell` or :func:`plane`.

    - ``"sphere"``: 9 positions, the centre and the 8 corners of the box at 0.6 of the
      half-sizes (the 50 mm sphere stays inside the volume).
    - ``"dumbbell"``: 7 orientations of the bar centred in the volume: its 4 space
      diagonals, the x axis and the two diagonals of the x-y plane (a bar along z would
      hide one sphere behind the other; along y, 190 mm long, it leaves the volume).
    - ``"plane"``: 6 poses: facing the rig at 0.5 of the half-depth before, at and
      behind the centre, and at the centre tilted 30 deg about the rig's y axis both ways
      and about its x axis.
    """
    R_vol = volume.T_world_volume.R
    half = np.asarray(volume.size_mm) / 2

    def pose(R_vol_obj: np.ndarray, p_vol: np.ndarray) -> RigidTransform:
        return RigidTransform(R_vol @ R_vol_obj, volume.T_world_volume.apply(p_vol), "world", "obj")

    if kind == "sphere":
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
        points = np.concatenate([np.zeros((1, 3)), 0.6 * signs * half])
        return [pose(np.eye(3), p) for p in points]
    if kind == "dumbbell":
        dirs = [np.array([sx, sy, 1.0]) * half for sx in (-1, 1) for sy in (-1, 1)]
        dirs += [np.array([1.0, 0, 0]), np.array([half[0], half[1], 0])]
        dirs += [np.array([-half[0], half[1], 0])]
        return [pose(_x_along(d), np.zeros(3)) for d in dirs]
    if kind == "plane":
        poses = [pose(np.eye(3), np.array([0, 0, f * half[2]])) for f in (-0.5, 0.0, 0.5)]
        for axis, angle in (("y", 30.0), ("y", -30.0), ("x", 30.0)):
            R = Rotation.from_euler(axis, angle, degrees=True).as_matrix()
            poses.append(pose(R, np.zeros(3)))
        return poses
    raise ValueError(f"kind must be 'sphere', 'dumbbell' or 'plane', got {kind!r}")


def _x_along(direction: np.ndarray) -> np.ndarray:
    """A rotation whose x axis is ``direction`` and whose z axis is as close to +z as
    possible (the bar's frame)."""
    x = direction / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0]) - x[2] * x
    if np.linalg.norm(z) < 1e-9:
        z = np.array([0.0, 1.0, 0.0]) - x[1] * x
    z = z / np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=1)
