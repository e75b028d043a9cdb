"""The room the probe is rendered in: clutter, cards printed to fool a flag detector, uneven
light, and the empty room's noise-free image by both cameras (the backplate of every probe
render, :mod:`probescan.sim.flag`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.flag.codes import FACE_IDS, face_code
from probescan.flag.model import FlagModel
from probescan.geometry.transform import RigidTransform
from probescan.sim.flag_probe import (
    REALISTIC,
    TEXTURE_PX_PER_MM,
    FlagRealism,
    face_texture,
    random_unit,
    texture_lookup,
)
from probescan.sim.materials import Lamp, Lighting, Material, SceneObject
from probescan.sim.rays import camera_ray_maps
from probescan.sim.render import SignalWindow, render_signal
from probescan.sim.rig import SimRig, rig_axes
from probescan.sim.scene import INK_ALBEDO, PAPER_ALBEDO, _quad, clutter_objects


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
        return texture_lookup(self.albedo, x, y, PAPER_ALBEDO)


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
        tex, origin = face_texture(layout, face_id, flag.side_mm)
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
        turn = Rotation.from_rotvec(random_unit(rng) * np.radians(rng.uniform(0, 35))).as_matrix()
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
