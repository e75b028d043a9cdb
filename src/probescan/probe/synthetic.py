"""Exact synthetic observations of the flag and of reference planes, for tests and benchmarks.

No rendering: the flag's corners are projected through a :class:`StereoRig` and given
Gaussian pixel noise, so estimators can be checked against a known truth and their
predicted covariance against a Monte-Carlo run. The rendered virtual rig (``sim``) is the
end-to-end check; this is the exact one.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.camera.model import StereoRig
from probescan.flag.model import FaceModel, FlagModel
from probescan.geometry.transform import RigidTransform
from probescan.probe.pose import FaceObservation

MAX_INCIDENCE_DEG = 70.0


def camera_centres_world(rig: StereoRig) -> np.ndarray:
    """Projection centres of the left and right cameras in the world frame, (2, 3), mm."""
    T = rig.T_right_left
    return np.stack([np.zeros(3), -T.R.T @ T.t])


def visible_faces(
    rig: StereoRig,
    flag: FlagModel,
    T_world_flag: RigidTransform,
    *,
    max_incidence_deg: float = MAX_INCIDENCE_DEG,
) -> tuple[int, ...]:
    """Faces that turn towards both cameras (within the incidence) and lie inside both images."""
    centres = camera_centres_world(rig)
    cos_max = np.cos(np.deg2rad(max_incidence_deg))
    out = []
    for face in flag.faces:
        p_world = T_world_flag.apply(face.p_flag)
        n_world = T_world_flag.rotate(face.normal_flag)
        c = p_world.mean(axis=0)
        ok = True
        for centre, cam, T in (
            (centres[0], rig.left, None),
            (centres[1], rig.right, rig.T_right_left),
        ):
            view = centre - c
            if n_world @ view < cos_max * np.linalg.norm(view):
                ok = False
                break
            q = cam.project(p_world if T is None else T.apply(p_world))
            w, h = cam.image_size
            if not np.all(np.isfinite(q)) or np.any(q < 0) or np.any(q > [w - 1, h - 1]):
                ok = False
                break
        if ok:
            out.append(face.face_id)
    return tuple(out)


def observe_flag(
    rig: StereoRig,
    flag: FlagModel,
    T_world_flag: RigidTransform,
    *,
    sigma_px: float,
    rng: np.random.Generator,
    face_ids: tuple[int, ...] | None = None,
    max_incidence_deg: float = MAX_INCIDENCE_DEG,
) -> tuple[FaceObservation, ...]:
    """The corners of the visible faces (or of ``face_ids``) with Gaussian pixel noise.

    Parameters
    ----------
    rig : StereoRig
    flag : FlagModel
        The true flag (perturbed from the nominal design where a test wants it).
    T_world_flag : RigidTransform
    sigma_px : float
        Standard deviation of the noise per pixel coordinate.
    rng : numpy.random.Generator
    face_ids : tuple of int, optional
        Faces to observe; default those :func:`visible_faces` finds.
    max_incidence_deg : float

    Returns
    -------
    tuple of FaceObservation
    """
    if face_ids is None:
        face_ids = visible_faces(rig, flag, T_world_flag, max_incidence_deg=max_incidence_deg)
    out = []
    for k in face_ids:
        face = flag.face(k)
        p_left = T_world_flag.apply(face.p_flag)
        ql = rig.left.project(p_left)
        qr = rig.right.project(rig.T_right_left.apply(p_left))
        ql = ql + rng.normal(0.0, sigma_px, ql.shape)
        qr = qr + rng.normal(0.0, sigma_px, qr.shape)
        out.append(FaceObservation(k, face.grid_ij.copy(), ql, qr))
    return tuple(out)


def random_flag_pose(
    rig: StereoRig,
    rng: np.random.Generator,
    *,
    distance_mm: float = 700.0,
    spread_mm: float = 60.0,
    tilt_deg: float = 40.0,
) -> RigidTransform:
    """A flag pose in front of the rig, its axis roughly upright (image -y), turned at random.

    The flag's z axis (out of the top face) leans within ``tilt_deg`` of the world's -y
    (up in the images) and towards the cameras, and the flag spins freely about it.
    """
    spin = rng.uniform(0, 2 * np.pi)
    R_up = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # flag z -> world -y
    tilt = Rotation.from_rotvec(rng.normal(0, np.deg2rad(tilt_deg) / 2, 3) * [1, 0, 1])
    R = tilt.as_matrix() @ R_up @ Rotation.from_rotvec([0, 0, spin]).as_matrix()
    centre = np.array([0.0, 0.0, distance_mm]) + rng.uniform(-spread_mm, spread_mm, 3)
    return RigidTransform(R, centre, "world", "flag")


def perturbed_flag(
    flag: FlagModel,
    rng: np.random.Generator,
    *,
    translation_mm: float = 0.3,
    rotation_deg: float = 0.5,
) -> FlagModel:
    """A flag as printed and assembled: every face moved rigidly off its design pose.

    Each face frame is turned by ``rotation_deg`` about a random axis and shifted by
    ``translation_mm`` in a random direction (about its own origin), corners with it.
    """
    faces = []
    for f in flag.faces:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        shift = rng.normal(size=3)
        shift *= translation_mm / np.linalg.norm(shift)
        dR = Rotation.from_rotvec(np.deg2rad(rotation_deg) * axis).as_matrix()
        T = f.T_flag_face
        T_new = RigidTransform(T.R @ dR, T.t + shift, "flag", f.frame)
        faces.append(FaceModel(f.face_id, T_new, f.grid_ij, T_new.apply(f.p_face)))
    return FlagModel(
        tuple(faces), flag.layout, flag.side_mm, flag.height_mm, name=flag.name, measured=True
    )


def plane_cloud(
    p_on_plane: np.ndarray,
    normal: np.ndarray,
    rng: np.random.Generator,
    *,
    n_points: int = 3000,
    radius_mm: float = 40.0,
    hole_mm: float = 3.0,
    sigma_mm: float = 0.02,
    outlier_fraction: float = 0.02,
) -> np.ndarray:
    """A scanned plane through a point: a noisy disc with a hole where the probe hides it.

    Parameters
    ----------
    p_on_plane : ndarray of shape (3,), mm
        A point of the plane (the tip touching it), the disc's centre.
    normal : ndarray of shape (3,)
    rng : numpy.random.Generator
    n_points : int
    radius_mm : float
        Disc radius.
    hole_mm : float
        No points within this distance of the centre (the stylus shadows them).
    sigma_mm : float
        Scanner noise along the normal.
    outlier_fraction : float
        Share of points thrown up to 5 mm off the plane (the stylus, reflections).

    Returns
    -------
    ndarray of shape (n_points, 3), mm
    """
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    r = np.sqrt(rng.uniform(hole_mm**2, radius_mm**2, n_points))
    a = rng.uniform(0, 2 * np.pi, n_points)
    h = rng.normal(0.0, sigma_mm, n_points)
    out = rng.random(n_points) < outlier_fraction
    h[out] = rng.uniform(-5.0, 5.0, np.count_nonzero(out))
    return (
        np.asarray(p_on_plane, dtype=np.float64)
        + (r * np.cos(a))[:, None] * u
        + (r * np.sin(a))[:, None] * v
        + h[:, None] * n
    )


def pose_with_tip_at(
    p_tip_world: np.ndarray,
    p_tip_flag: np.ndarray,
    axis_world: np.ndarray,
    spin_rad: float = 0.0,
) -> RigidTransform:
    """The flag pose that puts the tip at a point, the flag's z axis along a direction.

    Parameters
    ----------
    p_tip_world : ndarray of shape (3,), mm
        Where the tip touches.
    p_tip_flag : ndarray of shape (3,), mm
        The tip in the flag frame.
    axis_world : ndarray of shape (3,)
        Direction of the flag's z axis (out of its top face) in the world; for a stylus on
        the z axis below the flag, the direction from the tip towards the flag.
    spin_rad : float
        Turn of the flag about that axis.

    Returns
    -------
    RigidTransform
        ``T_world_flag``.
    """
    z = np.asarray(axis_world, dtype=np.float64)
    z = z / np.linalg.norm(z)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x)
    R = (
        np.stack([x, np.cross(z, x), z], axis=1)
        @ Rotation.from_rotvec([0, 0, spin_rad]).as_matrix()
    )
    t = np.asarray(p_tip_world, dtype=np.float64) - R @ np.asarray(p_tip_flag, dtype=np.float64)
    return RigidTransform(R, t, "world", "flag")
