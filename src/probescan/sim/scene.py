"""The room around the virtual rig: a cluttered background and uneven room light.

A calibration is never shot against a black void under perfectly even light. This module
builds what is behind the board, deterministically from a seed: a wall 1.2-1.5 m from the
rig with a non-uniform painted albedo (smooth multi-scale noise), pinned-up printed sheets
of text-like glyphs, small checkerboards and a QR-like code (patterns that resemble the
ones the detectors look for), and a bench in front of the wall with boxes and cylinders
standing for tools. Everything is analytic albedo on a few triangles, so the background
costs little more than the rays that hit it. :func:`room_lighting` is the light of such a
room: ambient fill plus a lamp whose inverse-square fall-off and beam make the light vary
across a hand-held board by 20-40 %, as under real room light.

Frames: the rig's directions are taken from the cameras: ``forward`` from the baseline's
midpoint towards the point where the optical axes meet, ``down`` the cameras' y axis made
orthogonal to it, ``right = down x forward``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from probescan.geometry.transform import RigidTransform
from probescan.sim.materials import Lamp, Lighting, Material, SceneObject
from probescan.sim.rig import SimRig, rig_axes

WALL_ALBEDO = 0.5
"""Mean albedo of the wall: a light grey painted or concrete wall (35-60 %)."""
WALL_TEXTURE = ((400.0, 0.12), (110.0, 0.06), (30.0, 0.02), (8.0, 0.006))
"""Octaves of the wall's albedo noise: (cell size mm, relative amplitude). The finest is
8 mm (about 20 px at 1.4 m on the paper rig), and the amplitudes fall with the cell size
so that a 3x3-pixel neighbourhood changes by less than the renderer's refinement
threshold (0.5 % of the brightest albedo): the first samples integrate the texture and
it does not trigger edge refinement over the whole wall."""
BENCH_ALBEDO = 0.35
"""Mean albedo of the bench top (wood, 25-45 %)."""
BENCH_TEXTURE = ((40.0, 0.08), (12.0, 0.012))
"""Octaves of the bench's grain across its length (stretched 12x along it)."""
_RASTER_MM = 2.0
PAPER_ALBEDO = 0.82
"""Printed sheets pinned to the wall (office paper)."""
INK_ALBEDO = 0.07
"""Their print (toner)."""

Albedo2D = Callable[[np.ndarray, np.ndarray], np.ndarray]


# ------------------------------------------------------------------------ textures
def _hash01(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Uniform [0, 1) values of an integer lattice, deterministic (splitmix64 finaliser)."""
    with np.errstate(over="ignore"):
        h = ix.astype(np.int64).astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
        h ^= iy.astype(np.int64).astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
        h ^= np.uint64((seed * 0x165667B19E3779F9) % (1 << 64))
        h ^= h >> np.uint64(30)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(27)
        h *= np.uint64(0x94D049BB133111EB)
        h ^= h >> np.uint64(31)
    return (h >> np.uint64(11)).astype(np.float64) * 2.0**-53


def value_noise(x: np.ndarray, y: np.ndarray, cell_mm: float, seed: int) -> np.ndarray:
    """Smooth random field in [0, 1): lattice values every ``cell_mm``, interpolated with
    a C1 (smoothstep) blend.

    Parameters
    ----------
    x, y : ndarray of shape (N,), mm
    cell_mm : float
        Lattice spacing (the field's feature size).
    seed : int

    Returns
    -------
    ndarray of shape (N,)
    """
    gx, gy = np.asarray(x) / cell_mm, np.asarray(y) / cell_mm
    ix, iy = np.floor(gx), np.floor(gy)
    fx, fy = gx - ix, gy - iy
    sx, sy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    ix, iy = ix.astype(np.int64), iy.astype(np.int64)
    v00, v10 = _hash01(ix, iy, seed), _hash01(ix + 1, iy, seed)
    v01, v11 = _hash01(ix, iy + 1, seed), _hash01(ix + 1, iy + 1, seed)
    top = v00 + sx * (v10 - v00)
    bottom = v01 + sx * (v11 - v01)
    return top + sy * (bottom - top)


def _fbm(x: np.ndarray, y: np.ndarray, octaves, seed: int) -> np.ndarray:
    """Sum of centred value-noise octaves ``(cell_mm, amplitude)``, zero mean."""
    out = np.zeros(np.shape(x))
    for k, (cell, amp) in enumerate(octaves):
        out += amp * (2.0 * value_noise(x, y, cell, seed * 31 + k) - 1.0)
    return out


class _Raster:
    """A smooth texture sampled every :data:`_RASTER_MM` and looked up bilinearly: the
    octaves are summed once per scene, not at every ray."""

    def __init__(self, extent, octaves, seed: int, stretch_x: float = 1.0):
        self.x0, self.y0 = extent[0], extent[2]
        nx = int(np.ceil((extent[1] - extent[0]) / _RASTER_MM)) + 2
        ny = int(np.ceil((extent[3] - extent[2]) / _RASTER_MM)) + 2
        gy, gx = np.mgrid[0:ny, 0:nx] * _RASTER_MM
        self.table = _fbm((gx + self.x0) / stretch_x, gy + self.y0, octaves, seed)

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        ny, nx = self.table.shape
        gx = np.clip((x - self.x0) / _RASTER_MM, 0.0, nx - 1.0)
        gy = np.clip((y - self.y0) / _RASTER_MM, 0.0, ny - 1.0)
        ix = np.minimum(gx.astype(np.int64), nx - 2)
        iy = np.minimum(gy.astype(np.int64), ny - 2)
        fx, fy = gx - ix, gy - iy
        t = self.table
        top = t[iy, ix] + fx * (t[iy, ix + 1] - t[iy, ix])
        bottom = t[iy + 1, ix] + fx * (t[iy + 1, ix + 1] - t[iy + 1, ix])
        return top + fy * (bottom - top)


class _Patch:
    """A rectangle of print on the wall: its pose in the wall plane and its albedo."""

    def __init__(self, centre, angle_rad, size, albedo: Albedo2D):
        self.centre = np.asarray(centre, dtype=np.float64)
        self.c, self.s = np.cos(angle_rad), np.sin(angle_rad)
        self.half = 0.5 * np.asarray(size, dtype=np.float64)
        self.albedo = albedo
        self.radius = float(np.hypot(*self.half))

    def apply(self, x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
        dx, dy = x - self.centre[0], y - self.centre[1]
        near = np.flatnonzero(dx * dx + dy * dy < self.radius**2)
        u = self.c * dx[near] + self.s * dy[near]
        v = -self.s * dx[near] + self.c * dy[near]
        inside = (np.abs(u) < self.half[0]) & (np.abs(v) < self.half[1])
        sel = near[inside]
        out[sel] = self.albedo(u[inside] + self.half[0], v[inside] + self.half[1])


def _text_sheet(size, letter_mm: float, seed: int) -> Albedo2D:
    """A printed page: lines of words of random 3x5-cell glyphs, 15 mm margins."""
    w, h = size
    margin = 15.0
    pitch_x, pitch_y = 0.75 * letter_mm, 1.6 * letter_mm
    n_lines = int((h - 2 * margin) // pitch_y)
    n_chars = int((w - 2 * margin) // pitch_x)
    rng = np.random.default_rng(seed)
    line_len = rng.integers(n_chars // 2, n_chars + 1, n_lines)
    line_len[rng.random(n_lines) < 0.2] = 0  # paragraph breaks

    def albedo(u, v):
        out = np.full(len(u), PAPER_ALBEDO)
        col = np.floor((u - margin) / pitch_x).astype(np.int64)
        row = np.floor((v - margin) / pitch_y).astype(np.int64)
        ok = (col >= 0) & (col < n_chars) & (row >= 0) & (row < n_lines)
        ok[ok] &= col[ok] < line_len[row[ok]]
        # a space every few letters: words of 2-9 letters
        ok &= _hash01(col, row, seed + 7) > 0.17
        # position inside the glyph cell, a 3x5 grid of strokes in 0.6 x 1 of the pitch
        gu = (u - margin - col * pitch_x) / (0.6 * letter_mm) * 3
        gv = (v - margin - row * pitch_y) / letter_mm * 5
        ok &= (gu >= 0) & (gu < 3) & (gv >= 0) & (gv < 5)
        cell = np.floor(gu).astype(np.int64) + 3 * np.floor(gv).astype(np.int64)
        glyph = _hash01(col * 15 + cell, row * 977 + 13, seed) < 0.45
        out[ok & glyph] = INK_ALBEDO
        return out

    return albedo


def _checker(n_cols: int, n_rows: int, square_mm: float) -> Albedo2D:
    """A small checkerboard with a one-square white border."""

    def albedo(u, v):
        i = np.floor(u / square_mm).astype(np.int64) - 1
        j = np.floor(v / square_mm).astype(np.int64) - 1
        on = (i >= 0) & (i < n_cols) & (j >= 0) & (j < n_rows)
        return np.where(on & ((i + j) % 2 == 0), INK_ALBEDO, PAPER_ALBEDO)

    return albedo


def _bar_chart(size, seed: int) -> Albedo2D:
    """A poster: bars of random heights and greys over an axis line, in a dark frame."""
    w, h = size
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 10))
    heights = rng.uniform(0.2, 0.9, n) * (h - 40.0)
    greys = rng.choice([INK_ALBEDO, 0.25, 0.45], n)
    pitch = (w - 40.0) / n

    def albedo(u, v):
        out = np.full(len(u), PAPER_ALBEDO)
        frame = (u < 6) | (u > w - 6) | (v < 6) | (v > h - 6)
        k = np.clip(np.floor((u - 20.0) / pitch).astype(np.int64), 0, n - 1)
        inside = (u > 20.0) & (u < w - 20.0) & ((u - 20.0) % pitch > 0.25 * pitch)
        bar = inside & (v < h - 20.0) & (v > h - 20.0 - heights[k])
        out[bar] = greys[k[bar]]
        out[(np.abs(v - (h - 20.0)) < 1.0) & (u > 15.0) & (u < w - 15.0)] = INK_ALBEDO
        out[frame] = 0.15
        return out

    return albedo


def _qr_like(module_mm: float, seed: int, n: int = 25) -> Albedo2D:
    """A QR-code-like symbol: n x n modules with the three 7x7 finder patterns (runs
    1:1:3:1:1), timing rows, random data modules and a 4-module quiet zone."""
    rng = np.random.default_rng(seed)
    grid = rng.random((n, n)) < 0.5
    r = np.arange(7)
    ring = np.maximum(np.abs(r[:, None] - 3), np.abs(r[None, :] - 3))
    finder = (ring == 3) | (ring <= 1)
    for oy, ox in ((0, 0), (0, n - 7), (n - 7, 0)):
        grid[max(oy - 1, 0) : oy + 8, max(ox - 1, 0) : ox + 8] = False  # separators
        grid[oy : oy + 7, ox : ox + 7] = finder
    grid[6, 8 : n - 8] = np.arange(8, n - 8) % 2 == 0
    grid[8 : n - 8, 6] = np.arange(8, n - 8) % 2 == 0

    def albedo(u, v):
        i = np.floor(u / module_mm).astype(np.int64) - 4
        j = np.floor(v / module_mm).astype(np.int64) - 4
        on = (i >= 0) & (i < n) & (j >= 0) & (j < n)
        dark = np.zeros(len(u), bool)
        dark[on] = grid[j[on], i[on]]
        return np.where(dark, INK_ALBEDO, PAPER_ALBEDO)

    return albedo


def _quad(x0: float, x1: float, y0: float, y1: float) -> trimesh.Trimesh:
    """Two triangles spanning [x0, x1] x [y0, y1] at z = 0, normal -z."""
    v = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x0, y1, 0.0], [x1, y1, 0.0]])
    return trimesh.Trimesh(v, np.array([[0, 2, 1], [1, 2, 3]]), process=False)


def _footprint(sim_rig: SimRig, T_world_plane: RigidTransform) -> np.ndarray:
    """(x_min, x_max, y_min, y_max) in the plane's frame of what both cameras see on it."""
    pts = []
    for cam in sim_rig.cameras:
        w, h = cam.camera.image_size
        t = np.linspace(0.0, 1.0, 9)
        border = np.concatenate(
            [
                np.stack([t * (w - 1), np.zeros_like(t)], 1),
                np.stack([t * (w - 1), np.full_like(t, h - 1)], 1),
                np.stack([np.zeros_like(t), t * (h - 1)], 1),
                np.stack([np.full_like(t, w - 1), t * (h - 1)], 1),
            ]
        )
        v = cam.T_world_cam.rotate(cam.camera.unproject(border))
        o = cam.T_world_cam.t
        n = T_world_plane.R[:, 2]
        s = ((T_world_plane.t - o) @ n) / (v @ n)
        pts.append(T_world_plane.inverse().apply(o + s[:, None] * v)[:, :2])
    p = np.concatenate(pts)
    return np.array([p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()])


def _frame(x_axis, y_axis, z_axis, origin, src: str) -> RigidTransform:
    return RigidTransform(np.stack([x_axis, y_axis, z_axis], axis=1), origin, "world", src)


# --------------------------------------------------------------------------- scene
def clutter_objects(
    sim_rig: SimRig,
    seed: int,
    *,
    wall_distance_mm: tuple[float, float] | None = None,
    max_wall_tilt_deg: float = 15.0,
    bench_drop_mm: float | None = None,
    bench_near_mm: float | None = None,
    n_tools: int = 5,
) -> list[SceneObject]:
    """What stands behind a hand-held board: a textured wall, prints on it, a bench, tools.

    The wall's centre lies on the rig's forward axis at a distance drawn from
    ``wall_distance_mm`` (from the baseline's midpoint), turned by up to
    ``max_wall_tilt_deg`` about the rig's down axis and half that about its right axis,
    and is large enough to fill both cameras' views. Its albedo is smooth noise around
    :data:`WALL_ALBEDO` (:data:`WALL_TEXTURE`) crossed by a dark vertical band (a door
    frame or cupboard side, 40-90 mm); on it, in the cameras' view, hang three printed
    pages of text-like glyphs (5-8 mm letters), a bar-chart poster, two small
    checkerboards (3-6 by 3-5 squares of 8-20 mm, at any angle) and a QR-like symbol
    (25 modules of 2-3 mm with the three 1:1:3:1:1 finder patterns).
    A bench top, ``bench_drop_mm`` below the rig's centre line, runs from
    ``bench_near_mm`` to the wall, carrying ``n_tools`` boxes and cylinders (painted,
    dark plastic or metal with a specular lobe) between ``bench_near_mm`` and the wall.

    The distances default to the paper rig's room scaled by the rig's working distance
    (its ``convergence_mm`` over 700 mm): a wall at 1200-1500 mm, the bench 180 mm down
    from 1000 mm. Nothing is nearer than ``bench_near_mm`` to the rig, so on the paper rig
    the clutter never hides a board held at up to 850 mm (whose far edge stays under
    1000 mm).

    Parameters
    ----------
    sim_rig : SimRig
    seed : int
        Everything random (placement, texture, print) follows from it.
    wall_distance_mm : (float, float), optional
    max_wall_tilt_deg : float
    bench_drop_mm, bench_near_mm : float, optional
    n_tools : int

    Returns
    -------
    list of SceneObject
        ``wall``, ``bench`` and ``tool{k}``.
    """
    scale = sim_rig.config.convergence_mm / 700.0
    if wall_distance_mm is None:
        wall_distance_mm = (1200.0 * scale, 1500.0 * scale)
    bench_drop_mm = 180.0 * scale if bench_drop_mm is None else bench_drop_mm
    bench_near_mm = 1000.0 * scale if bench_near_mm is None else bench_near_mm
    rng = np.random.default_rng(seed)
    right, down, forward = rig_axes(sim_rig).T
    centre = sim_rig.rig_centre_world
    d_wall = rng.uniform(*wall_distance_mm)
    yaw, pitch = np.radians(rng.uniform(-1.0, 1.0, 2) * max_wall_tilt_deg * np.array([1.0, 0.5]))

    def turn(v, axis, a):
        return v * np.cos(a) + np.cross(axis, v) * np.sin(a) + axis * (axis @ v) * (1 - np.cos(a))

    n_wall = turn(turn(forward, down, yaw), right, pitch)
    x_wall = np.cross(down, n_wall)
    x_wall /= np.linalg.norm(x_wall)
    T_world_wall = _frame(
        x_wall, np.cross(n_wall, x_wall), n_wall, centre + d_wall * forward, "wall"
    )
    seen = _footprint(sim_rig, T_world_wall)
    span = np.array([seen[1] - seen[0], seen[3] - seen[2]])
    ext = seen + np.array([-1, 1, -1, 1]) * 0.25 * np.repeat(span, 2)

    patches = _wall_patches(rng, seen, seed)
    paint = _Raster(tuple(ext), WALL_TEXTURE, int(rng.integers(1 << 30)))
    # a cupboard side or door frame: a dark vertical band across the whole wall
    band_x = rng.uniform(seen[0], seen[1])
    band_w = rng.uniform(40.0, 90.0)

    def wall_albedo(p_obj, n_obj):
        x, y = p_obj[:, 0], p_obj[:, 1]
        # stains and shading of the paint (relative, so never negative)
        out = WALL_ALBEDO * (1.0 + paint(x, y))
        out[np.abs(x - band_x) < 0.5 * band_w] = 0.12
        for patch in patches:
            patch.apply(x, y, out)
        return out

    objects = [SceneObject(_quad(*ext), T_world_wall, Material(albedo_fn=wall_albedo), "wall")]

    # the bench: frame x forward, y right, z down (the top at z = 0 faces up, normal -z)
    far = d_wall + 0.5 * span.max()
    origin = centre + bench_drop_mm * down
    T_world_bench = _frame(forward, right, down, origin, "bench")
    half_w = 0.5 * (ext[1] - ext[0]) * far / d_wall
    bench_ext = (bench_near_mm, far, -half_w, half_w)
    grain = _Raster(bench_ext, BENCH_TEXTURE, int(rng.integers(1 << 30)), stretch_x=12.0)
    stains = _Raster(bench_ext, ((300.0, 0.15),), int(rng.integers(1 << 30)))

    def bench_albedo(p_obj, n_obj):
        x, y = p_obj[:, 0], p_obj[:, 1]
        return BENCH_ALBEDO * (1.0 + grain(x, y) + stains(x, y))

    bench = _quad(*bench_ext)
    objects.append(SceneObject(bench, T_world_bench, Material(albedo_fn=bench_albedo), "bench"))

    # tools standing on the bench, within the field of view at their distance
    half_fov = 0.5 * span[0] / d_wall
    for k in range(n_tools):
        dist = rng.uniform(bench_near_mm + 60.0, d_wall - 80.0)
        lateral = rng.uniform(-0.8, 0.8) * half_fov * dist
        height = rng.uniform(40.0, 220.0)
        kind = rng.choice(["box", "cylinder", "metal"])
        if kind == "box":
            size = (rng.uniform(30, 160), rng.uniform(30, 120), height)
            mesh = trimesh.creation.box(extents=size)
            material = Material(albedo=float(rng.uniform(0.1, 0.7)))
        else:
            radius = rng.uniform(8.0, 45.0)
            mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=24)
            material = (
                Material(albedo=0.45, specular=0.4, shininess=30.0)
                if kind == "metal"
                else Material(albedo=float(rng.uniform(0.05, 0.3)))
            )
        # the object's z axis up (-down), standing on the bench top, turned about it
        spin = rng.uniform(0, np.pi)
        x_axis = turn(forward, down, spin)
        z_axis = -down
        y_axis = np.cross(z_axis, x_axis)
        base = origin + dist * forward + lateral * right
        T = _frame(x_axis, y_axis, z_axis, base - 0.5 * height * down, f"tool{k}")
        objects.append(SceneObject(mesh, T, material, f"tool{k}"))
    return objects


def _wall_patches(rng: np.random.Generator, seen: np.ndarray, seed: int) -> list[_Patch]:
    """Prints placed at random, not overlapping, inside the seen part of the wall."""
    specs = []
    for k in range(3):
        size = (rng.uniform(120, 210), rng.uniform(150, 297))
        specs.append((size, _text_sheet(size, rng.uniform(5.0, 8.0), seed * 101 + k), 0.08))
    size = (rng.uniform(200, 300), rng.uniform(150, 220))
    specs.append((size, _bar_chart(size, seed * 101 + 5), 0.05))
    for _ in range(2):
        nc, nr, sq = int(rng.integers(3, 7)), int(rng.integers(3, 6)), rng.uniform(8.0, 20.0)
        specs.append((((nc + 2) * sq, (nr + 2) * sq), _checker(nc, nr, sq), np.pi))
    module = rng.uniform(2.0, 3.0)
    specs.append(((33 * module, 33 * module), _qr_like(module, seed * 101 + 7), np.pi))
    patches: list[_Patch] = []
    for size, albedo, max_angle in specs:
        r = 0.5 * float(np.hypot(*size))
        for _attempt in range(50):
            c = rng.uniform(seen[[0, 2]] + r, seen[[1, 3]] - r)
            if all(np.linalg.norm(c - p.centre) > r + p.radius for p in patches):
                patches.append(_Patch(c, rng.uniform(-max_angle, max_angle), size, albedo))
                break
    return patches


def room_lighting(
    sim_rig: SimRig,
    *,
    ambient: float = 0.18,
    lamp_irradiance: float = 0.92,
    lamp_position_rig_mm: tuple[float, float, float] | None = None,
    beam_exponent: float = 1.0,
    shadows: bool = True,
    pattern: np.ndarray | None = None,
) -> Lighting:
    """The light of a room: diffuse fill plus one lamp above and beside the rig.

    The lamp is aimed at the point where the optical axes meet. With the defaults a board
    facing the rig there gets irradiance 0.9, the brightest white square of a hand-held
    board near the lamp 1.25 (under the full well at the sensor's exposure: what a user
    sets for the brightest view of a session), and the light across a hand-held board's
    white squares varies by a median 29 % (up to 39 %; inverse-square distance, the beam
    and the angle of incidence), as in the real 640x512 set (docs/simulator.md). A board
    turned away from the lamp gets the fill light only (0.18), as it would in a room.

    Parameters
    ----------
    sim_rig : SimRig
    ambient : float
        Uniform fill light (walls, ceiling).
    lamp_irradiance : float
        The lamp's irradiance on a surface facing it at the aim point.
    lamp_position_rig_mm : (float, float, float), optional
        Lamp centre relative to the baseline's midpoint along the rig's (right, down,
        forward) axes. Default: 0.3 m left, 0.4 m up, 0.1 m forward (a lamp beside the
        rig, lighting the working volume), scaled like the room of
        :func:`clutter_objects` by the rig's working distance (``convergence_mm`` / 700).
    beam_exponent : float
        See :class:`~probescan.sim.materials.Lamp` (1: a diffusing lamp).
    shadows : bool
        Objects cast the lamp's shadows (a board's shadow on the wall).
    pattern : ndarray, optional
        The projector's image (None: projector off), as :class:`Lighting`.

    Returns
    -------
    Lighting
    """
    right, down, forward = rig_axes(sim_rig).T
    if lamp_position_rig_mm is None:
        offset = np.array([-300.0, -400.0, 100.0]) * sim_rig.config.convergence_mm / 700.0
    else:
        offset = np.asarray(lamp_position_rig_mm, dtype=np.float64)
    position = sim_rig.rig_centre_world + offset @ np.stack([right, down, forward])
    lamp = Lamp(position, sim_rig.convergence_point_world, lamp_irradiance, beam_exponent, shadows)
    return Lighting(ambient=ambient, pattern=pattern, lamps=(lamp,))
