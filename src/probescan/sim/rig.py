"""The virtual rig's hardware: two machine-vision cameras and a DLP projector.

Every number here is a configuration default with its source in docs/simulator.md. The
rig is built from frozen configs by :func:`build_rig`; :func:`paper_rig` gives the rig of
the paper (two monochrome CCD cameras of 1600x1200 pixels with 16 mm lenses, a
1024x768 DLP projector between them) with keyword overrides.

Frames: ``world`` is the left camera's frame (``cam_left``), as in
:class:`~probescan.camera.model.StereoRig`. The rig's own layout is set up in a
``rig`` frame centred on the baseline (x along the baseline towards the right camera,
z towards the point where the optical axes meet) and then re-expressed in ``world``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.camera.model import Camera, StereoRig
from probescan.geometry.transform import RigidTransform

# Gaussian approximation of the Airy pattern: sigma = 0.42 * lambda * N (per axis).
_AIRY_SIGMA_FACTOR = 0.42


@dataclass(frozen=True)
class SensorConfig:
    """The image sensor and its read-out.

    Parameters
    ----------
    full_well_e : float
        Electrons a pixel holds before it saturates.
    read_noise_e : float
        Temporal dark (read) noise, electrons rms.
    bit_depth : int
        8 (returned as uint8) or 12 (returned as uint16).
    gain_dn_per_e : float or None
        Conversion gain, DN per electron; None maps the full well to the largest DN.
    black_level_e : float
        Offset added before the ADC, in electron equivalents (so that dark noise is not
        clipped at zero), independent of the bit depth.
    exposure_e : float
        Electrons collected from a Lambertian surface of albedo 1 under unit irradiance
        (the exposure time and lens aperture folded into one number).
    vignetting : bool
        Apply the natural cos^4 fall-off of irradiance towards the image corners.
    """

    full_well_e: float = 9500.0
    read_noise_e: float = 10.0
    bit_depth: int = 8
    gain_dn_per_e: float | None = None
    black_level_e: float = 100.0
    exposure_e: float = 8000.0
    vignetting: bool = True

    def __post_init__(self) -> None:
        if self.bit_depth not in (8, 12):
            raise ValueError(f"bit depth must be 8 or 12, got {self.bit_depth}")
        if not (self.full_well_e > 0 and self.read_noise_e >= 0 and self.exposure_e >= 0):
            raise ValueError(f"sensor figures must be positive: {self}")

    @property
    def max_dn(self) -> int:
        return (1 << self.bit_depth) - 1

    @property
    def gain(self) -> float:
        """DN per electron."""
        if self.gain_dn_per_e is not None:
            return float(self.gain_dn_per_e)
        return self.max_dn / self.full_well_e


@dataclass(frozen=True)
class OpticsConfig:
    """The lens: focal length, aperture, focus and blur.

    Parameters
    ----------
    focal_mm : float
        Focal length, mm.
    f_number : float
        Working aperture N; the entrance pupil is ``focal_mm / f_number`` wide.
    focus_distance_mm : float
        Object distance in sharp focus, mm (along the optical axis).
    wavelength_nm : float
        Wavelength used for the diffraction blur (green, for a monochrome sensor).
    aberration_sigma_um : float
        Residual lens blur (aberrations, sensor cover glass), Gaussian sigma on the
        sensor, micrometres; combined with diffraction into the PSF.
    """

    focal_mm: float = 16.0
    f_number: float = 8.0
    focus_distance_mm: float = 700.0
    wavelength_nm: float = 550.0
    aberration_sigma_um: float = 2.0

    def __post_init__(self) -> None:
        if not (self.focal_mm > 0 and self.f_number > 0):
            raise ValueError(f"focal length and f-number must be positive: {self}")
        if not self.focus_distance_mm > self.focal_mm:
            raise ValueError("the focus distance must exceed the focal length")


@dataclass(frozen=True)
class CameraConfig:
    """One camera: sensor geometry, lens and the deviations of a real unit.

    Parameters
    ----------
    width_px, height_px : int
        Image size, pixels.
    pixel_um : float
        Pixel pitch, micrometres (square pixels).
    principal_offset_px : tuple of float
        Principal point minus the image centre ``((w - 1) / 2, (h - 1) / 2)``, pixels.
    dist : tuple of float
        OpenCV distortion ``k1 k2 p1 p2 k3``.
    optics : OpticsConfig
    sensor : SensorConfig
    """

    width_px: int = 1600
    height_px: int = 1200
    pixel_um: float = 4.4
    principal_offset_px: tuple[float, float] = (0.0, 0.0)
    dist: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    optics: OpticsConfig = field(default_factory=OpticsConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)

    @property
    def focal_px(self) -> float:
        return self.optics.focal_mm / (self.pixel_um * 1e-3)

    def camera(self) -> Camera:
        """The true pinhole + distortion model of this camera."""
        cx = (self.width_px - 1) / 2 + self.principal_offset_px[0]
        cy = (self.height_px - 1) / 2 + self.principal_offset_px[1]
        f = self.focal_px
        K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
        return Camera(K, np.array(self.dist, dtype=np.float64), (self.width_px, self.height_px))

    def binned(self, factor: float) -> CameraConfig:
        """The same field of view with ``factor`` times fewer pixels per side (bigger pixels).

        For small, fast test renders: the focal length in pixels, the principal offset and
        the image size shrink by ``factor``; distortion (in normalised coordinates) and the
        optics stay; the blur in pixels shrinks with the bigger pixels.
        """
        w = round(self.width_px / factor)
        h = round(self.height_px / factor)
        return dataclasses.replace(
            self,
            width_px=w,
            height_px=h,
            pixel_um=self.pixel_um * self.width_px / w,
            principal_offset_px=tuple(o / factor for o in self.principal_offset_px),
        )


@dataclass(frozen=True)
class ProjectorConfig:
    """A DLP projector modelled as an inverse pinhole camera.

    Parameters
    ----------
    width_px, height_px : int
        DMD resolution.
    pixel_um : float
        DMD micromirror pitch, micrometres (sets the lens focal length in mm).
    throw_ratio : float
        Throw distance / projected image width; sets the focal length in pixels
        (``width_px * throw_ratio``).
    principal_offset_px : tuple of float
        Principal point minus the DMD centre, pixels (0: on-axis projection).
    gamma : float
        Output intensity = input ** gamma (input in [0, 1]).
    contrast_ratio : float
        Full-on / full-off (the light a black pixel still emits).
    irradiance : float
        Irradiance of a full-white pixel on a surface facing the projector at
        ``focus_distance_mm``, in the scene's irradiance unit (the ambient light's unit).
    f_number : float
        Projector lens aperture (sets the defocus blur off the focus distance).
    focus_distance_mm : float
        Distance of sharp focus, mm.
    blur_sigma_px : float
        In-focus lens blur, Gaussian sigma in DMD pixels.
    """

    width_px: int = 1024
    height_px: int = 768
    pixel_um: float = 10.8
    throw_ratio: float = 2.0
    principal_offset_px: tuple[float, float] = (0.0, 0.0)
    gamma: float = 2.2
    contrast_ratio: float = 2000.0
    irradiance: float = 1.0
    f_number: float = 2.5
    focus_distance_mm: float = 700.0
    blur_sigma_px: float = 0.5

    @property
    def focal_px(self) -> float:
        return self.width_px * self.throw_ratio

    @property
    def focal_mm(self) -> float:
        return self.focal_px * self.pixel_um * 1e-3

    def camera(self) -> Camera:
        """The projector's pinhole model (no distortion)."""
        cx = (self.width_px - 1) / 2 + self.principal_offset_px[0]
        cy = (self.height_px - 1) / 2 + self.principal_offset_px[1]
        f = self.focal_px
        K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
        return Camera(K, np.zeros(5), (self.width_px, self.height_px))


@dataclass(frozen=True)
class RigConfig:
    """Layout of the whole rig.

    Parameters
    ----------
    left, right : CameraConfig
    projector : ProjectorConfig
    baseline_mm : float
        Distance between the two camera centres.
    convergence_mm : float
        Distance from the baseline's midpoint to the point where the optical axes meet.
    right_misalignment_rotvec : tuple of float
        Extra rotation of the right camera (rad, rotation vector in its own frame): a real
        bracket is never perfectly symmetric.
    projector_position_mm : tuple of float
        Projector centre in the ``rig`` frame (origin at the baseline midpoint, x towards
        the right camera, y down, z forward); it is aimed at the convergence point.
    """

    left: CameraConfig
    right: CameraConfig
    projector: ProjectorConfig = field(default_factory=ProjectorConfig)
    baseline_mm: float = 300.0
    convergence_mm: float = 700.0
    right_misalignment_rotvec: tuple[float, float, float] = (0.004, 0.0, 0.003)
    projector_position_mm: tuple[float, float, float] = (0.0, -50.0, 0.0)


@dataclass(frozen=True, eq=False)
class SimCamera:
    """One simulated camera: its true model, pose and physical parameters.

    Parameters
    ----------
    name : str
        ``"left"`` or ``"right"``.
    camera : Camera
        The true intrinsics and distortion.
    T_world_cam : RigidTransform
        Pose, ``dst="world"``, ``src="cam_left"`` or ``"cam_right"``.
    config : CameraConfig
    """

    name: str
    camera: Camera
    T_world_cam: RigidTransform
    config: CameraConfig

    @property
    def psf_sigma_px(self) -> float:
        """In-focus blur: diffraction (Airy as a Gaussian) and aberrations, sigma in pixels."""
        o = self.config.optics
        diffraction_um = _AIRY_SIGMA_FACTOR * o.wavelength_nm * 1e-3 * o.f_number
        return float(np.hypot(diffraction_um, o.aberration_sigma_um) / self.config.pixel_um)

    def coc_px(self, depth_mm: np.ndarray) -> np.ndarray:
        """Thin-lens circle of confusion (diameter, pixels) of points at ``depth_mm``."""
        return _coc(
            depth_mm,
            self.config.optics.focal_mm,
            self.config.optics.f_number,
            self.config.optics.focus_distance_mm,
            self.config.pixel_um,
        )


@dataclass(frozen=True, eq=False)
class SimProjector:
    """The simulated projector.

    Parameters
    ----------
    camera : Camera
        Its pinhole model: the DMD pixel (x, y) lights the ray ``camera.unproject``.
    T_world_proj : RigidTransform
        Pose, ``dst="world"``, ``src="proj"``.
    config : ProjectorConfig
    """

    camera: Camera
    T_world_proj: RigidTransform
    config: ProjectorConfig

    def coc_px(self, depth_mm: np.ndarray) -> np.ndarray:
        """Defocus circle of confusion (diameter, DMD pixels) at ``depth_mm`` from the lens."""
        c = self.config
        return _coc(depth_mm, c.focal_mm, c.f_number, c.focus_distance_mm, c.pixel_um)


@dataclass(frozen=True, eq=False)
class SimRig:
    """The virtual rig: true stereo model plus everything the renderer needs.

    Parameters
    ----------
    stereo : StereoRig
        The true calibration (world = left camera frame).
    left, right : SimCamera
    projector : SimProjector
    config : RigConfig
    """

    stereo: StereoRig
    left: SimCamera
    right: SimCamera
    projector: SimProjector
    config: RigConfig

    @property
    def cameras(self) -> tuple[SimCamera, SimCamera]:
        return (self.left, self.right)

    @property
    def T_world_proj(self) -> RigidTransform:
        return self.projector.T_world_proj

    @property
    def rig_centre_world(self) -> np.ndarray:
        """Midpoint of the baseline, world frame, mm."""
        return 0.5 * (self.left.T_world_cam.t + self.right.T_world_cam.t)

    @property
    def convergence_point_world(self) -> np.ndarray:
        """Where the two optical axes meet (in the symmetric layout), world frame, mm."""
        return self._T_world_rig.apply(np.array([0.0, 0.0, self.config.convergence_mm]))

    @property
    def _T_world_rig(self) -> RigidTransform:
        return _rig_frames(self.config)[0]


def rig_axes(sim_rig: SimRig) -> np.ndarray:
    """The rig's axes in the world: (3, 3) rotation ``R_world_rig`` whose columns are
    right (x, along the baseline towards the right camera), down (y = z x x) and forward
    (z, from the baseline's midpoint to the convergence point)."""
    x = sim_rig.right.T_world_cam.t - sim_rig.left.T_world_cam.t
    z = sim_rig.convergence_point_world - sim_rig.rig_centre_world
    z = z / np.linalg.norm(z)
    x = x - (x @ z) * z
    x = x / np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def inside_both(
    sim_rig: SimRig, p_world: np.ndarray, margin_px: float, *, min_depth_mm: float = 0.0
) -> bool:
    """Whether both cameras see every point (M, 3) of ``p_world`` (mm) deeper than
    ``min_depth_mm`` and at least ``margin_px`` inside the image."""
    for cam in sim_rig.cameras:
        p_cam = cam.T_world_cam.inverse().apply(p_world)
        if np.any(p_cam[:, 2] <= min_depth_mm):
            return False
        q = cam.camera.project(p_cam)
        w, h = cam.camera.image_size
        if not (
            np.all(np.isfinite(q))
            and q[:, 0].min() >= margin_px
            and q[:, 1].min() >= margin_px
            and q[:, 0].max() <= w - 1 - margin_px
            and q[:, 1].max() <= h - 1 - margin_px
        ):
            return False
    return True


def _coc(depth_mm, focal_mm, f_number, focus_mm, pixel_um) -> np.ndarray:
    d = np.asarray(depth_mm, dtype=np.float64)
    aperture_mm = focal_mm / f_number
    with np.errstate(divide="ignore", invalid="ignore"):
        c_mm = aperture_mm * focal_mm * np.abs(d - focus_mm) / (d * (focus_mm - focal_mm))
    return c_mm / (pixel_um * 1e-3)


def _rot_y(angle_rad: float) -> np.ndarray:
    return Rotation.from_rotvec([0.0, angle_rad, 0.0]).as_matrix()


def _look_at(position: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rotation of a camera frame (x right, y down, z forward) at ``position`` facing ``target``,
    with its x axis kept in the rig's x-z plane."""
    z = target - position
    z = z / np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _rig_frames(config: RigConfig) -> tuple[RigidTransform, RigidTransform, RigidTransform]:
    """``T_world_rig``, ``T_rig_right`` and ``T_rig_proj`` of the symmetric toed-in layout."""
    half = 0.5 * config.baseline_mm
    toe = np.arctan2(half, config.convergence_mm)
    T_rig_left = RigidTransform(_rot_y(toe), [-half, 0.0, 0.0], "rig", "cam_left")
    R_right = _rot_y(-toe) @ Rotation.from_rotvec(config.right_misalignment_rotvec).as_matrix()
    T_rig_right = RigidTransform(R_right, [half, 0.0, 0.0], "rig", "cam_right")
    p_proj = np.array(config.projector_position_mm, dtype=np.float64)
    R_proj = _look_at(p_proj, np.array([0.0, 0.0, config.convergence_mm]))
    T_rig_proj = RigidTransform(R_proj, p_proj, "rig", "proj")
    T_world_rig = T_rig_left.inverse().relabel("world", "rig")
    return T_world_rig, T_rig_right, T_rig_proj


def build_rig(config: RigConfig) -> SimRig:
    """Assemble the :class:`SimRig` of a configuration."""
    T_world_rig, T_rig_right, T_rig_proj = _rig_frames(config)
    T_world_left = RigidTransform.identity("world", "cam_left")
    T_world_right = T_world_rig @ T_rig_right
    T_right_left = T_world_right.inverse() @ T_world_left
    left = SimCamera("left", config.left.camera(), T_world_left, config.left)
    right = SimCamera("right", config.right.camera(), T_world_right, config.right)
    projector = SimProjector(config.projector.camera(), T_world_rig @ T_rig_proj, config.projector)
    stereo = StereoRig(left.camera, right.camera, T_right_left)
    return SimRig(stereo, left, right, projector, config)


PAPER_LEFT = CameraConfig(
    principal_offset_px=(4.1, -2.7),
    dist=(-0.080, 0.100, 2.0e-4, -1.5e-4, 0.0),
)
"""Left camera of :func:`paper_rig`: ICX274-class 1600x1200 CCD, 4.4 um, 16 mm lens."""

PAPER_RIGHT = CameraConfig(
    principal_offset_px=(-3.3, 3.8),
    dist=(-0.085, 0.120, -1.0e-4, 2.5e-4, 0.0),
    optics=OpticsConfig(focal_mm=16.05),
)
"""Right camera of :func:`paper_rig`: same model, a different unit of the same lens."""


def paper_rig(
    *,
    left: CameraConfig = PAPER_LEFT,
    right: CameraConfig = PAPER_RIGHT,
    projector: ProjectorConfig | None = None,
    binning: float = 1.0,
    **layout,
) -> SimRig:
    """The paper's scanner: two 1600x1200 CCD cameras with 16 mm lenses and a DLP projector.

    Parameters
    ----------
    left, right : CameraConfig
        Camera configs (defaults :data:`PAPER_LEFT`, :data:`PAPER_RIGHT`); override any
        field with ``dataclasses.replace(PAPER_LEFT, ...)``.
    projector : ProjectorConfig, optional
        Default :class:`ProjectorConfig` (1024x768, throw ratio 2.0: a 350 mm wide image
        at 700 mm, just wider than the cameras' 308 mm field there).
    binning : float
        Shrink both cameras' pixel counts by this factor with the same field of view
        (:meth:`CameraConfig.binned`), for small and fast renders; 1 is the real rig.
    **layout
        Any other :class:`RigConfig` field: ``baseline_mm`` (300), ``convergence_mm``
        (700), ``right_misalignment_rotvec``, ``projector_position_mm``.

    Returns
    -------
    SimRig
    """
    if binning != 1.0:
        left, right = left.binned(binning), right.binned(binning)
    config = RigConfig(left=left, right=right, projector=projector or ProjectorConfig(), **layout)
    return build_rig(config)
