"""The probe's flag in the virtual rig: a textured, glossy prism on a hand-held probe, in a
cluttered room, rendered by both cameras with the truth of every chessboard corner.

The seven faces carry their printed artwork (:func:`probescan.flag.artwork.face_artwork`,
rasterised at :data:`TEXTURE_PX_PER_MM`), so what is rendered is what is printed; the
prism's geometry is the flag model's own (``FlagModel.side_mm``, ``height_mm``, each face's
``T_flag_face``). The faces are laminated: a Blinn-Phong lobe of the room lamp that can wash
out a patch. The hand (:mod:`probescan.sim.probe_geometry`) hides parts of the flag in some
poses; the hand trembles during the exposure (motion blur from time-sampled poses); the
lens defocuses with depth; the sensor adds its noise.

Rendering a pose costs only the pixels around the probe: the room (clutter and light) of a
:class:`FlagRoom` is rendered once without noise; each pose renders the probe and hand
alone in the window around them (:func:`~probescan.sim.render.render_signal`), a sample
that misses them seeing the room's radiance and depth at its pixel (the backplate), and
the sensor is read out over the whole frame. What the probe does to the room (its shadow,
light it reflects) is left out: the room lies 0.4 m and more behind the probe, where the
lamp's shadow of it falls well away from it.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from probescan.flag.artwork import face_artwork, rasterize
from probescan.flag.codes import FACE_IDS, face_code
from probescan.flag.layout import FaceLayout
from probescan.flag.model import FlagModel
from probescan.flag.records import FaceDetection
from probescan.geometry.transform import RigidTransform
from probescan.sim.materials import Lamp, Lighting, Material, SceneObject
from probescan.sim.probe_geometry import (
    P_TIP_FLAG,
    SKIN_ALBEDO,
    Grip,
    hand_mesh,
    prism_mesh,
    probe_body_mesh,
)
from probescan.sim.rays import camera_ray_maps
from probescan.sim.render import SignalWindow, render_signal, visible_points
from probescan.sim.rig import SimRig, inside_both, rig_axes
from probescan.sim.scene import INK_ALBEDO, PAPER_ALBEDO, _quad, clutter_objects
from probescan.sim.sensor import sensor_readout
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
def _face_texture(
    layout: FaceLayout, face_id: int, side_mm: float
) -> tuple[np.ndarray, np.ndarray]:
    image, origin = rasterize(
        face_artwork(layout, face_id, side_mm), TEXTURE_PX_PER_MM, supersample=2
    )
    albedo = (INK_ALBEDO + (PAPER_ALBEDO - INK_ALBEDO) * image).astype(np.float32)
    albedo.setflags(write=False)
    return albedo, origin


def _lookup(tex: np.ndarray, x: np.ndarray, y: np.ndarray, border: float | None) -> np.ndarray:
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
            tex, origin = _face_texture(flag.layout, f.face_id, flag.side_mm)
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
            out[on] = _lookup(tex, x, y, None)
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


# --------------------------------------------------------------------------- poses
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


def _unit(rng: np.random.Generator) -> np.ndarray:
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
        poses.append(ProbePose(T, grip, float(rng.uniform(*SKIN_ALBEDO)), _unit(rng), _unit(rng)))
    if len(poses) < n:
        raise ValueError(f"found only {len(poses)} of {n} poses with the flag in both images")
    return poses


# ---------------------------------------------------------------------------- room
class _TextureAlbedo:
    """A raster printed on the z = 0 plane of an object frame, x right, y down from
    ``origin_mm`` (white around it)."""

    def __init__(self, albedo: np.ndarray, origin_mm: np.ndarray, px_per_mm: float):
        self.albedo = albedo
        self.origin = origin_mm
        self.scale = px_per_mm

    def __call__(self, p_obj: np.ndarray, n_obj: np.ndarray) -> np.ndarray:
        x = (p_obj[:, 0] - self.origin[0]) * self.scale
        y = (p_obj[:, 1] - self.origin[1]) * self.scale
        return _lookup(self.albedo, x, y, PAPER_ALBEDO)


def decoy_textures(
    flag: FlagModel, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Prints made to fool a flag detector, each (albedo raster, origin mm) at
    :data:`TEXTURE_PX_PER_MM`: faces of the flag's own artwork whose numbering bar has one
    or two cells flipped (a bar no face carries: its nearest code word is 1 or 2 cells
    away), and a bare chessboard of the flag's squares without finder markers."""
    layout = flag.layout
    out = []
    for _ in range(3):
        face_id = int(rng.choice(FACE_IDS[:-1]))
        tex, origin = _face_texture(layout, face_id, flag.side_mm)
        tex = tex.copy()
        flips = rng.choice(layout.bar_cells, size=int(rng.integers(1, 3)), replace=False)
        code = face_code(face_id)
        for k in flips:
            bx0, by0, bx1, by1 = layout.bar_cells_mm()[k]
            c0, c1 = (np.array([bx0, bx1]) - origin[0]) * TEXTURE_PX_PER_MM + 0.5
            r0, r1 = (np.array([by0, by1]) - origin[1]) * TEXTURE_PX_PER_MM + 0.5
            tex[int(r0) : int(r1), int(c0) : int(c1)] = PAPER_ALBEDO if code[k] else INK_ALBEDO
        out.append((tex, origin))
    # a bare chessboard of the flag's square size
    n_sq = int(rng.integers(5, 9))
    s = layout.square_mm
    size = int(np.ceil((n_sq + 2) * s * TEXTURE_PX_PER_MM))
    yy, xx = (np.mgrid[0:size, 0:size] + 0.5) / TEXTURE_PX_PER_MM
    i, j = np.floor(xx / s).astype(int) - 1, np.floor(yy / s).astype(int) - 1
    on = (i >= 0) & (i < n_sq) & (j >= 0) & (j < n_sq) & ((i + j) % 2 == 0)
    out.append((np.where(on, INK_ALBEDO, PAPER_ALBEDO).astype(np.float32), np.array([0.0, 0.0])))
    return out


def _decoy_objects(sim_rig: SimRig, flag: FlagModel, rng: np.random.Generator) -> list[SceneObject]:
    """The decoys on small cards 850-980 mm from the rig, facing it within 35 deg."""
    right, down, forward = rig_axes(sim_rig).T
    objects = []
    for k, (tex, origin) in enumerate(decoy_textures(flag, rng)):
        h, w = tex.shape
        dist = rng.uniform(850.0, 980.0)
        half = 0.4 * dist * np.array([308.0 / 700.0, 231.0 / 700.0])
        centre = (
            sim_rig.rig_centre_world
            + dist * forward
            + rng.uniform(-1, 1) * half[0] * right
            + rng.uniform(-1, 1) * half[1] * down
        )
        turn = Rotation.from_rotvec(_unit(rng) * np.radians(rng.uniform(0, 35))).as_matrix()
        spin = Rotation.from_rotvec(forward * rng.uniform(0, 2 * np.pi)).as_matrix()
        R = turn @ spin @ np.stack([right, down, forward], axis=1)
        size = np.array([w, h]) / TEXTURE_PX_PER_MM
        T = RigidTransform(R, centre - R[:, :2] @ (origin + 0.5 * size), "world", f"decoy{k}")
        mesh = _quad(origin[0] - 3, origin[0] + size[0] + 3, origin[1] - 3, origin[1] + size[1] + 3)
        mat = Material(albedo_fn=_TextureAlbedo(tex, origin, TEXTURE_PX_PER_MM))
        objects.append(SceneObject(mesh, T, mat, f"decoy{k}"))
    return objects


@dataclass(frozen=True, eq=False)
class FlagRoom:
    """The room around the probe: clutter, decoys, light, and its noise-free image.

    Parameters
    ----------
    objects : tuple of SceneObject
    lighting : Lighting
    plates : tuple of SignalWindow
        The empty room's noise-free render (whole image) by the left and right camera.
    seed : int
    """

    objects: tuple[SceneObject, ...]
    lighting: Lighting
    plates: tuple[SignalWindow, SignalWindow]
    seed: int


def flag_lighting(sim_rig: SimRig, rng: np.random.Generator) -> Lighting:
    """Uneven room light: diffuse fill and one lamp above and beside the rig, drawn at
    random (left or right, 0.3-0.6 m up, 0-0.3 m forward), that makes highlights on glossy
    surfaces; its irradiance at the working distance 0.7-1.1 (under the full well on a
    facing white face; a highlight may clip)."""
    right, down, forward = rig_axes(sim_rig).T
    scale = sim_rig.config.convergence_mm / 700.0
    offset = np.array(
        [rng.choice([-1, 1]) * rng.uniform(150, 400), -rng.uniform(300, 600), rng.uniform(0, 300)]
    )
    position = sim_rig.rig_centre_world + scale * offset @ np.stack([right, down, forward])
    lamp = Lamp(
        position,
        sim_rig.convergence_point_world,
        float(rng.uniform(0.7, 1.1)),
        float(rng.uniform(0.5, 2.0)),
        True,
        specular=True,
    )
    return Lighting(ambient=float(rng.uniform(0.12, 0.25)), lamps=(lamp,))


def flag_room(
    sim_rig: SimRig,
    flag: FlagModel,
    seed: int,
    *,
    realism: FlagRealism = REALISTIC,
    decoys: bool = True,
    clutter: bool = True,
) -> FlagRoom:
    """A room for flag views: :func:`~probescan.sim.scene.clutter_objects` (wall with
    printed text, posters, checkerboards and a QR-like symbol; bench; tools), decoy cards
    nearer the probe (:func:`decoy_textures`), :func:`flag_lighting`; rendered once,
    noise-free, by both cameras.

    ``clutter=False`` (and ``decoys=False``) gives an empty dark room (the lighting's
    background radiance), for cheap tests."""
    rng = np.random.default_rng(seed)
    objects = clutter_objects(sim_rig, seed) if clutter else []
    if decoys:
        objects += _decoy_objects(sim_rig, flag, rng)
    lighting = flag_lighting(sim_rig, rng)
    if not objects:
        plates = []
        for cam in sim_rig.cameras:
            w, h = cam.camera.image_size
            radiance = np.full((h, w), lighting.background, np.float32)
            signal = radiance * cam.config.sensor.exposure_e
            if cam.config.sensor.vignetting:
                signal = signal * camera_ray_maps(cam.camera)[2]
            nothing = np.full((h, w), np.nan, np.float32)
            plates.append(
                SignalWindow(signal, nothing, np.zeros((h, w), np.float32), (0, 0, w, h), radiance)
            )
        return FlagRoom((), lighting, tuple(plates), seed)
    plates = tuple(
        render_signal(
            sim_rig,
            which,
            objects,
            lighting,
            samples_per_side=realism.samples_per_side,
            refine_samples_per_side=realism.refine_samples_per_side,
        )
        for which in ("left", "right")
    )
    return FlagRoom(tuple(objects), lighting, plates, seed)


# --------------------------------------------------------------------------- views
@dataclass(frozen=True, eq=False)
class FlagView:
    """A stereo capture of the probe, with its truth.

    Parameters
    ----------
    left, right : ndarray of shape (H, W), uint8
        The images.
    pose : ProbePose
    face_ids : tuple of int
        The faces, in the order of the arrays below (1 to 7).
    grid_ij : ndarray of shape (M, 2), int
        Grid index of each corner (the flag model's order).
    p_world : ndarray of shape (7, M, 3), mm
        True corners (mid-exposure pose).
    q_px : ndarray of shape (2, 7, M, 2), pixels
        Their true image points in the left (0) and right (1) camera, through the exact
        lens model.
    visible : ndarray of shape (2, 7, M), bool
        Inside the image and not hidden (by the prism itself, the probe or the hand), by
        a ray cast to each corner.
    windows : tuple of (int, int, int, int)
        The re-rendered window around the probe in each camera.
    """

    left: np.ndarray
    right: np.ndarray
    pose: ProbePose
    face_ids: tuple[int, ...]
    grid_ij: np.ndarray
    p_world: np.ndarray
    q_px: np.ndarray
    visible: np.ndarray
    windows: tuple[tuple[int, int, int, int], ...] = field(default=())

    @property
    def T_world_flag(self) -> RigidTransform:
        return self.pose.T_world_flag

    def image(self, which: int) -> np.ndarray:
        return self.left if which == 0 else self.right


def _window(sim_rig: SimRig, which: int, p_world: np.ndarray, pad_px: int = 8):
    cam = sim_rig.cameras[which]
    p_cam = cam.T_world_cam.inverse().apply(p_world)
    p_cam = p_cam[p_cam[:, 2] > 1.0]
    q = cam.camera.project(p_cam)
    q = q[np.all(np.isfinite(q), axis=1)]
    w, h = cam.camera.image_size
    lo = np.clip(np.floor(q.min(axis=0)) - pad_px, 0, [w - 1, h - 1]).astype(int)
    hi = np.clip(np.ceil(q.max(axis=0)) + pad_px + 1, 1, [w, h]).astype(int)
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def flag_truth(
    sim_rig: SimRig,
    flag: FlagModel,
    T_world_flag: RigidTransform,
    occluders: Sequence[SceneObject],
    fixed_occluders: Sequence[SceneObject] = (),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True corners of every face: world points (7, M, 3), pixels (2, 7, M, 2) and
    visibility (2, 7, M) by ray casting against ``occluders`` (which should hold the flag
    itself) and ``fixed_occluders``, objects that stand still from call to call (a part
    probed again and again): a corner is seen when neither hides it, and the fixed ones'
    ray-casting scene is built once (:func:`~probescan.sim.render.visible_points` keeps it)."""
    p_world = np.stack([T_world_flag.apply(f.p_flag) for f in flag.faces])
    flat = p_world.reshape(-1, 3)
    q, vis = [], []
    for cam in sim_rig.cameras:
        q.append(cam.camera.project(cam.T_world_cam.inverse().apply(flat)).reshape(7, -1, 2))
        seen = visible_points(sim_rig, cam.name, occluders, flat)
        if fixed_occluders:
            seen &= visible_points(sim_rig, cam.name, fixed_occluders, flat)
        vis.append(seen.reshape(7, -1))
    return p_world, np.stack(q), np.stack(vis)


def _posed_probe(
    flag: FlagModel, pose: ProbePose, realism: FlagRealism, hand: bool
) -> list[SceneObject]:
    grip = pose.grip if (hand and realism.hand) else None
    return probe_objects(
        flag,
        pose.T_world_flag,
        grip=grip,
        skin_albedo=pose.skin_albedo,
        realism=realism,
        motion=pose.motion(realism, flag),
    )


def _render_over_room(
    sim_rig: SimRig,
    probe: Sequence[SceneObject],
    near: Sequence[SceneObject],
    room: FlagRoom,
    *,
    seed: int,
    realism: FlagRealism,
    threads: bool,
) -> tuple[list[np.ndarray], list[tuple[int, int, int, int]]]:
    """Both cameras' images: the window around ``probe`` rendered again with ``probe`` and
    ``near`` over the room's noise-free render, the sensor read out over the whole frame."""
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
    p_all = np.concatenate(
        [T.apply(o.mesh.vertices) for o in probe for T in (o.motion or (o.T_world_obj,))]
    )

    def one(which: int) -> tuple[np.ndarray, tuple[int, int, int, int]]:
        cam = sim_rig.cameras[which]
        sig = render_signal(
            sim_rig,
            cam.name,
            [*probe, *near],
            room.lighting,
            window=_window(sim_rig, which, p_all),
            samples_per_side=realism.samples_per_side,
            refine_samples_per_side=realism.refine_samples_per_side,
            backplate=room.plates[which],
        )
        signal = room.plates[which].signal_e.copy()
        x0, y0, x1, y1 = sig.window
        signal[y0:y1, x0:x1] = sig.signal_e
        image = sensor_readout(
            cam.config.sensor, signal, rng=rngs[which], noise_scale=realism.noise_scale
        )
        return image, sig.window

    if threads:
        with ThreadPoolExecutor(max_workers=2) as pool:
            results = list(pool.map(one, (0, 1)))
    else:
        results = [one(0), one(1)]
    return [r[0] for r in results], [r[1] for r in results]


def render_probe_images(
    sim_rig: SimRig,
    flag: FlagModel,
    pose: ProbePose,
    room: FlagRoom,
    *,
    seed: int,
    realism: FlagRealism = REALISTIC,
    near: Sequence[SceneObject] = (),
    hand: bool = True,
    threads: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Both cameras' images of the probe held in ``pose`` in ``room``, without the truth.

    Parameters
    ----------
    sim_rig, flag, pose, room, seed, realism, threads
        As :func:`render_flag_view`.
    near : sequence of SceneObject
        Objects of the room that may hide or shade the probe (the part it touches), traced
        with the probe in its window.
    hand : bool
        Hold the probe in the hand (False: clamped, as in a tip calibration).

    Returns
    -------
    (ndarray, ndarray)
        Left and right images (H, W), the sensor's dtype.
    """
    probe = _posed_probe(flag, pose, realism, hand)
    images, _ = _render_over_room(
        sim_rig, probe, near, room, seed=seed, realism=realism, threads=threads
    )
    return images[0], images[1]


def render_flag_view(
    sim_rig: SimRig,
    flag: FlagModel,
    pose: ProbePose,
    room: FlagRoom,
    *,
    seed: int,
    realism: FlagRealism = REALISTIC,
    threads: bool = True,
) -> FlagView:
    """Render the probe held in ``pose`` in ``room`` by both cameras, with the truth.

    Parameters
    ----------
    sim_rig : SimRig
    flag : FlagModel
    pose : ProbePose
    room : FlagRoom
        Its noise-free image is the background; the window around the probe and hand is
        rendered again with them.
    seed : int
        Sensor noise.
    realism : FlagRealism
    threads : bool
        Render the two cameras in two threads (the result does not depend on it).

    Returns
    -------
    FlagView
    """
    probe = _posed_probe(flag, pose, realism, hand=True)
    images, windows = _render_over_room(
        sim_rig, probe, (), room, seed=seed, realism=realism, threads=threads
    )
    occluders = [SceneObject(o.mesh, o.T_world_obj, o.material, o.name) for o in probe]
    p_world, q_px, visible = flag_truth(sim_rig, flag, pose.T_world_flag, occluders)
    return FlagView(
        images[0],
        images[1],
        pose,
        tuple(f.face_id for f in flag.faces),
        flag.faces[0].grid_ij,
        p_world,
        q_px,
        visible,
        tuple(windows),
    )


def render_room_view(
    sim_rig: SimRig, room: FlagRoom, *, seed: int, noise_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """The room without the probe (left, right images): frames where no flag may be
    found."""
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
    left, right = (
        sensor_readout(
            cam.config.sensor, room.plates[k].signal_e, rng=rngs[k], noise_scale=noise_scale
        )
        for k, cam in enumerate(sim_rig.cameras)
    )
    return left, right


def truth_detections(
    view: FlagView,
    which: int,
    *,
    noise_px: float = 0.0,
    rng: np.random.Generator | None = None,
    min_corners: int = 6,
    faces: Sequence[int] | None = None,
) -> list[FaceDetection]:
    """Detections made from the truth: each face's visible corners (plus Gaussian noise of
    ``noise_px`` per coordinate), accepted when at least ``min_corners`` are visible.

    A stand-in for the detector when testing the tracker, and the reference of a perfect
    detector in the benchmark.

    Parameters
    ----------
    view : FlagView
    which : int
        0 left, 1 right.
    noise_px : float
    rng : numpy.random.Generator, optional
        Needed when ``noise_px`` > 0.
    min_corners : int
    faces : sequence of int, optional
        Only these face ids.

    Returns
    -------
    list of FaceDetection
    """
    out = []
    for k, face_id in enumerate(view.face_ids):
        if faces is not None and face_id not in faces:
            continue
        vis = view.visible[which, k]
        if np.count_nonzero(vis) < min_corners:
            continue
        q = view.q_px[which, k, vis].copy()
        if noise_px > 0:
            q += rng.normal(0.0, noise_px, q.shape)
        out.append(
            FaceDetection(
                face_id=face_id,
                q_px=q,
                grid_ij=view.grid_ij[vis].copy(),
                quality=1.0,
                accepted=True,
                reason="",
                homography_rms_px=float(noise_px),
                finder_px=np.full((3, 2), np.nan),
            )
        )
    return out
