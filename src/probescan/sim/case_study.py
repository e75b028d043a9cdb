"""The paper's case study (§4) in the virtual rig: the propeller blade on a fixture with an
undercut, the reference plane of the tip calibration, the probing plan, and the renders.

The part is :func:`~probescan.sim.objects.blade` at its default placement, held by a post
on a fixture: a base plate and, in front of the blade, a clamp jaw standing on it. The
jaw's inner face looks away from the rig: no ray of the scanner reaches it (an optical
undercut), the bent tip of the probe does (the probe reaching over the jaw, its tip
hooked back towards the rig). Frames below are the rig's axes at its convergence point C
(x right along the baseline, y down, z away from the rig), mm:

=========  ========================================================================
base       x -130..130, y 80..92, z -150..60; its top face y = 80 is datum A
bore       through the base, axis x = -80, z = -100 (along y), diameter 24
slot       a pocket in the base's top: x -28..-12 (width 16), z -125..-65, 6 deep
jaw        x -120..120, y 35..80, z -150..-140 (inner face z = -140, hidden: datum C)
post       x -85..-50, y 30..80, z -5..30 (from the hub to the base)
stop       x -128..-108, y 50..80, z -120..-60 (its face x = -108: datum B)
=========  ========================================================================

The truth of the part is exact: the blade's mesh distance (:class:`~probescan.sim.truths.
BladeTruth`) and the fixture's signed distances (boxes, the base less its bore and slot:
exact on the faces, a lower bound of the distance near the hole's edges). The fixture's
features and their true characteristics are :data:`FIXTURE_TRUTH`; :func:`feature_points`
spreads probing points over them as an inspection's plan does.

The probing plan places a hand-held probe (:mod:`probescan.sim.probe_geometry`, its tip
at :data:`~probescan.sim.probe_geometry.P_TIP_FLAG`) with its tip on each target: random
orientations are tried until the tip meets the surface within 60 deg of its normal, the
probe and hand stay clear of the part, the flag lies in both images and one face of it is
seen whole and within 55 deg of both cameras (ray cast against the part, probe and hand).

Renders reuse what does not move: the room (clutter, part) is rendered once without noise
and each acquisition renders only the window around the probe again, with the part (which
may hide the probe's tip and stylus) and the probe and hand
(:func:`~probescan.sim.render.render_signal` over the room as backplate); the sensor is
read out over the whole frame. A scan of the reference plane renders only the cameras'
regions of interest (:func:`windowed_rig`: a camera reading out a window of its sensor is
the same lens with its principal point moved).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from probescan.camera.model import StereoRig
from probescan.flag.model import FlagModel
from probescan.geometry.transform import RigidTransform
from probescan.sim.flag import flag_truth
from probescan.sim.flag_probe import FlagRealism, ProbePose, probe_objects
from probescan.sim.flag_room import FlagRoom, flag_lighting
from probescan.sim.materials import SceneObject
from probescan.sim.objects import MATTE, SimObject, default_object, plane
from probescan.sim.probe_geometry import (
    BEND_DEG,
    BEND_LENGTH_MM,
    HANDLE_BOTTOM_MM,
    HANDLE_RADIUS_MM,
    HANDLE_TOP_MM,
    P_TIP_FLAG,
    SKIN_ALBEDO,
    STYLUS_BOTTOM_MM,
    STYLUS_RADIUS_MM,
    Grip,
    hand_mesh,
    prism_mesh,
)
from probescan.sim.render import render_signal, visible_points
from probescan.sim.rig import SimRig, inside_both, paper_rig, rig_axes
from probescan.sim.scene import clutter_objects

FIXTURE_BOXES_MM = {
    "base": ((-130.0, 130.0), (80.0, 92.0), (-150.0, 60.0)),
    "jaw": ((-120.0, 120.0), (35.0, 80.0), (-150.0, -140.0)),
    "post": ((-85.0, -50.0), (30.0, 80.0), (-5.0, 30.0)),
    "stop": ((-128.0, -108.0), (50.0, 80.0), (-120.0, -60.0)),
}
"""The fixture's boxes, rig axes at the convergence point (module table), mm."""

BORE_AXIS_MM = (-80.0, -100.0)
"""x and z (rig axes) of the bore's axis; the bore runs through the base along y."""
BORE_RADIUS_MM = 12.0
SLOT_X_MM = (-28.0, -12.0)
"""x of the slot's two faces (rig axes): its width is their distance."""
SLOT_Z_MM = (-125.0, -65.0)
SLOT_DEPTH_MM = 6.0

FIXTURE_TRUTH = {
    "bore diameter": 2 * BORE_RADIUS_MM,
    "slot width": SLOT_X_MM[1] - SLOT_X_MM[0],
    "flatness of A": 0.0,
    "flatness of B": 0.0,
    "B perpendicular to A": 0.0,
    "C perpendicular to A": 0.0,
    "bore position": 0.0,
}
"""The fixture's true characteristics (mm; form, orientation and position: a perfect part
reads 0), by the names of :func:`fixture_inspection_plan`."""

BORE_NOMINAL_PART_MM = (
    BORE_AXIS_MM[1] - FIXTURE_BOXES_MM["jaw"][2][1],
    FIXTURE_BOXES_MM["stop"][0][1] - BORE_AXIS_MM[0],
    0.0,
)
"""Where the bore's axis crosses datum A in the part frame of the 3-2-1 alignment A, B, C:
z up from A (rig -y), y from B into the stop's material (rig -x), x = y cross z (rig z)
from C, mm."""

HIDDEN_REGION_MM = ((-5.0, 100.0), (42.0, 68.0))
"""x and y ranges (rig axes) of the jaw's inner face where hidden points are probed: 7 to
33 mm below its top edge, clear of the hub (which the flag would hit)."""

DATUM_C_REGION_MM = ((-100.0, 110.0), (42.0, 72.0))
"""x and y ranges (rig axes) of the jaw's inner face that the inspection probes as datum C:
the whole face the probe reaches over the jaw with its flag in view."""

D_TIP_FLAG = np.array([np.sin(np.radians(BEND_DEG)), 0.0, -np.cos(np.radians(BEND_DEG))])
"""Unit direction of the bent tip (from the stylus to the apex), flag frame."""
D_TIP_FLAG.setflags(write=False)

_MAX_CONTACT_DEG = 65.0
_MIN_FACE_COS = np.cos(np.radians(55.0))


# ----------------------------------------------------------------------------- the part
@dataclass(frozen=True, eq=False)
class CaseStudyPart:
    """The blade on its fixture, with its truth.

    Parameters
    ----------
    blade : SimObject
        The blade and its hub (:func:`~probescan.sim.objects.blade`).
    boxes : dict of str to (RigidTransform, ndarray of shape (3,))
        Each fixture box's pose ``T_world_box`` (centre, rig axes) and half extents, mm.
    T_world_rig : RigidTransform
        The rig's axes at the convergence point, ``dst="world"``, ``src="rig"``.
    """

    blade: SimObject
    boxes: dict[str, tuple[RigidTransform, np.ndarray]]
    T_world_rig: RigidTransform

    @functools.cached_property
    def scene_objects(self) -> tuple[SceneObject, ...]:
        """The blade, hub and fixture boxes, the same instances every time (renders and
        ray casts keep their scene of them)."""
        out = list(self.blade.scene_objects)
        for name, (T, half) in self.boxes.items():
            if name == "base":  # with its bore and slot, in the box's frame
                mesh = base_plate_mesh()
                mesh.apply_translation(T.inverse().apply(self.T_world_rig.t))
            else:
                mesh = trimesh.creation.box(extents=2 * half)
            out.append(SceneObject(mesh, T.relabel("world", "obj"), MATTE, name))
        return tuple(out)

    def fixture_distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance to the fixture (positive outside), (N,) mm: the boxes' exact, the
        base's less its bore and slot (exact on and near the faces, a lower bound near the
        holes' edges)."""
        p = np.atleast_2d(np.asarray(p_world, dtype=np.float64))
        d = np.full(len(p), np.inf)
        for name, (T, half) in self.boxes.items():
            box = _box_distance(T.inverse().apply(p), half)
            if name == "base":
                box = np.maximum(box, -_holes_distance(self.T_world_rig.inverse().apply(p)))
            d = np.minimum(d, box)
        return d

    def distance_mm(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance to the part (blade, hub, fixture), positive outside, (N,) mm.

        The blade's mesh is searched only where it can be the nearest: its unsigned
        distance is at least the distance to its nearest vertex less its longest edge,
        and no point inside it lies deeper than its half thickness, so where that bound
        exceeds both the half thickness and the distance to the rest, the rest's is the
        part's (exactly; the search for points far from the mesh is the slow one)."""
        p = np.atleast_2d(np.asarray(p_world, dtype=np.float64))
        truth = self.blade.truth
        d = np.minimum(truth.hub_distance_mm(p), self.fixture_distance_mm(p))
        tree, edge_mm, depth_mm = self._blade_bound
        lower = tree.query(p)[0] - edge_mm
        near = np.flatnonzero(lower <= np.maximum(np.abs(d), depth_mm))
        if len(near):
            d[near] = np.minimum(d[near], truth.distance_mm(p[near]))
        return d

    @functools.cached_property
    def _blade_bound(self) -> tuple[cKDTree, float, float]:
        """The blade mesh's vertices (world) in a k-d tree, its longest edge and a bound
        of its half thickness (the thickest section's, mm)."""
        truth = self.blade.truth
        mesh = truth.mesh
        edges = mesh.vertices[mesh.edges_unique]
        edge_mm = float(np.linalg.norm(edges[:, 0] - edges[:, 1], axis=1).max())
        c = truth.config
        depth_mm = (
            0.5
            * max(c.root_thickness, c.tip_thickness)
            * (max(c.root_chord_mm, c.tip_chord_mm) + c.chord_bulge_mm)
        )
        return cKDTree(truth.T_world_obj.apply(mesh.vertices)), edge_mm, float(depth_mm)

    def hidden_point_world(self, x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        """Points on the jaw's inner face at rig-axis coordinates x, y, (N, 3) world."""
        z = FIXTURE_BOXES_MM["jaw"][2][1]
        p = np.column_stack([x_mm, y_mm, np.full(len(x_mm), z)])
        return self.T_world_rig.apply(p)

    @property
    def hidden_normal_world(self) -> np.ndarray:
        """Outward normal of the jaw's inner face (away from the rig), world frame."""
        return self.T_world_rig.R[:, 2].copy()


def _box_distance(q: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Signed distance of points (N, 3) in a box's centred frame to it, (N,) mm."""
    q = np.abs(q) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def _holes_distance(p_rig: np.ndarray) -> np.ndarray:
    """Signed distance (negative inside) of points (N, 3, rig axes) to the base's holes:
    the bore (a cylinder along y) and the slot (a pocket open above the base), (N,) mm."""
    bore = np.hypot(p_rig[:, 0] - BORE_AXIS_MM[0], p_rig[:, 2] - BORE_AXIS_MM[1]) - BORE_RADIUS_MM
    top = FIXTURE_BOXES_MM["base"][1][0]
    lo = np.array([SLOT_X_MM[0], top - 100.0, SLOT_Z_MM[0]])
    hi = np.array([SLOT_X_MM[1], top + SLOT_DEPTH_MM, SLOT_Z_MM[1]])
    slot = _box_distance(p_rig - (lo + hi) / 2, (hi - lo) / 2)
    return np.minimum(bore, slot)


def _box_mesh(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.
                                translation_matrix((lo + hi) / 2))  # fmt: skip


def _bored_block(centre_xz, half_mm: float, radius_mm: float, y_mm, n: int = 256):
    """A square block (rig axes, along y from ``y_mm[0]`` to ``y_mm[1]``) with a round hole
    through it: its rims are ``n`` points (a multiple of 4: the square's corners among
    them), the square's at the circle's angles projected onto it."""
    a = np.radians(45.0) + 2 * np.pi * np.arange(n) / n
    c = np.column_stack([np.cos(a), np.sin(a)])
    rims = [radius_mm * c, half_mm * c / np.abs(c).max(axis=1, keepdims=True)]
    v = []
    for y in y_mm:
        for rim in rims:
            v.append(np.column_stack([centre_xz[0] + rim[:, 0], np.full(n, y),
                                      centre_xz[1] + rim[:, 1]]))  # fmt: skip
    v = np.concatenate(v)  # top circle, top square, bottom circle, bottom square
    k, k1 = np.arange(n), (np.arange(n) + 1) % n
    faces = []
    # top (normal -y), bottom, the bore's wall (normal to its axis), the outer walls
    for a0, b0, flip in ((0, n, False), (2 * n, 3 * n, True), (0, 2 * n, True),
                         (n, 3 * n, False)):  # fmt: skip
        tri = np.concatenate([np.column_stack([a0 + k, b0 + k, b0 + k1]),
                              np.column_stack([a0 + k, b0 + k1, a0 + k1])])  # fmt: skip
        faces.append(tri[:, ::-1] if flip else tri)
    return trimesh.Trimesh(v, np.concatenate(faces), process=False)


def base_plate_mesh() -> trimesh.Trimesh:
    """The base plate with its bore and slot, rig axes (module table), mm: boxes around the
    holes, the slot's floor, and a square block about the bore with the bore through it."""
    (x0, x1), (y0, y1), (z0, z1) = FIXTURE_BOXES_MM["base"]
    half = BORE_RADIUS_MM + 6.0
    bx = (BORE_AXIS_MM[0] - half, BORE_AXIS_MM[0] + half)
    bz = (BORE_AXIS_MM[1] - half, BORE_AXIS_MM[1] + half)
    xs = sorted({x0, x1, *bx, *SLOT_X_MM})
    zs = sorted({z0, z1, *bz, *SLOT_Z_MM})
    parts = [_bored_block(BORE_AXIS_MM, half, BORE_RADIUS_MM, (y0, y1))]
    for xa, xb in zip(xs[:-1], xs[1:], strict=True):
        for za, zb in zip(zs[:-1], zs[1:], strict=True):
            xm, zm = (xa + xb) / 2, (za + zb) / 2
            if bx[0] < xm < bx[1] and bz[0] < zm < bz[1]:
                continue
            in_slot = SLOT_X_MM[0] < xm < SLOT_X_MM[1] and SLOT_Z_MM[0] < zm < SLOT_Z_MM[1]
            top = y0 + SLOT_DEPTH_MM if in_slot else y0
            parts.append(_box_mesh((xa, top, za), (xb, y1, zb)))
    return trimesh.util.concatenate(parts)


def case_study_part(sim_rig: SimRig) -> CaseStudyPart:
    """The blade at its default placement (:func:`~probescan.sim.objects.default_object`)
    on the fixture of the module's table."""
    blade = default_object("blade", sim_rig)
    T_world_rig = RigidTransform(rig_axes(sim_rig), sim_rig.convergence_point_world, "world", "rig")
    boxes = {}
    for name, ((x0, x1), (y0, y1), (z0, z1)) in FIXTURE_BOXES_MM.items():
        centre = np.array([x0 + x1, y0 + y1, z0 + z1]) / 2
        half = np.array([x1 - x0, y1 - y0, z1 - z0]) / 2
        T = RigidTransform(T_world_rig.R, T_world_rig.apply(centre), "world", name)
        boxes[name] = (T, half)
    return CaseStudyPart(blade, boxes, T_world_rig)


# ------------------------------------------------------------------ probe-part clearance
def _probe_axis_samples() -> tuple[np.ndarray, np.ndarray]:
    """Points on the probe's axis (flag frame) and the probe's radius there, for the
    clearance test: prism, neck, handle, stylus, and the bent cone from 4 mm off the tip."""
    pts, radii = [], []
    for z in np.arange(0.0, -45.0, -3.0):
        pts.append([0.0, 0.0, z])
        radii.append(30.0)
    for z in np.arange(-45.0, HANDLE_TOP_MM, -2.0):
        pts.append([0.0, 0.0, z])
        radii.append(6.0)
    for z in np.arange(HANDLE_TOP_MM, HANDLE_BOTTOM_MM, -2.0):
        pts.append([0.0, 0.0, z])
        radii.append(HANDLE_RADIUS_MM)
    for z in np.arange(HANDLE_BOTTOM_MM, STYLUS_BOTTOM_MM, -1.0):
        pts.append([0.0, 0.0, z])
        radii.append(STYLUS_RADIUS_MM)
    base = np.array([0.0, 0.0, STYLUS_BOTTOM_MM])
    for s in np.arange(0.0, BEND_LENGTH_MM - 4.0, 1.0):
        pts.append(base + s * D_TIP_FLAG)
        radii.append(STYLUS_RADIUS_MM * (1 - s / BEND_LENGTH_MM) + 0.05)
    return np.array(pts), np.array(radii)


_AXIS_PTS, _AXIS_R = _probe_axis_samples()


class _Clearance:
    """Clearance of points from the part: the fixture's exact boxes and a k-d tree of points
    sampled over the blade's and hub's surfaces (0.7 mm apart)."""

    def __init__(self, part: CaseStudyPart):
        self.part = part
        samples = []
        for s in part.blade.scene_objects:
            n = int(min(4e5, max(2000, s.mesh.area / 0.5)))
            p, _ = trimesh.sample.sample_surface(s.mesh, n, seed=1)
            samples.append(s.T_world_obj.apply(np.asarray(p)))
        self.tree = cKDTree(np.concatenate(samples))

    def clear(self, p_world: np.ndarray, margin_mm: float | np.ndarray) -> bool:
        """Whether every point (N, 3) lies farther than its margin (scalar or (N,), mm) from
        the part. The tree is searched no farther than the largest margin: a bounded
        nearest-neighbour query is a hundred times quicker than an unbounded one."""
        margin = np.broadcast_to(np.asarray(margin_mm, dtype=np.float64), (len(p_world),))
        d_blade, _ = self.tree.query(p_world, distance_upper_bound=float(margin.max()))
        d = np.minimum(d_blade, self.part.fixture_distance_mm(p_world))
        return bool(np.all(d >= margin))


# ------------------------------------------------------------------------ the plan
@dataclass(frozen=True, eq=False)
class ProbingTarget:
    """One point to probe.

    Parameters
    ----------
    index : int
    p_world : ndarray of shape (3,), mm
        The true contact point on the part's surface.
    normal_world : ndarray of shape (3,)
        The surface's outward normal there.
    hidden : bool
        On the undercut (no ray of the scanner reaches it), else on the blade's face the
        scanner sees (or on a feature of the fixture).
    pose : ProbePose
        The probe in the hand with its tip at ``p_world``.
    feature : str or None
        The fixture's feature the point is on (:data:`FEATURE_LABELS`); None on the blade
        and the undercut.
    """

    index: int
    p_world: np.ndarray
    normal_world: np.ndarray
    hidden: bool
    pose: ProbePose
    feature: str | None = None


FEATURE_LABELS = ("A", "B", "C", "bore", "slot_a", "slot_b")
"""The fixture's probed features: datum A (the base's top), datum B (the stop's face),
datum C (the jaw's inner face), the bore's wall, the slot's faces at x = -28 (``slot_a``)
and x = -12 (``slot_b``)."""


@dataclass(frozen=True)
class FeatureProbing:
    """How an inspection probes the fixture's features.

    Parameters
    ----------
    datum_a, datum_b, datum_c : int
        Points spread over the whole of each datum face (farthest-point sampling).
    bore_per_depth : int
        Points evenly around the bore at each depth (staggered from one depth to the next).
    bore_depths_mm : tuple of float
        Depths below datum A of the bore's rings of points (the base is 12 mm thick).
    slot_per_face : int
        Points spread along each of the slot's faces.
    repeats : tuple of (str, int)
        Presses of each point of a feature (label, count; 1 where not named), each with
        the probe held another way: their mean is the point (the inspection plan's
        ``average_repeats``). Datum C's normal runs along the cameras' line of sight, the
        tip's worst-measured direction (three presses a point); B's lateral one is well
        measured, but its squareness to A turns its points' noise into a tilt over its
        22 mm of height (two).
    """

    datum_a: int = 12
    datum_b: int = 8
    datum_c: int = 6
    bore_per_depth: int = 6
    bore_depths_mm: tuple[float, ...] = (3.0, 9.0)
    slot_per_face: int = 5
    repeats: tuple[tuple[str, int], ...] = (("B", 2), ("C", 3))

    @property
    def counts(self) -> dict[str, int]:
        """Points per feature label."""
        n_bore = self.bore_per_depth * len(self.bore_depths_mm)
        return {"A": self.datum_a, "B": self.datum_b, "C": self.datum_c, "bore": n_bore,
                "slot_a": self.slot_per_face, "slot_b": self.slot_per_face}  # fmt: skip

    def presses(self, label: str) -> int:
        """Presses of each point of feature ``label``."""
        return dict(self.repeats).get(label, 1)


FEATURE_PROBING = {
    "quick": FeatureProbing(datum_a=5, datum_b=4, datum_c=4, bore_per_depth=4, slot_per_face=4),
    "full": FeatureProbing(repeats=(("B", 2), ("C", 4))),
}
"""The plans by name: ``quick`` (29 points, 41 presses) for the quick demo, ``full`` (48
points, 74 presses: C's six points read a wider zone of the same noise than quick's four,
so each is pressed four times)."""


def _farthest(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of n points spread by farthest-point sampling."""
    chosen = [int(rng.integers(len(points)))]
    d = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(n - 1):
        k = int(np.argmax(d))
        chosen.append(k)
        d = np.minimum(d, np.linalg.norm(points - points[k], axis=1))
    return np.array(chosen)


def visible_blade_points(
    sim_rig: SimRig, part: CaseStudyPart, n: int, *, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """n points spread over the blade's face that both cameras see, facing both cameras
    and the projector within 50 deg, away from its edges: ((n, 3) points, (n, 3) outward
    normals), world frame."""
    rng = np.random.default_rng(seed)
    blade = next(s for s in part.blade.scene_objects if s.name == "blade")
    p, face = trimesh.sample.sample_surface(blade.mesh, 20000, seed=int(seed) + 7)
    p = blade.T_world_obj.apply(np.asarray(p))
    nrm = blade.T_world_obj.rotate(blade.mesh.face_normals[face])
    ok = np.ones(len(p), bool)
    cos_min = np.cos(np.radians(50.0))
    for origin in (sim_rig.left.T_world_cam.t, sim_rig.right.T_world_cam.t, sim_rig.T_world_proj.t):
        v = origin - p
        ok &= np.einsum("ij,ij->i", nrm, v) / np.linalg.norm(v, axis=1) > cos_min
    p, nrm = p[ok], nrm[ok]
    scene = part.scene_objects
    seen = visible_points(sim_rig, "left", scene, p) & visible_points(sim_rig, "right", scene, p)
    # away from the blade's edges and the hub: the 3 mm disc around the point on the face
    lateral = p + 3.0 * np.cross(nrm, [0.0, 0.0, 1.0]) / np.linalg.norm(
        np.cross(nrm, [0.0, 0.0, 1.0]), axis=1, keepdims=True
    )
    seen &= np.abs(part.blade.truth.distance_mm(lateral)) < 0.5
    seen &= part.blade.truth.hub_distance_mm(p) > 15.0
    p, nrm = p[seen], nrm[seen]
    if len(p) < n:
        raise ValueError(f"only {len(p)} visible points on the blade, {n} wanted")
    k = _farthest(p, n, rng)
    return p[k], nrm[k]


def hidden_jaw_points(part: CaseStudyPart, n: int, *, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n points spread over the jaw's inner face (:data:`HIDDEN_REGION_MM`), with its
    normal, world frame."""
    rng = np.random.default_rng(seed + 1)
    (x0, x1), (y0, y1) = HIDDEN_REGION_MM
    cand = np.column_stack([rng.uniform(x0, x1, 4000), rng.uniform(y0, y1, 4000)])
    k = _farthest(cand, n, rng)
    p = part.hidden_point_world(cand[k, 0], cand[k, 1])
    return p, np.tile(part.hidden_normal_world, (n, 1))


def _fps_order(points: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """``points`` (K, d) reordered by farthest-point sampling, the first n of them."""
    return points[_farthest(points, min(n, len(points)), rng)]


def feature_candidates(
    probing: FeatureProbing, rng: np.random.Generator
) -> dict[str, list[list[tuple[np.ndarray, np.ndarray]]]]:
    """The points an inspection probes on each feature, rig axes (module table).

    Each feature's points are a list of slots, each slot a list of (point (3,), outward
    normal (3,)) candidates in order: the point wanted and the nearby ones an operator
    takes instead when the probe cannot reach it with the flag in view. Datums and the
    slot's faces: points spread by farthest-point sampling over the whole face (its
    candidates: the next-farthest points); the bore: ``bore_per_depth`` points evenly
    around it at each depth (candidates: the angle moved by a quarter step either way).
    """
    (x0, x1), (top, _), _ = FIXTURE_BOXES_MM["base"]
    jaw_z = FIXTURE_BOXES_MM["jaw"][2]
    out: dict[str, list] = {}

    def spread(cand: np.ndarray, n: int, normal) -> list:
        ordered = _fps_order(cand, rng, 3 * n)
        slots = [[(ordered[k], np.asarray(normal, float))] for k in range(n)]
        for p in ordered[n:]:  # the spares go to the nearest wanted point
            j = int(np.argmin(np.linalg.norm(ordered[:n] - p, axis=1)))
            slots[j].append((p, np.asarray(normal, float)))
        return slots

    # datum A: the base's top between the jaw and the hub, clear of the stop, bore and slot
    stop_x = FIXTURE_BOXES_MM["stop"][0][1]
    c = np.column_stack([rng.uniform(stop_x + 8, x1 - 12, 6000), np.full(6000, top),
                         rng.uniform(jaw_z[1] + 8, -52.0, 6000)])  # fmt: skip
    far_bore = np.hypot(c[:, 0] - BORE_AXIS_MM[0], c[:, 2] - BORE_AXIS_MM[1]) > BORE_RADIUS_MM + 5
    off_slot = ~((c[:, 0] > SLOT_X_MM[0] - 5) & (c[:, 0] < SLOT_X_MM[1] + 5)
                 & (c[:, 2] > SLOT_Z_MM[0] - 5) & (c[:, 2] < SLOT_Z_MM[1] + 5))  # fmt: skip
    out["A"] = spread(c[far_bore & off_slot], probing.datum_a, [0.0, -1.0, 0.0])
    # datum B: the stop's face, from 5 mm below its top to 3 mm above the base
    _, (sy0, _), (sz0, sz1) = FIXTURE_BOXES_MM["stop"]
    c = np.column_stack([np.full(4000, stop_x), rng.uniform(sy0 + 5, top - 3, 4000),
                         rng.uniform(sz0 + 6, sz1 - 6, 4000)])  # fmt: skip
    out["B"] = spread(c, probing.datum_b, [1.0, 0.0, 0.0])
    # datum C: the jaw's inner face (the undercut), the probe reaching over the jaw
    (cx0, cx1), (cy0, cy1) = DATUM_C_REGION_MM
    c = np.column_stack([rng.uniform(cx0, cx1, 4000), rng.uniform(cy0, cy1, 4000),
                         np.full(4000, jaw_z[1])])  # fmt: skip
    out["C"] = spread(c, probing.datum_c, [0.0, 0.0, 1.0])
    # the slot's faces, along their middle
    for label, x, nx in (("slot_a", SLOT_X_MM[0], 1.0), ("slot_b", SLOT_X_MM[1], -1.0)):
        c = np.column_stack([np.full(2000, x), top + rng.uniform(2.0, 4.0, 2000),
                             rng.uniform(SLOT_Z_MM[0] + 7, SLOT_Z_MM[1] - 7, 2000)])  # fmt: skip
        out[label] = spread(c, probing.slot_per_face, [nx, 0.0, 0.0])
    # the bore: rings of evenly spaced points, staggered
    m = probing.bore_per_depth
    step = 2 * np.pi / max(m, 1)
    offset = rng.uniform(0, step)
    bore = []
    for i, depth in enumerate(probing.bore_depths_mm):
        for k in range(m):
            slot = []
            for shift in (0.0, 0.25, -0.25, 0.5):
                a = offset + (k + 0.5 * (i % 2) + shift) * step
                u = np.array([np.cos(a), 0.0, np.sin(a)])
                p = np.array([BORE_AXIS_MM[0], top + depth, BORE_AXIS_MM[1]]) + BORE_RADIUS_MM * u
                slot.append((p, -u))
            bore.append(slot)
    out["bore"] = bore
    return out


def upright_rotations(
    part: CaseStudyPart,
    rng: np.random.Generator,
    n: int,
    toward_world: np.ndarray | None,
    max_tilt_deg: float = 45.0,
) -> np.ndarray:
    """``n`` flag orientations (n, 3, 3) of a probe held upright, tilted by up to
    ``max_tilt_deg``, its bent tip turned towards ``toward_world`` (within 25 deg) or any
    way (None): how an operator probes a face or a bore from above."""
    up = -part.T_world_rig.R[:, 1]
    out = np.empty((n, 3, 3))
    for i in range(n):
        if toward_world is None:
            h = part.T_world_rig.rotate([np.cos(a := rng.uniform(0, 2 * np.pi)), 0.0, np.sin(a)])
        else:
            h = Rotation.from_rotvec(up * np.radians(rng.uniform(-25, 25))).apply(toward_world)
        h = h - (h @ up) * up
        h /= np.linalg.norm(h)
        R0 = np.column_stack([h, np.cross(up, h), up])
        axis = rng.normal(size=3)
        angle = np.radians(max_tilt_deg) * np.sqrt(rng.uniform())
        tilt = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle)
        out[i] = tilt.as_matrix() @ R0
    return out


def feature_targets(
    sim_rig: SimRig,
    flag: FlagModel,
    part: CaseStudyPart,
    probing: FeatureProbing,
    rng: np.random.Generator,
    *,
    clearance: _Clearance | None = None,
    start: int = 0,
    tries: int = 1500,
) -> list[ProbingTarget]:
    """The fixture's feature points (:func:`feature_candidates`) with a hand-held pose each:
    the probe upright, its bent tip turned into the surface (:func:`upright_rotations`),
    numbered from ``start``; a point pressed several times (``probing.presses``) is one
    target per press, at the same point, each with its own pose.

    Raises
    ------
    ValueError
        A point none of whose candidates the probe reaches with the flag in view.
    """
    from probescan.sim import placement  # built on this module

    clearance = clearance or _Clearance(part)
    T = part.T_world_rig
    out = []
    for label, slots in feature_candidates(probing, rng).items():
        for slot in slots:
            poses: list[ProbePose] = []
            for p_rig, n_rig in slot:
                p, nrm = T.apply(p_rig), T.rotate(n_rig)
                toward = None if label == "A" else -nrm
                for _ in range(probing.presses(label)):
                    R = placement.upright_orientations(part, rng, tries, toward)
                    try:
                        poses.append(placement.place_among(sim_rig, flag, part, p, nrm, rng, R,
                                                           clearance=clearance))  # fmt: skip
                    except ValueError:
                        break
                if poses:
                    break
            if not poses:
                near = np.round(slot[0][0], 1)
                raise ValueError(f"no probe pose reaches the point of feature {label} near "
                                 f"{near} (rig axes) with a flag in view")  # fmt: skip
            for pose in poses:
                out.append(ProbingTarget(start + len(out), p, nrm, label == "C", pose, label))
    return out


def _well_seen_faces(sim_rig: SimRig, flag: FlagModel, T_world_flag: RigidTransform) -> list[int]:
    """Faces (indices) facing both cameras within 55 deg."""
    out = []
    for k, f in enumerate(flag.faces):
        n = T_world_flag.rotate(f.normal_flag)
        c = T_world_flag.apply(f.p_flag.mean(axis=0))
        ok = True
        for cam in sim_rig.cameras:
            v = cam.T_world_cam.t - c
            ok &= n @ v / np.linalg.norm(v) > _MIN_FACE_COS
        if ok:
            out.append(k)
    return out


def place_probe(
    sim_rig: SimRig,
    flag: FlagModel,
    part: CaseStudyPart,
    p_world: np.ndarray,
    normal_world: np.ndarray,
    rng: np.random.Generator,
    *,
    clearance: _Clearance | None = None,
    max_tries: int = 4000,
    rotations: np.ndarray | None = None,
    face_index: int | None = None,
    min_faces: int = 1,
) -> ProbePose:
    """A hand-held probe pose with its tip at ``p_world`` (module docstring's tests).

    ``rotations`` (K, 3, 3): the flag orientations to try, in order (default
    ``max_tries`` random ones); ``face_index``: the face (index in ``flag.faces``) that
    must be the one seen whole (default any); ``min_faces``: how many faces must be seen
    whole (2: the pose an operator aims for after a one-face view was refused).

    Raises
    ------
    ValueError
        No pose found among the orientations tried.
    """
    clearance = clearance or _Clearance(part)
    prism = prism_mesh(flag.side_mm, flag.height_mm).vertices
    scene = part.scene_objects
    forward = part.T_world_rig.R[:, 2]
    n = np.asarray(normal_world, float)
    cos_contact = np.cos(np.radians(_MAX_CONTACT_DEG))
    R_all = rotations
    if R_all is None:
        R_all = Rotation.random(max_tries, random_state=rng).as_matrix()
    for R in R_all:
        if -(R @ D_TIP_FLAG) @ n < cos_contact:
            continue
        T = RigidTransform(R, p_world - R @ P_TIP_FLAG, "world", "flag")
        if not inside_both(sim_rig, T.apply(prism), 20.0, min_depth_mm=400.0):
            continue
        faces = _well_seen_faces(sim_rig, flag, T)
        if face_index is not None:
            faces = [k for k in faces if k == face_index]
        if len(faces) < min_faces:
            continue
        if not clearance.clear(T.apply(_AXIS_PTS), _AXIS_R + 1.0):
            continue
        grip = None
        for _ in range(20):
            azimuth = rng.uniform(0, 360)
            a = np.radians(azimuth)
            if R @ np.array([np.cos(a), np.sin(a), 0.0]) @ forward < 0.0:
                continue  # the arm comes from the operator, beyond the probe
            g = Grip(float(azimuth), float(rng.uniform(-72.0, -52.0)), float(rng.uniform(20, 60)))
            if clearance.clear(T.apply(hand_mesh(g).vertices), 1.0):
                grip = g
                break
        if grip is None:
            continue
        probe = probe_objects(flag, T, grip=grip)
        _, _, vis = flag_truth(sim_rig, flag, T, probe, scene)
        if sum(vis[:, k].mean(axis=1).min() >= 0.95 for k in faces) < min_faces:
            continue
        u = rng.normal(size=(2, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        return ProbePose(T, grip, float(rng.uniform(*SKIN_ALBEDO)), u[0], u[1])
    raise ValueError(f"no probe pose reaches {np.round(p_world, 1)} with a flag in view")


def probing_plan(
    sim_rig: SimRig,
    flag: FlagModel,
    part: CaseStudyPart,
    *,
    n_visible: int = 27,
    n_hidden: int = 32,
    features: FeatureProbing | None = None,
    seed: int = 0,
) -> list[ProbingTarget]:
    """The case study's points: ``n_visible`` on the blade's seen face, then ``n_hidden`` on
    the undercut, each with a hand-held probe pose (:func:`place_probe`), then with
    ``features`` the fixture's feature points (:func:`feature_targets`, labelled); each
    pose found as place_probe finds it, in a fraction of its time
    (:func:`~probescan.sim.placement.place_among`)."""
    from probescan.sim import placement  # built on this module

    rng = np.random.default_rng(seed)
    clearance = _Clearance(part)
    out = []
    if n_visible or n_hidden:
        p_v, n_v = visible_blade_points(sim_rig, part, n_visible, seed=seed)
        p_h, n_h = hidden_jaw_points(part, n_hidden, seed=seed)
        for hidden, (ps, ns) in ((False, (p_v, n_v)), (True, (p_h, n_h))):
            for p, nrm in zip(ps, ns, strict=True):
                R = placement.random_orientations(rng)
                pose = placement.place_among(sim_rig, flag, part, p, nrm, rng, R,
                                             clearance=clearance)  # fmt: skip
                out.append(ProbingTarget(len(out), p.copy(), nrm.copy(), hidden, pose))
    if features is not None:
        frng = np.random.default_rng(seed + 431)
        out += feature_targets(sim_rig, flag, part, features, frng, clearance=clearance,
                               start=len(out))  # fmt: skip
    return out


PIVOT_POINT_MM = (100.0, 80.0, 40.0)
"""The divot the tip pivots in: on the base plate's top face (rig axes), clear of the blade."""


def pivot_poses(
    sim_rig: SimRig,
    flag: FlagModel,
    part: CaseStudyPart,
    n: int,
    *,
    seed: int = 0,
    max_tilt_deg: float = 30.0,
) -> list[ProbePose]:
    """``n`` hand-held poses of the probe pivoting about its tip seated in the divot
    (:data:`PIVOT_POINT_MM`): the first pose as :func:`place_probe` finds one, the others
    turned about the tip by up to ``max_tilt_deg`` with the same face seen whole.

    Raises
    ------
    ValueError
        No such poses (the message says which).
    """
    rng = np.random.default_rng(seed + 211)
    clearance = _Clearance(part)
    p = part.T_world_rig.apply(np.array(PIVOT_POINT_MM))
    up = -part.T_world_rig.R[:, 1]
    first = place_probe(sim_rig, flag, part, p, up, rng, clearance=clearance)
    R0 = first.T_world_flag.R
    face = _well_seen_faces(sim_rig, flag, first.T_world_flag)[0]
    out = [first]
    while len(out) < n:
        axes = rng.normal(size=(400, 3))
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        angles = np.radians(max_tilt_deg) * np.sqrt(rng.uniform(0.05, 1.0, size=400))
        R = Rotation.from_rotvec(axes * angles[:, None]).as_matrix() @ R0
        out.append(place_probe(sim_rig, flag, part, p, up, rng, clearance=clearance,
                               rotations=R, face_index=face))  # fmt: skip
    return out


# --------------------------------------------------------------------- tip calibration
@dataclass(frozen=True, eq=False)
class CalibrationSetup:
    """The probe fixed for one face's tip calibration, and the reference plane's poses.

    Parameters
    ----------
    face_id : int
    T_world_flag : RigidTransform
        The fixed probe (``p_tip_world`` is its tip).
    planes : tuple of SimObject
        The reference plate in its three orientations, its front face through the tip.
    """

    face_id: int
    T_world_flag: RigidTransform
    planes: tuple[SimObject, ...]

    @property
    def p_tip_world(self) -> np.ndarray:
        return self.T_world_flag.apply(P_TIP_FLAG)


def _probe_vertices_flag(flag: FlagModel) -> np.ndarray:
    body = probe_objects(flag, RigidTransform.identity("world", "flag"))
    verts = np.concatenate([o.mesh.vertices for o in body])
    # a plane leaves a body in front of it when it leaves its convex hull's corners
    return trimesh.convex.convex_hull(verts).vertices


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


_DIRECTIONS = _fibonacci_sphere(4000)


def _plate_normals(
    sim_rig: SimRig, rel: np.ndarray, tip: np.ndarray, min_facing: float
) -> tuple[np.ndarray, float]:
    """Three plate normals among the directions whose plane through the tip leaves the
    whole probe in front (``rel``: probe vertices minus the tip) and that face both cameras
    and the projector, spanning the most volume; and their spread (:func:`_spread_deg`)."""
    ok = np.min(rel @ _DIRECTIONS.T, axis=0) >= 0.0
    for origin in (sim_rig.left.T_world_cam.t, sim_rig.right.T_world_cam.t, sim_rig.T_world_proj.t):
        v = (origin - tip) / np.linalg.norm(origin - tip)
        ok &= _DIRECTIONS @ v >= min_facing
    cand = _DIRECTIONS[ok]
    if len(cand) < 3:
        return np.zeros((0, 3)), 0.0
    # the triple that spans the most volume: spread apart and far from a common plane
    # (three normals near one great circle meet in a line, not a point)
    rng = np.random.default_rng(0)
    triples = rng.integers(0, len(cand), size=(4000, 3))
    det = np.abs(np.linalg.det(cand[triples]))
    normals = cand[triples[int(np.argmax(det))]]
    return normals, _spread_deg(normals)


def _spread_deg(normals: np.ndarray) -> float:
    """The smaller of the least angle between two normals and the angle by which the
    normals leave their best common plane (both must be large for a well-defined point)."""
    cos = np.abs(normals @ normals.T)[np.triu_indices(3, k=1)]
    pair = float(np.degrees(np.arccos(np.clip(cos.max(), 0.0, 1.0))))
    off_plane = float(np.degrees(np.arcsin(np.clip(np.linalg.svd(normals)[1][-1], 0.0, 1.0))))
    return min(pair, off_plane)


def calibration_setups(
    sim_rig: SimRig,
    flag: FlagModel,
    *,
    seed: int = 0,
    plate_mm: float = 140.0,
    min_facing: float = 0.35,
) -> list[CalibrationSetup]:
    """One fixed probe per face, that face turned to the rig, and three plate poses.

    The probe stands upright (the top face: tilted towards the rig), tilted and turned
    about its axis so that the face looks at the rig; of the tilts and turns tried, the
    one that leaves the widest choice of plates is kept. A plate's front face passes
    through the tip with the whole probe in front of it and faces both cameras and the
    projector (cosine at least ``min_facing``); the three normals span as much volume as
    that allows (spread apart and away from a common plane). The tip lies 60 mm below the
    convergence point (moved within a few mm by ``seed``).

    Raises
    ------
    ValueError
        A face for which no three plates 25 deg apart exist.
    """
    rng = np.random.default_rng(seed + 101)
    R_rig = rig_axes(sim_rig)
    right, down, forward = R_rig[:, 0], R_rig[:, 1], R_rig[:, 2]
    up, toward = -down, -forward
    verts = _probe_vertices_flag(flag)
    prism = prism_mesh(flag.side_mm, flag.height_mm).vertices
    out = []
    for f in flag.faces:
        tip = (
            sim_rig.convergence_point_world
            + 60.0 * down
            + rng.uniform(-20, 20) * right
            + rng.uniform(-10, 10) * forward
        )
        best = None
        tilts = (35.0, 50.0, 65.0) if f.face_id == 7 else (25.0, -25.0, 40.0)
        for tilt in tilts:
            for side in (0.0, 25.0, -25.0):
                t, sd = np.radians(tilt), np.radians(side)
                z = np.cos(t) * up + np.sin(t) * (np.cos(sd) * toward + np.sin(sd) * right)
                z /= np.linalg.norm(z)
                spins = np.arange(0.0, 360.0, 30.0) if f.face_id == 7 else (0.0, -20.0, 20.0)
                for spin in np.radians(spins):
                    h = toward - (toward @ z) * z
                    h /= np.linalg.norm(h)
                    y_dir = np.cross(z, h)
                    if f.face_id != 7:  # the face's normal (azimuth az) turned to the rig
                        spin = spin - np.arctan2(f.normal_flag[1], f.normal_flag[0])
                    x = np.cos(spin) * h + np.sin(spin) * y_dir
                    R = np.stack([x, np.cross(z, x), z], axis=1)
                    T = RigidTransform(R, tip - R @ P_TIP_FLAG, "world", "flag")
                    k = [g.face_id for g in flag.faces].index(f.face_id)
                    if k not in _well_seen_faces(sim_rig, flag, T):
                        continue
                    if not inside_both(sim_rig, T.apply(prism), 20.0, min_depth_mm=400.0):
                        continue
                    rel = T.apply(verts) - tip
                    rel = rel[np.linalg.norm(rel, axis=1) > 0.5]
                    normals, angle = _plate_normals(sim_rig, rel, tip, min_facing)
                    if best is None or angle > best[0]:
                        best = (angle, T, normals)
                if best is not None and best[0] >= 35.0:
                    break
            if best is not None and best[0] >= 35.0:
                break
        if best is None or best[0] < 25.0:
            raise ValueError(
                f"face {f.face_id}: no three plates 25 deg apart (and off a common plane) "
                "touch the tip"
            )
        _, T, normals = best
        planes = []
        for nrm in normals:
            zo = -nrm
            xo = np.cross(down, zo)
            xo /= np.linalg.norm(xo)
            Ro = np.stack([xo, np.cross(zo, xo), zo], axis=1)
            T_plate = RigidTransform(Ro, tip, "world", "obj")
            planes.append(plane((plate_mm, plate_mm), thickness_mm=6.0, T_world_obj=T_plate))
        out.append(CalibrationSetup(f.face_id, T, tuple(planes)))
    return out


# --------------------------------------------------------------------------- renders
def case_study_room(
    sim_rig: SimRig,
    flag: FlagModel,
    objects: Sequence[SceneObject],
    seed: int,
    *,
    realism: FlagRealism,
    clutter: bool = True,
) -> FlagRoom:
    """A :class:`~probescan.sim.flag_room.FlagRoom` holding ``objects`` (the part, or a plate)
    among the room's clutter, rendered once without noise."""
    rng = np.random.default_rng(seed)
    room = (clutter_objects(sim_rig, seed) if clutter else []) + list(objects)
    lighting = flag_lighting(sim_rig, rng)
    plates = tuple(
        render_signal(
            sim_rig,
            which,
            room,
            lighting,
            samples_per_side=realism.samples_per_side,
            refine_samples_per_side=realism.refine_samples_per_side,
        )
        for which in ("left", "right")
    )
    return FlagRoom(tuple(room), lighting, plates, seed)


def calibration_probe(flag: FlagModel, setup: CalibrationSetup, realism: FlagRealism):
    """The fixed probe of a calibration setup as scene objects (no hand: it is clamped)."""
    return probe_objects(flag, setup.T_world_flag, realism=realism)


def windowed_rig(
    sim_rig: SimRig, windows: tuple[tuple[int, int, int, int], tuple[int, int, int, int]]
) -> SimRig:
    """The rig with each camera reading out a window of its sensor, (x0, y0, x1, y1) end
    exclusive (:meth:`~probescan.camera.model.Camera.cropped`); the renders of this rig are
    those pixels of the full rig's (same rays, optics and sensor)."""
    cams = []
    for cam, win in zip(sim_rig.cameras, windows, strict=True):
        cams.append(dataclasses.replace(cam, camera=cam.camera.cropped(win)))
    stereo = StereoRig(cams[0].camera, cams[1].camera, sim_rig.stereo.T_right_left)
    return dataclasses.replace(sim_rig, stereo=stereo, left=cams[0], right=cams[1])


# ------------------------------------------------------------------ the fixture's plan
FIXTURE_TOLERANCES_MM = {"size": 0.05, "position": 0.1, "form": 0.05, "orientation": 0.05}
"""The drawing's tolerances of the fixture's characteristics: sizes +-0.05, the bore's
position 0.1 (diameter of the zone), flatness and perpendicularity 0.05."""


def fixture_inspection_plan(
    ids: dict[str, list[int] | list[list[int]]], T_world_rig: RigidTransform | None = None
) -> dict:
    """The fixture's inspection plan (the dict of a YAML plan file) for probed points whose
    ids are ``ids[label]`` (:data:`FEATURE_LABELS`): a list of ids, or a list of lists of
    the ids of each point's repeated presses (the feature gets ``average_repeats``).

    Datums A (the base's top), B (the stop's face), C (the jaw's inner face), the bore (a
    cylinder) and the slot (two parallel faces) are fitted by least squares; the part is
    aligned 3-2-1 on A, B and C; the characteristics of :data:`FIXTURE_TRUTH` are evaluated
    with the nominals of the design and :data:`FIXTURE_TOLERANCES_MM`. The datums' sides
    out of the material are the rig's directions in ``T_world_rig`` (default: the paper
    rig's, whose world is its left camera's frame, as a calibrated rig's is)."""
    if T_world_rig is None:
        sim_rig = paper_rig()
        T_world_rig = RigidTransform(rig_axes(sim_rig), sim_rig.convergence_point_world,
                                     "world", "rig")  # fmt: skip
    t = FIXTURE_TOLERANCES_MM

    def outward(v) -> list[float]:
        return [round(float(x), 9) for x in T_world_rig.rotate(np.asarray(v, float))]

    def points(**keys: str) -> dict:
        out = {key: [list(i) if isinstance(i, Sequence) else int(i) for i in ids[label]]
               for key, label in keys.items()}  # fmt: skip
        if any(isinstance(i, list) for v in out.values() for i in v):
            out["average_repeats"] = True
        return out

    return {
        "format": "probescan.inspection_plan",
        "version": 1,
        "features": [
            *({"name": k, "kind": "plane", **points(points=k), "outward": outward(v)}
              for k, v in (("A", [0, -1, 0]), ("B", [1, 0, 0]), ("C", [0, 0, 1]))),
            {"name": "bore", "kind": "cylinder", **points(points="bore"),
             "material": "outside"},
            {"name": "slot", "kind": "slot", **points(points_a="slot_a", points_b="slot_b"),
             "material": "outside"},
        ],
        "alignment": {"primary": "A", "secondary": "B", "tertiary": "C"},
        "characteristics": [
            {"name": "bore diameter", "type": "size", "feature": "bore",
             "nominal": FIXTURE_TRUTH["bore diameter"], "tolerance": t["size"]},
            {"name": "bore position", "type": "position", "feature": "bore",
             "nominal": list(BORE_NOMINAL_PART_MM), "tolerance": t["position"]},
            {"name": "slot width", "type": "size", "feature": "slot",
             "nominal": FIXTURE_TRUTH["slot width"], "tolerance": t["size"]},
            {"name": "flatness of A", "type": "flatness", "feature": "A",
             "tolerance": t["form"]},
            {"name": "flatness of B", "type": "flatness", "feature": "B",
             "tolerance": t["form"]},
            {"name": "B perpendicular to A", "type": "perpendicularity", "feature": "B",
             "datum": "A", "tolerance": t["orientation"]},
            {"name": "C perpendicular to A", "type": "perpendicularity", "feature": "C",
             "datum": "A", "tolerance": t["orientation"]},
        ],
    }  # fmt: skip
