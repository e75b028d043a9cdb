"""Calibration boards in the virtual rig: scene objects, hand-held poses, rendered views.

A board is a thin panel whose front face (z = 0 of the board frame of
:mod:`probescan.camera.boards`, normal -z, the panel extending to +z) carries the printed
pattern as an analytic albedo function of the board-frame (x, y): chessboard squares and
ArUco marker bits are evaluated exactly at every sub-pixel hit point, so the only
approximation in a rendered edge is the renderer's sampling.

A real board is not perfectly flat: :class:`BoardWarp` gives the panel a smooth bow and
twist (0.05 mm peak to valley by default), built into the rendered geometry; the ground
truth of a view (:class:`BoardView`) includes it, while the board spec a user
calibrates with stays flat. The print's square size is taken as certified: no scale
error.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from probescan.camera.boards import BoardSpec, CharucoSpec, ChessboardSpec
from probescan.errors import ProbescanError
from probescan.geometry.transform import RigidTransform
from probescan.sim.compositing import render_over_backplate
from probescan.sim.materials import Lighting, Material, SceneObject
from probescan.sim.rays import camera_ray_maps
from probescan.sim.render import SignalWindow, render_signal, render_stereo, visible_points
from probescan.sim.rig import SimRig
from probescan.sim.scene import clutter_objects, room_lighting
from probescan.sim.sensor import sensor_readout

INK_ALBEDO = 0.05
"""Matte black laser toner / inkjet ink: 4-6 % diffuse reflectance."""
PAPER_ALBEDO = 0.85
"""White office paper or matte print film: 80-90 %."""
EDGE_ALBEDO = 0.6
"""The unprinted sides and back of the board (grey aluminium composite panel)."""

PAPER_BOARD = ChessboardSpec(cols=11, rows=8, square_mm=15.0)
"""Default calibration board for :func:`~probescan.sim.rig.paper_rig`.

11x8 inner corners (12x9 squares; even x odd, so the pattern has no 180 deg symmetry)
with 15 mm squares: the 180 x 135 mm checkered area covers about a third of the
cameras' 308 x 231 mm field at 700 mm, small enough to be held in the image corners
(where distortion is constrained) yet with squares of ~78 px at 700 mm (50-100 px over
550-850 mm), wide for an 11x11 cornerSubPix window.
"""


@dataclass(frozen=True)
class BoardWarp:
    """Smooth out-of-plane shape of a real board: a mix of bow along x, bow along y and
    twist (``z = a u^2 + b v^2 + c u v`` over the printed area, u, v in [-1, 1]).

    The mix (a, b, c) is drawn from ``seed``; the least-squares plane through the inner
    corners is removed (so the nominal pose is the best-fitting flat pose of the true
    corners) and the result scaled to ``peak_to_valley_mm`` over the printed squares.
    z is along the board frame's z (into the board, away from the print side).

    Parameters
    ----------
    peak_to_valley_mm : float
        Flatness deviation over the printed area; 0 is a perfectly flat board.
    seed : int
        One physical board: the same seed in every view of a calibration.
    """

    peak_to_valley_mm: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.peak_to_valley_mm >= 0:
            raise ValueError(f"peak-to-valley must be >= 0, got {self.peak_to_valley_mm}")


DEFAULT_WARP = BoardWarp()
"""0.05 mm peak to valley: a rigid 3 mm aluminium composite board of the paper board's
size (docs/simulator.md gives the figure's derivation)."""


def board_deviation_mm(spec: BoardSpec, xy_board: np.ndarray, warp: BoardWarp) -> np.ndarray:
    """Out-of-plane displacement of a warped board at board-frame points.

    Parameters
    ----------
    spec : ChessboardSpec or CharucoSpec
    xy_board : ndarray of shape (N, 2), mm
        Points of the print, in the flat board frame.
    warp : BoardWarp

    Returns
    -------
    ndarray of shape (N,), mm
        Displacement along the board frame's z (positive: away from the print side).
    """
    xy = np.asarray(xy_board, dtype=np.float64).reshape(-1, 2)
    if warp.peak_to_valley_mm == 0:
        return np.zeros(len(xy))
    coef, plane, scale = _warp_terms(spec, warp)
    return scale * (_warp_poly(spec, xy, coef) - np.c_[np.ones(len(xy)), xy] @ plane)


def _warp_poly(spec: BoardSpec, xy: np.ndarray, coef: np.ndarray) -> np.ndarray:
    x0, x1, y0, y1 = pattern_extent_mm(spec)
    u = (2 * xy[:, 0] - (x0 + x1)) / (x1 - x0)
    v = (2 * xy[:, 1] - (y0 + y1)) / (y1 - y0)
    return coef[0] * u * u + coef[1] * v * v + coef[2] * u * v


def _warp_terms(spec: BoardSpec, warp: BoardWarp):
    """Polynomial mix, the plane removed and the scale to the peak-to-valley."""
    coef = np.random.default_rng(warp.seed).normal(size=3)
    corners = spec.object_points()[:, :2]
    A = np.c_[np.ones(len(corners)), corners]
    plane, *_ = np.linalg.lstsq(A, _warp_poly(spec, corners, coef), rcond=None)
    x0, x1, y0, y1 = pattern_extent_mm(spec)
    gx, gy = np.meshgrid(np.linspace(x0, x1, 61), np.linspace(y0, y1, 61))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1)
    z = _warp_poly(spec, grid, coef) - np.c_[np.ones(len(grid)), grid] @ plane
    return coef, plane, warp.peak_to_valley_mm / (z.max() - z.min())


def board_points_world(
    spec: BoardSpec, T_world_board: RigidTransform, warp: BoardWarp | None = DEFAULT_WARP
) -> np.ndarray:
    """True world positions of a board's corners, its warp included.

    Parameters
    ----------
    spec : ChessboardSpec or CharucoSpec
    T_world_board : RigidTransform
        The nominal (flat) pose, ``dst="world"``, ``src="board"``.
    warp : BoardWarp, optional
        None: a perfectly flat board.

    Returns
    -------
    ndarray of shape (N, 3), mm
        ``spec.object_points()`` order.
    """
    p = spec.object_points().copy()
    if warp is not None:
        p[:, 2] += board_deviation_mm(spec, p[:, :2], warp)
    return T_world_board.apply(p)


@dataclass(frozen=True, eq=False)
class BoardView:
    """A rendered stereo view of a board with its ground truth.

    Parameters
    ----------
    left, right : ndarray of shape (H, W), uint8 or uint16
        The two camera images.
    q_left_true_px, q_right_true_px : ndarray of shape (N, 2), pixels
        Every board corner (``spec.object_points()`` order, where it truly lies on the
        warped board: :attr:`p_world_true`) projected by the true camera.
    visible_left, visible_right : ndarray of shape (N,), bool
        Corners inside the image and not hidden (by the board itself or other objects).
    T_world_board : RigidTransform
        The board's nominal pose, ``dst="world"``, ``src="board"``: the flat board that
        fits the true corners best.
    p_world_true : ndarray of shape (N, 3), mm
        The true 3-D corners, the board's warp included (compare triangulated corners
        with these, not with ``T_world_board.apply(spec.object_points())``).
    """

    left: np.ndarray
    right: np.ndarray
    q_left_true_px: np.ndarray
    q_right_true_px: np.ndarray
    visible_left: np.ndarray
    visible_right: np.ndarray
    T_world_board: RigidTransform
    p_world_true: np.ndarray


# ----------------------------------------------------------------------- patterns
def _square_index(spec: BoardSpec, x: np.ndarray, y: np.ndarray):
    """Square column/row of board-frame points and whether they lie on the squares."""
    s = spec.square_mm
    if isinstance(spec, ChessboardSpec):
        n_cols, n_rows = spec.cols + 1, spec.rows + 1
    else:
        n_cols, n_rows = spec.cols, spec.rows
    i = np.floor(x / s).astype(np.int64) + 1
    j = np.floor(y / s).astype(np.int64) + 1
    on = (i >= 0) & (i < n_cols) & (j >= 0) & (j < n_rows)
    return i, j, on


def chessboard_albedo(
    spec: ChessboardSpec,
    xy_board: np.ndarray,
    *,
    ink: float = INK_ALBEDO,
    paper: float = PAPER_ALBEDO,
) -> np.ndarray:
    """Printed albedo of a chessboard at board-frame points.

    Square (i, j), i = 0..cols, j = 0..rows, spans x in [(i - 1) s, i s) and likewise y;
    it is black when i + j is even (the outer top-left square is black); paper elsewhere.

    Parameters
    ----------
    spec : ChessboardSpec
    xy_board : ndarray of shape (N, 2), mm
    ink, paper : float
        Albedo of the black squares and of the paper.

    Returns
    -------
    ndarray of shape (N,)
    """
    i, j, on = _square_index(spec, xy_board[:, 0], xy_board[:, 1])
    black = on & ((i + j) % 2 == 0)
    return np.where(black, ink, paper)


class _CharucoPattern:
    """ChArUco albedo: OpenCV's board layout, squares and marker bits evaluated exactly."""

    def __init__(self, spec: CharucoSpec):
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
        board = cv2.aruco.CharucoBoard(
            (spec.cols, spec.rows), spec.square_mm, spec.marker_mm, dictionary
        )
        board.setLegacyPattern(spec.legacy_pattern)
        self.spec = spec
        cells = dictionary.markerSize + 2
        # OpenCV's board frame has its origin at the outer corner; ours at the first inner one
        corners = np.array(board.getObjPoints(), dtype=np.float64)[:, :, :2] - spec.square_mm
        ids = np.asarray(board.getIds()).ravel()
        self.marker_of_square = -np.ones((spec.rows, spec.cols), dtype=np.int64)
        self.bits = np.zeros((len(ids), cells, cells))
        self.origin = corners[:, 0]
        self.axis_u = (corners[:, 1] - corners[:, 0]) / spec.marker_mm
        self.axis_v = (corners[:, 3] - corners[:, 0]) / spec.marker_mm
        for m, marker_id in enumerate(ids):
            centre = corners[m].mean(axis=0)
            i, j, _ = _square_index(spec, centre[None, 0], centre[None, 1])
            self.marker_of_square[j[0], i[0]] = m
            img = cv2.aruco.generateImageMarker(dictionary, int(marker_id), cells, borderBits=1)
            self.bits[m] = img > 127
        i0, j0, _ = _square_index(spec, self.origin[:1, 0] + 1e-9, self.origin[:1, 1] + 1e-9)
        self.white_parity = int(i0[0] + j0[0]) % 2  # markers sit on white squares
        self.cells = cells

    def __call__(self, xy: np.ndarray, ink: float, paper: float) -> np.ndarray:
        i, j, on = _square_index(self.spec, xy[:, 0], xy[:, 1])
        white = (i + j) % 2 == self.white_parity
        out = np.where(on & ~white, ink, paper)
        ic = np.clip(i, 0, self.spec.cols - 1)
        jc = np.clip(j, 0, self.spec.rows - 1)
        m = np.where(on & white, self.marker_of_square[jc, ic], -1)
        sel = np.flatnonzero(m >= 0)
        mk = m[sel]
        rel = xy[sel] - self.origin[mk]
        u = np.einsum("ij,ij->i", rel, self.axis_u[mk]) / self.spec.marker_mm
        v = np.einsum("ij,ij->i", rel, self.axis_v[mk]) / self.spec.marker_mm
        inside = (u >= 0) & (u < 1) & (v >= 0) & (v < 1)
        cu = np.clip(np.floor(u * self.cells).astype(np.int64), 0, self.cells - 1)
        cv = np.clip(np.floor(v * self.cells).astype(np.int64), 0, self.cells - 1)
        bit = self.bits[mk, cv, cu] > 0
        out[sel[inside]] = np.where(bit[inside], paper, ink)
        return out


def pattern_extent_mm(spec: BoardSpec) -> tuple[float, float, float, float]:
    """Printed squares' extent in the board frame: (x_min, x_max, y_min, y_max), mm."""
    s = spec.square_mm
    if isinstance(spec, ChessboardSpec):
        return (-s, spec.cols * s, -s, spec.rows * s)
    return (-s, (spec.cols - 1) * s, -s, (spec.rows - 1) * s)


def board_object(
    spec: BoardSpec,
    T_world_board: RigidTransform,
    *,
    margin_mm: float | None = None,
    thickness_mm: float = 3.0,
    ink: float = INK_ALBEDO,
    paper: float = PAPER_ALBEDO,
    edge: float = EDGE_ALBEDO,
    warp: BoardWarp | None = DEFAULT_WARP,
) -> SceneObject:
    """A printed board as a scene object.

    The panel is a closed mesh whose front and back are grids with a vertex at every
    multiple of the square size (so every corner of the print is a vertex), displaced
    along z by the warp: the rendered surface passes exactly through the true corners
    (:func:`board_points_world`), and between vertices it departs from the smooth warp by
    under 1e-3 mm (the chord error of 15 mm facets on a 0.05 mm bow).

    Parameters
    ----------
    spec : ChessboardSpec or CharucoSpec
    T_world_board : RigidTransform
        Board pose, ``dst="world"``, ``src="board"``.
    margin_mm : float, optional
        White paper around the squares; default one square (the quiet zone a chessboard
        detector needs).
    thickness_mm : float
        Board thickness (the box extends from z = 0 to z = thickness).
    ink, paper, edge : float
        Albedo of black print, of white paper, of the unprinted sides and back.
    warp : BoardWarp, optional
        Out-of-plane shape; None is a perfectly flat board.

    Returns
    -------
    SceneObject
    """
    if T_world_board.src != "board":
        raise ValueError(f"expected a board pose T_world_board, got {T_world_board.name}")
    margin = spec.square_mm if margin_mm is None else float(margin_mm)
    x0, x1, y0, y1 = pattern_extent_mm(spec)
    x0, x1, y0, y1 = x0 - margin, x1 + margin, y0 - margin, y1 + margin
    s = spec.square_mm
    xs = np.unique(np.r_[x0, s * np.arange(np.ceil(x0 / s), np.floor(x1 / s) + 1), x1])
    ys = np.unique(np.r_[y0, s * np.arange(np.ceil(y0 / s), np.floor(y1 / s) + 1), y1])
    # no sliver facets where the margin is not a whole number of squares
    xs = xs[np.r_[True, np.diff(xs) > 1e-6 * s]]
    ys = ys[np.r_[True, np.diff(ys) > 1e-6 * s]]
    mesh = _panel_mesh(xs, ys, thickness_mm)
    if warp is not None and warp.peak_to_valley_mm > 0:
        v = mesh.vertices.copy()
        v[:, 2] += board_deviation_mm(spec, v[:, :2], warp)
        mesh = trimesh.Trimesh(v, mesh.faces, process=False)
    if isinstance(spec, ChessboardSpec):

        def printed(xy):
            return chessboard_albedo(spec, xy, ink=ink, paper=paper)
    else:
        pattern = _CharucoPattern(spec)

        def printed(xy):
            return pattern(xy, ink, paper)

    def albedo(p_obj: np.ndarray, n_obj: np.ndarray) -> np.ndarray:
        front = n_obj[:, 2] < -0.5
        out = np.full(len(p_obj), edge)
        out[front] = printed(p_obj[front, :2])
        return out

    return SceneObject(mesh, T_world_board, Material(albedo_fn=albedo), name="board")


def _panel_mesh(xs: np.ndarray, ys: np.ndarray, thickness_mm: float) -> trimesh.Trimesh:
    """A closed box over the grid ``xs`` x ``ys``: front (z = 0, normal -z) and back
    (z = thickness) as grids of quads, the four sides as strips; outward normals."""
    nx, ny = len(xs), len(ys)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    front = np.stack([gx.ravel(), gy.ravel(), np.zeros(nx * ny)], axis=1)
    back = front + [0.0, 0.0, thickness_mm]
    idx = np.arange(nx * ny).reshape(nx, ny)
    v00, v10 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    v01, v11 = idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    n = nx * ny
    faces = [
        np.stack([v00, v01, v10], 1),
        np.stack([v10, v01, v11], 1),
        np.stack([v00, v10, v01], 1) + n,
        np.stack([v10, v11, v01], 1) + n,
    ]
    # the boundary counter-clockwise seen from +z; each step a quad front -> back
    ring = np.r_[idx[:, 0], idx[-1, 1:], idx[-2::-1, -1], idx[0, -2:0:-1]]
    a, b = ring, np.roll(ring, -1)
    faces += [np.stack([a, b, a + n], 1), np.stack([b, b + n, a + n], 1)]
    return trimesh.Trimesh(np.concatenate([front, back]), np.concatenate(faces), process=False)


# -------------------------------------------------------------------------- poses
def _outline(spec: BoardSpec, margin_frac: float) -> np.ndarray:
    x0, x1, y0, y1 = pattern_extent_mm(spec)
    mx, my = margin_frac * (x1 - x0), margin_frac * (y1 - y0)
    xs = np.linspace(x0 - mx, x1 + mx, 9)
    ys = np.linspace(y0 - my, y1 + my, 7)
    edge = [np.stack([xs, np.full_like(xs, y), np.zeros_like(xs)], 1) for y in (ys[0], ys[-1])]
    edge += [np.stack([np.full_like(ys, x), ys, np.zeros_like(ys)], 1) for x in (xs[0], xs[-1])]
    return np.concatenate(edge)


def _pose_ok(
    sim_rig: SimRig, spec: BoardSpec, T: RigidTransform, margin_px: float, max_view_angle_deg: float
) -> bool:
    outline = T.apply(_outline(spec, 0.04))
    centre = T.apply(np.array([*np.mean(np.reshape(pattern_extent_mm(spec), (2, 2)), 1), 0]))
    normal = T.rotate(np.array([0.0, 0.0, -1.0]))
    for cam in sim_rig.cameras:
        w, h = cam.camera.image_size
        view = cam.T_world_cam.t - centre
        cos_view = normal @ view / np.linalg.norm(view)
        if cos_view < np.cos(np.radians(max_view_angle_deg)):
            return False
        q = cam.camera.project(cam.T_world_cam.inverse().apply(outline))
        if not np.all(np.isfinite(q)):
            return False
        if (
            q[:, 0].min() < margin_px
            or q[:, 0].max() > w - 1 - margin_px
            or q[:, 1].min() < margin_px
            or q[:, 1].max() > h - 1 - margin_px
        ):
            return False
    return True


_ANCHORS = np.array(
    [[-1, -1], [1, 1], [1, -1], [-1, 1], [0, -1], [0, 1], [-1, 0], [1, 0], [0, 0]], dtype=float
)


def board_poses_handheld(
    sim_rig: SimRig,
    spec: BoardSpec,
    n: int,
    seed: int,
    *,
    distance_mm: tuple[float, float] = (550.0, 850.0),
    max_tilt_deg: float = 40.0,
    max_roll_deg: float = 15.0,
    max_view_angle_deg: float = 60.0,
    margin_px: float = 8.0,
) -> list[RigidTransform]:
    """Board poses a person would hold in front of the rig for a calibration.

    Pose k aims the board's centre at one of nine image regions (the four corners
    first, then the edges' middles, then the centre, cycling) of the left camera for
    even k, of the right camera for odd k, at a random
    distance from the baseline's midpoint, facing the rig, tilted about its x and y axes
    by up to ``max_tilt_deg`` and turned about its normal by up to ``max_roll_deg``. The
    aim is pulled towards the image centre (by bisection) just enough that the whole
    board (with a little of its white margin) is inside both images with ``margin_px``
    to spare and faces both cameras within ``max_view_angle_deg``; poses that do not
    fit even at the centre are redrawn.

    Parameters
    ----------
    sim_rig : SimRig
    spec : ChessboardSpec or CharucoSpec
    n : int
        Number of poses.
    seed : int
    distance_mm : (float, float)
        Range of the board centre's distance from the baseline midpoint.
    max_tilt_deg, max_roll_deg, max_view_angle_deg, margin_px : float

    Returns
    -------
    list of RigidTransform
        ``T_world_board`` poses.

    Raises
    ------
    ProbescanError
        When no pose fits (a board too large for the field of view).
    """
    rng = np.random.default_rng(seed)
    m_world = sim_rig.rig_centre_world
    x0, x1, y0, y1 = pattern_extent_mm(spec)
    c_board = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    poses: list[RigidTransform] = []
    for k in range(n):
        # poses alternate between aiming in the left and in the right image
        aim = sim_rig.cameras[k % 2]
        cam = aim.camera
        T_cam_world = aim.T_world_cam.inverse()
        m = T_cam_world.apply(m_world)
        centre_px = np.array([cam.cx, cam.cy])
        half_px = 0.5 * np.array(cam.image_size, dtype=np.float64)
        anchor = _ANCHORS[(k // 2) % len(_ANCHORS)]
        for _attempt in range(200):
            d = rng.uniform(*distance_mm)
            tilt = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, 2))
            roll = np.radians(rng.uniform(-max_roll_deg, max_roll_deg))
            jitter = rng.uniform(-0.05, 0.05, 2) * (1 - np.abs(anchor))

            def pose_at(
                reach,
                d=d,
                tilt=tilt,
                roll=roll,
                jitter=jitter,
                anchor=anchor,
                cam=cam,
                m=m,
                centre_px=centre_px,
                half_px=half_px,
                aim=aim,
            ):
                q = centre_px + (reach * anchor + jitter) * half_px
                v = cam.unproject(q[None])[0]
                v /= np.linalg.norm(v)
                # the point on the aiming camera's ray at distance d from the rig centre
                b = v @ (-m)
                t = -b + np.sqrt(max(b * b - (m @ m - d * d), 0.0))
                p = aim.T_world_cam.apply(t * v)
                z = p - m_world
                z /= np.linalg.norm(z)
                x = np.cross([0.0, 1.0, 0.0], z)
                x /= np.linalg.norm(x)
                R_face = np.stack([x, np.cross(z, x), z], axis=1)
                R = R_face @ Rotation.from_euler("xyz", [tilt[0], tilt[1], roll]).as_matrix()
                T = RigidTransform(R, p - R @ c_board, "world", "board")
                return T if _pose_ok(sim_rig, spec, T, margin_px, max_view_angle_deg) else None

            # the farthest aim towards the anchor that still fits (bisection on the reach)
            pose = pose_at(1.0)
            if pose is None and (pose := pose_at(0.0)) is not None:
                lo, hi = 0.0, 1.0
                for _ in range(10):
                    mid = 0.5 * (lo + hi)
                    trial = pose_at(mid)
                    lo, hi, pose = (mid, hi, trial) if trial is not None else (lo, mid, pose)
            if pose is not None:
                poses.append(pose)
                break
        else:
            raise ProbescanError(
                f"no hand-held pose keeps a {spec} board inside both images; "
                "use a smaller board or a longer distance"
            )
    return poses


# -------------------------------------------------------------------------- views
@dataclass(frozen=True, eq=False)
class BoardRoom:
    """The room behind the hand-held boards of a calibration, rendered once.

    The cameras stand still and the room is the same in every view of one calibration,
    so both cameras' noise-free signal of the room (clutter and lights) is rendered once
    (:func:`board_room`); each view then renders again only the pixels its board changes:
    where the board is seen and where it shadows the room from the lamp
    (:func:`~probescan.sim.compositing.render_over_backplate`). The images are those of a
    full render of board and room, up to the sub-pixel sample positions.

    Parameters
    ----------
    objects : tuple of SceneObject
        The room (empty: a dark void).
    lighting : Lighting
    plates : tuple of SignalWindow
        The room's signal in the left and right camera.
    samples_per_side, refine_samples_per_side : int
        The sampling of the plates, used for the views too.
    """

    objects: tuple[SceneObject, ...]
    lighting: Lighting
    plates: tuple[SignalWindow, SignalWindow]
    samples_per_side: int
    refine_samples_per_side: int


def board_room(
    sim_rig: SimRig,
    *,
    lighting: Lighting | None = None,
    clutter: bool = True,
    clutter_seed: int = 0,
    samples_per_side: int = 2,
    refine_samples_per_side: int = 6,
) -> BoardRoom:
    """Render the room of :func:`render_board_view` once, for many views.

    Parameters as :func:`render_board_view` (the same defaults: the clutter of
    :func:`~probescan.sim.scene.clutter_objects` under
    :func:`~probescan.sim.scene.room_lighting`).

    Returns
    -------
    BoardRoom
    """
    objects = tuple(clutter_objects(sim_rig, clutter_seed)) if clutter else ()
    if lighting is None:
        lighting = room_lighting(sim_rig)

    def plate(cam) -> SignalWindow:
        if not objects:
            return _void_plate(cam, lighting)
        return render_signal(
            sim_rig,
            cam.name,
            objects,
            lighting,
            samples_per_side=samples_per_side,
            refine_samples_per_side=refine_samples_per_side,
        )

    # Embree and the large numpy operations release the GIL: one thread per camera
    with ThreadPoolExecutor(max_workers=2) as pool:
        plates = list(pool.map(plate, sim_rig.cameras))
    return BoardRoom(
        objects, lighting, (plates[0], plates[1]), samples_per_side, refine_samples_per_side
    )


def _void_plate(cam, lighting: Lighting) -> SignalWindow:
    """The signal of nothing: the lighting's background radiance through the optics."""
    w, h = cam.camera.image_size
    radiance = np.full((h, w), lighting.background, np.float32)
    signal = radiance.astype(np.float64) * cam.config.sensor.exposure_e
    if cam.config.sensor.vignetting:
        signal = signal * camera_ray_maps(cam.camera)[2]
    nothing = np.full((h, w), np.nan, np.float32)
    return SignalWindow(signal, nothing, np.zeros((h, w), np.float32), (0, 0, w, h), radiance)


def render_board_view(
    sim_rig: SimRig,
    board_spec: BoardSpec,
    T_world_board: RigidTransform,
    *,
    seed: int,
    noise_scale: float = 1.0,
    lighting: Lighting | None = None,
    samples_per_side: int = 2,
    refine_samples_per_side: int = 6,
    extra_objects: Sequence[SceneObject] = (),
    clutter: bool = True,
    clutter_seed: int = 0,
    warp: BoardWarp | None = DEFAULT_WARP,
    room: BoardRoom | None = None,
) -> BoardView:
    """Render a board seen by both cameras, with the true corner pixels.

    By default the scene is a room: the board (warped by ``warp``) in front of the
    clutter of :func:`~probescan.sim.scene.clutter_objects` under
    :func:`~probescan.sim.scene.room_lighting`. ``clutter=False``, ``warp=None`` and
    ``lighting=Lighting()`` give back a flat board in a dark void under even light.

    Parameters
    ----------
    sim_rig : SimRig
    board_spec : ChessboardSpec or CharucoSpec
    T_world_board : RigidTransform
        ``dst="world"``, ``src="board"``.
    seed : int
        Sensor noise seed.
    noise_scale : float
        Scales every noise source (0: noiseless).
    lighting : Lighting, optional
        Default :func:`~probescan.sim.scene.room_lighting` (ambient fill and a lamp).
    samples_per_side, refine_samples_per_side : int
        Sub-pixel rays per pixel side, first pass and on edges (see
        :func:`~probescan.sim.render.render_view`).
    extra_objects : sequence of SceneObject
        Anything else in the scene (occluders, a hand...).
    clutter : bool
        Put the board in front of a cluttered background (wall, prints, bench, tools).
    clutter_seed : int
        The room (the same in every view of one calibration).
    warp : BoardWarp, optional
        The board's out-of-plane shape (the same in every view); None: flat.
    room : BoardRoom, optional
        The room rendered once (:func:`board_room`): its objects, lighting and sampling
        replace ``clutter``, ``clutter_seed``, ``lighting`` and the sampling arguments,
        and only the pixels the board (and ``extra_objects``) change are rendered.

    Returns
    -------
    BoardView
    """
    board = board_object(board_spec, T_world_board, warp=warp)
    moving = [board, *extra_objects]
    if room is not None:
        images = _render_in_room(sim_rig, moving, room, seed, noise_scale)
        objects = [*moving, *room.objects]
    else:
        objects = list(moving)
        if clutter:
            objects += clutter_objects(sim_rig, clutter_seed)
        if lighting is None:
            lighting = room_lighting(sim_rig)
        left, right = render_stereo(
            sim_rig,
            objects,
            lighting,
            seed=seed,
            noise_scale=noise_scale,
            samples_per_side=samples_per_side,
            refine_samples_per_side=refine_samples_per_side,
        )
        images = (left.image, right.image)
    p_world = board_points_world(board_spec, T_world_board, warp)
    q = []
    vis = []
    for cam in sim_rig.cameras:
        q.append(cam.camera.project(cam.T_world_cam.inverse().apply(p_world)))
        vis.append(visible_points(sim_rig, cam.name, objects, p_world))
    return BoardView(images[0], images[1], q[0], q[1], vis[0], vis[1], T_world_board, p_world)


def _render_in_room(
    sim_rig: SimRig, moving: list[SceneObject], room: BoardRoom, seed: int, noise_scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """Both cameras' images of ``moving`` in the room: the pixels they change rendered
    over the room's plates, the sensor read out over the whole frame (noise streams as
    :func:`~probescan.sim.render.render_stereo`'s)."""
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
    images = []
    for cam, plate, rng in zip(sim_rig.cameras, room.plates, rngs, strict=True):
        sig, _ = render_over_backplate(
            sim_rig,
            cam.name,
            moving,
            room.objects,
            room.lighting,
            plate,
            samples_per_side=room.samples_per_side,
            refine_samples_per_side=room.refine_samples_per_side,
        )
        images.append(
            sensor_readout(cam.config.sensor, sig.signal_e, rng=rng, noise_scale=noise_scale)
        )
    return images[0], images[1]
