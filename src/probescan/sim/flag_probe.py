"""The probe in the virtual rig: its flag, a textured, glossy prism, on a hand-held probe,
and the poses a person holds it in.

The seven faces carry their printed artwork (:func:`probescan.flag.artwork.face_artwork`,
rasterised at :data:`TEXTURE_PX_PER_MM`), so what is rendered is what is printed; the
prism's geometry is the flag model's own (``FlagModel.side_mm``, ``height_mm``, each face's
``T_flag_face``). The faces are laminated: a Blinn-Phong lobe of the room lamp that can wash
out a patch. The hand (:mod:`probescan.sim.probe_geometry`) hides parts of the flag in some
poses; the hand trembles during the exposure (motion blur from time-sampled poses); the
lens defocuses with depth; the sensor adds its noise (:class:`FlagRealism`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from probescan.flag.artwork import face_artwork, rasterize
from probescan.flag.layout import FaceLayout
from probescan.flag.model import FlagModel
from probescan.geometry.transform import RigidTransform
from probescan.sim.materials import Material, SceneObject
from probescan.sim.probe_geometry import (
    P_TIP_FLAG,
    SKIN_ALBEDO,
    Grip,
    hand_mesh,
    prism_mesh,
    probe_body_mesh,
)
from probescan.sim.rig import SimRig, inside_both, rig_axes
from probescan.sim.scene import INK_ALBEDO, PAPER_ALBEDO
from probescan.sim.volume import measuring_volume

TEXTURE_PX_PER_MM = 20.0
"""Raster of the face artwork used as texture: 0.05 mm, a quarter of a camera pixel's
footprint at 600 mm on the paper rig (0.165 mm)."""

BODY_ALBEDO = 0.12
"""The probe's black plastic (3-D printed PLA) and the flag's unprinted bottom."""


@dataclass(frozen=True)
class FlagRealism:
    """How real a flag render is.

    Parameters
    ----------
    samples_per_side, refine_samples_per_side : int
        Sub-pixel rays (see :func:`~probescan.sim.render.render_view`).
    noise_scale : float
        Scales the sensor noise (1: the paper rig's CCD).
    gloss : float
        Weight of the lamination's Blinn-Phong lobe (0: matte print).
    shininess : float
        Blinn-Phong exponent of the lamination.
    tremor_mm_s : float
        Speed of the hand's tremor (a physiological tremor of a hand holding a tool still
        moves it a few mm/s).
    tremor_deg_s : float
        Angular speed of the tremor.
    exposure_ms : float
        Exposure time over which the tremor blurs the image.
    motion_poses : int
        Poses sampled over the exposure (1: no motion blur); a divisor of both
        ``samples_per_side**2`` and ``refine_samples_per_side**2`` spreads them evenly.
    hand : bool
        Put the hand on the probe.
    """

    samples_per_side: int = 2
    refine_samples_per_side: int = 6
    noise_scale: float = 1.0
    gloss: float = 0.35
    shininess: float = 40.0
    tremor_mm_s: float = 4.0
    tremor_deg_s: float = 2.0
    exposure_ms: float = 30.0
    motion_poses: int = 4
    hand: bool = True


REALISTIC = FlagRealism()
"""The default: supersampled edges, gloss, tremor blur over a 30 ms exposure, noise."""
QUICK = FlagRealism(samples_per_side=1, refine_samples_per_side=3, motion_poses=1)
"""Cheaper sampling and no motion blur (gloss, hand and noise kept): for tests."""


@functools.lru_cache(maxsize=16)
def face_texture(layout: FaceLayout, face_id: int, side_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The albedo of a face's printed artwork (ink to paper), rasterised at
    :data:`TEXTURE_PX_PER_MM`: a read-only float32 raster (H, W) and the face coordinates
    (2,), mm, of the centre of its pixel (0, 0) (:func:`probescan.flag.artwork.rasterize`)."""
    image, origin = rasterize(
        face_artwork(layout, face_id, side_mm), TEXTURE_PX_PER_MM, supersample=2
    )
    albedo = (INK_ALBEDO + (PAPER_ALBEDO - INK_ALBEDO) * image).astype(np.float32)
    albedo.setflags(write=False)
    return albedo, origin


def texture_lookup(
    tex: np.ndarray, x: np.ndarray, y: np.ndarray, border: float | None
) -> np.ndarray:
    """Bilinear look-up of ``tex`` at pixel coordinates (x, y) (pixel centres at integers):
    border pixels repeat outside when ``border`` is None, else that value."""
    n = len(x)
    if n == 0:
        return np.empty(0)
    cols = 1024
    rows = -(-n // cols)
    mx = np.full(rows * cols, -1e4, np.float32)
    my = np.full(rows * cols, -1e4, np.float32)
    mx[:n], my[:n] = x, y
    mode = cv2.BORDER_REPLICATE if border is None else cv2.BORDER_CONSTANT
    out = cv2.remap(
        tex,
        mx.reshape(rows, cols),
        my.reshape(rows, cols),
        cv2.INTER_LINEAR,
        borderMode=mode,
        borderValue=0.0 if border is None else float(border),
    )
    return out.ravel()[:n].astype(np.float64)


class _FlagAlbedo:
    """Albedo of the prism's surface: each face's artwork, looked up at the hit point in
    the face's frame; the bottom is black plastic."""

    def __init__(self, flag: FlagModel):
        self.faces = []
        for f in flag.faces:
            tex, origin = face_texture(flag.layout, f.face_id, flag.side_mm)
            T_face_flag = f.T_flag_face.inverse()
            self.faces.append((f.normal_flag, T_face_flag.R, T_face_flag.t, tex, origin))

    def __call__(self, p_obj: np.ndarray, n_obj: np.ndarray) -> np.ndarray:
        out = np.full(len(p_obj), BODY_ALBEDO)
        for normal, R, t, tex, origin in self.faces:
            on = np.flatnonzero(n_obj @ normal > 0.999)
            if not len(on):
                continue
            q = p_obj[on] @ R[:2].T + t[:2]
            x = (q[:, 0] - origin[0]) * TEXTURE_PX_PER_MM
            y = (q[:, 1] - origin[1]) * TEXTURE_PX_PER_MM
            out[on] = texture_lookup(tex, x, y, None)
        return out


@functools.lru_cache(maxsize=8)
def _prism(side_mm: float, height_mm: float) -> trimesh.Trimesh:
    return prism_mesh(side_mm, height_mm)


@functools.lru_cache(maxsize=1)
def _body() -> trimesh.Trimesh:
    return probe_body_mesh()


def probe_objects(
    flag: FlagModel,
    T_world_flag: RigidTransform,
    *,
    grip: Grip | None = None,
    skin_albedo: float = 0.45,
    realism: FlagRealism = REALISTIC,
    motion: Sequence[RigidTransform] = (),
) -> list[SceneObject]:
    """The probe (flag, body) and the hand holding it, as scene objects.

    Parameters
    ----------
    flag : FlagModel
        Its faces' poses and layout shape the prism and its texture.
    T_world_flag : RigidTransform
        ``dst="world"``, ``src="flag"``: the pose of the ground truth.
    grip : Grip, optional
        The hand; None leaves it out.
    skin_albedo : float
    realism : FlagRealism
        Its gloss and shininess make the lamination.
    motion : sequence of RigidTransform
        Poses of the flag over the exposure (empty: at rest).

    Returns
    -------
    list of SceneObject
        ``flag``, ``probe`` and (with a grip) ``hand``.
    """
    motion = tuple(motion)
    T = T_world_flag
    flag_material = Material(
        albedo_fn=_FlagAlbedo(flag), specular=realism.gloss, shininess=realism.shininess
    )
    objects = [
        SceneObject(_prism(flag.side_mm, flag.height_mm), T, flag_material, "flag", motion),
        SceneObject(
            _body(),
            T,
            Material(albedo=BODY_ALBEDO, specular=0.15, shininess=20.0, refine_edges=False),
            "probe",
            motion,
        ),
    ]
    if grip is not None:
        # the hand's silhouette over the flag is refined (the flag's pixels are)
        skin = Material(albedo=skin_albedo, refine_edges=False)
        objects.append(SceneObject(hand_mesh(grip), T, skin, "hand", motion))
    return objects


@dataclass(frozen=True, eq=False)
class ProbePose:
    """One way a person holds the probe.

    Parameters
    ----------
    T_world_flag : RigidTransform
        The flag's pose (mid-exposure), ``dst="world"``, ``src="flag"``.
    grip : Grip
    skin_albedo : float
    tremor_direction : ndarray of shape (3,)
        Unit direction of the tremor's velocity, world frame.
    tremor_axis : ndarray of shape (3,)
        Unit axis of the tremor's rotation (about the flag's centre), world frame.
    """

    T_world_flag: RigidTransform
    grip: Grip
    skin_albedo: float
    tremor_direction: np.ndarray
    tremor_axis: np.ndarray

    @property
    def p_tip_world(self) -> np.ndarray:
        """The tip, world frame, shape (3,), mm."""
        return self.T_world_flag.apply(P_TIP_FLAG)

    def motion(self, realism: FlagRealism, flag: FlagModel) -> tuple[RigidTransform, ...]:
        """The flag's poses at ``realism.motion_poses`` instants evenly spread over the
        exposure (empty when there is a single one): translation at the tremor's speed,
        rotation about the flag's centre at its angular speed."""
        k = realism.motion_poses
        if k <= 1:
            return ()
        c = self.T_world_flag.apply(np.array([0.0, 0.0, -0.5 * flag.height_mm]))
        out = []
        for tau in ((np.arange(k) + 0.5) / k - 0.5) * realism.exposure_ms * 1e-3:
            dR = Rotation.from_rotvec(
                self.tremor_axis * np.radians(realism.tremor_deg_s) * tau
            ).as_matrix()
            R = dR @ self.T_world_flag.R
            t = (
                c
                + dR @ (self.T_world_flag.t - c)
                + self.tremor_direction * realism.tremor_mm_s * tau
            )
            out.append(RigidTransform(R, t, "world", "flag"))
        return tuple(out)


def random_unit(rng: np.random.Generator) -> np.ndarray:
    """A random unit vector, shape (3,), uniform over directions."""
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def probe_poses(
    sim_rig: SimRig,
    flag: FlagModel,
    n: int,
    *,
    seed: int,
    max_tilt_deg: float = 60.0,
    occluding_grip_fraction: float = 0.35,
    margin_px: float = 20.0,
) -> list[ProbePose]:
    """Poses of a hand-held probe across the working volume.

    The tip is drawn uniformly in the rig's measuring volume
    (:func:`~probescan.sim.volume.measuring_volume`, for the paper rig 240 x 180 x 200 mm
    at 600-800 mm from the baseline), and the flag must be at a working distance too: all
    12 vertices of its prism within the volume's depth range (the paper rig: 600-800 mm
    along the rig's forward axis: no camera sees a point of the flag beyond about 845 mm);
    without that bound a probe tilted away from the rig put the flag, 150 mm above the
    tip, up to 930 mm away. Laterally the flag may leave the volume (it is held above the
    part), but it must lie in both images. The flag's axis (top face up)
    within ``max_tilt_deg`` of the rig's up direction (uniform over that cap of
    directions); any rotation about the axis; the hand's grip with the palm and forearm
    on the far side of the handle from the rig (the operator's arm comes from behind the
    probe) and the thumb towards the rig, reaching over the flag's lower edge in
    ``occluding_grip_fraction`` of the poses. Poses whose
    flag (its 12 prism vertices, ``margin_px`` inside) does not lie in both images are
    drawn again: with the flag 150 mm above the tip, that keeps mostly the lower and
    tilted part of the volume's tips.

    Parameters
    ----------
    sim_rig : SimRig
    flag : FlagModel
    n : int
    seed : int
    max_tilt_deg : float
    occluding_grip_fraction : float
    margin_px : float

    Returns
    -------
    list of ProbePose
    """
    rng = np.random.default_rng(seed)
    volume = measuring_volume(sim_rig)
    half_depth = 0.5 * volume.size_mm[2]
    right, down, forward = rig_axes(sim_rig).T
    up = -down
    prism = prism_mesh(flag.side_mm, flag.height_mm).vertices
    cos_max = np.cos(np.radians(max_tilt_deg))
    poses: list[ProbePose] = []
    for _attempt in range(200 * n + 100):
        if len(poses) == n:
            break
        tip = volume.point_world(rng.uniform(-1.0, 1.0, 3))[0]
        cos_t = rng.uniform(cos_max, 1.0)
        phi = rng.uniform(0, 2 * np.pi)
        sin_t = np.sqrt(1 - cos_t**2)
        z = cos_t * up + sin_t * (np.cos(phi) * right + np.sin(phi) * forward)
        x0 = np.cross(forward, z)
        x0 /= np.linalg.norm(x0)
        psi = rng.uniform(0, 2 * np.pi)
        y0 = np.cross(z, x0)
        x = np.cos(psi) * x0 + np.sin(psi) * y0
        R = np.stack([x, np.cross(z, x), z], axis=1)
        T = RigidTransform(R, tip - R @ P_TIP_FLAG, "world", "flag")
        p_prism = T.apply(prism)
        depth = volume.T_world_volume.inverse().apply(p_prism)[:, 2]
        if np.abs(depth).max() > half_depth:
            continue
        if not inside_both(sim_rig, p_prism, margin_px):
            continue
        if rng.random() < occluding_grip_fraction:
            thumb = rng.uniform(-42.0, -24.0)
        else:
            thumb = rng.uniform(-72.0, -52.0)
        # the arm comes from the operator, on the far side of the probe from the rig
        for _ in range(100):
            azimuth = rng.uniform(0, 360)
            a = np.radians(azimuth)
            if R @ np.array([np.cos(a), np.sin(a), 0.0]) @ forward >= 0.0:
                break
        grip = Grip(float(azimuth), float(thumb), float(rng.uniform(20, 60)))
        poses.append(
            ProbePose(T, grip, float(rng.uniform(*SKIN_ALBEDO)), random_unit(rng), random_unit(rng))
        )
    if len(poses) < n:
        raise ValueError(f"found only {len(poses)} of {n} poses with the flag in both images")
    return poses
