"""A new virtual world: the board's poses and the operator's probing plan, drawn once and
written down (``world.json``) so that every later command sees the same ones."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.devices.world import PlannedPress, Timing, World
from probescan.errors import InputError
from probescan.flag.model import nominal_flag
from probescan.sim import flag_probe
from probescan.sim.boards import PAPER_BOARD, board_poses_handheld
from probescan.sim.case_study import (
    _AXIS_PTS,
    _AXIS_R,
    _MAX_CONTACT_DEG,
    _MIN_FACE_COS,
    D_TIP_FLAG,
    FEATURE_PROBING,
    _Clearance,
    case_study_part,
    pivot_poses,
    place_probe,
    probing_plan,
    upright_rotations,
)
from probescan.sim.probe_geometry import P_TIP_FLAG, prism_mesh
from probescan.sim.rig import paper_rig

Progress = Callable[[str, int, int], None]


def new_world(
    part: str = "case-study",
    *,
    binning: float = 1.0,
    scan_binning: float = 1.0,
    seed: int = 0,
    noise_scale: float = 1.0,
    realism: str = "quick",
    clutter: bool = False,
    board_views: int = 0,
    points: tuple[int, int] = (0, 0),
    poses: int = 0,
    pivot: int = 0,
    retakes: int = 0,
    features: str = "none",
    timing: Timing | None = None,
    progress: Progress | None = None,
) -> World:
    """A world with ``board_views`` board poses and a probing plan.

    Parameters
    ----------
    part : str
        One of :data:`~probescan.devices.world.PARTS`.
    binning : float
        Camera binning of the paper rig (1: 1600x1200).
    scan_binning : float
        The cameras' further binning in scans (the part, the tip calibration's plates).
    seed, noise_scale, realism, clutter, timing
        As the :class:`~probescan.devices.world.World` fields.
    board_views : int
        Hand-held board poses (a camera calibration's presses).
    points : (int, int)
        The case study's plan: points on the blade's face the scanner sees, and on the
        fixture's undercut (:func:`~probescan.sim.case_study.probing_plan`).
    poses : int
        Hand-held probe poses across the working volume, not touching anything
        (:func:`~probescan.sim.flag_probe.probe_poses`), after the plan's points.
    pivot : int
        Presses of the probe pivoting about its tip seated in a divot of the case study's
        fixture (:func:`~probescan.sim.case_study.pivot_poses`), one face in view.
    retakes : int
        Alternate poses of each plan point, for the retakes of a refused press: the
        operator tilts the probe until two faces of the flag are seen whole (one face's
        predicted tip std is above the probing limit), or failing that one.
    features : str
        ``none``, or the plan (``quick``, ``full``: :data:`~probescan.sim.case_study.
        FEATURE_PROBING`) by which the fixture's datums, bore and slot are probed after
        the blade and the undercut, each press labelled with its feature.

    Raises
    ------
    InputError
        A bad part or count, or a plan that cannot be placed (the message says why).
    """
    if min(board_views, poses, pivot, retakes, *points) < 0:
        raise InputError("world", "counts must be zero or positive")
    if features != "none" and features not in FEATURE_PROBING:
        raise InputError("--features", f"not one of none, {', '.join(FEATURE_PROBING)}: "
                         f"{features!r}")  # fmt: skip
    if (any(points) or pivot or features != "none") and part != "case-study":
        raise InputError("--points", "the probing plan's points and the pivot's divot are on "
                         "the case study's part")  # fmt: skip
    world = World(part=part, binning=binning, scan_binning=scan_binning, seed=seed,
                  noise_scale=noise_scale,
                  realism=realism, clutter=clutter, timing=timing or Timing())  # fmt: skip
    sim_rig = paper_rig(binning=binning)
    flag = nominal_flag()
    boards = ()
    if board_views:
        _tick(progress, "board poses", 0, 1)
        boards = tuple(board_poses_handheld(sim_rig, PAPER_BOARD, board_views, seed))
        _tick(progress, "board poses", 1, 1)
    plan: list[PlannedPress] = []
    if any(points) or features != "none":
        if binning != 1.0:
            raise InputError("--points", "the probing plan is made on the full-size rig "
                             "(binning 1)")  # fmt: skip
        _tick(progress, "probing plan", 0, 1)
        try:
            targets = probing_plan(sim_rig, flag, case_study_part(sim_rig),
                                   n_visible=points[0], n_hidden=points[1],
                                   features=FEATURE_PROBING.get(features), seed=seed)  # fmt: skip
        except ValueError as exc:
            raise InputError("--points", str(exc)) from None
        _tick(progress, "probing plan", 1, 1)
        part_ = case_study_part(sim_rig)
        rng = np.random.default_rng(seed + 313)
        clearance = _Clearance(part_)  # one for every retake pose (its trees built once)
        for i, t in enumerate(targets):
            alternates = []
            for _ in range(retakes):
                pose = _aim_for_two_faces(sim_rig, flag, part_, t, rng, clearance)
                alternates.append(_press(pose, feature=t.feature))
            plan.append(_press(t.pose, t.p_world, t.normal_world, t.hidden, tuple(alternates),
                               t.feature))  # fmt: skip
            _tick(progress, "retake poses", i + 1, len(targets))
    if poses:
        for pose in flag_probe.probe_poses(sim_rig, flag, poses, seed=seed):
            plan.append(_press(pose))
    pivots = ()
    if pivot:
        part_ = case_study_part(sim_rig)
        up = -part_.T_world_rig.R[:, 1]
        try:
            found = pivot_poses(sim_rig, flag, part_, pivot, seed=seed)
            pivots = tuple(_press(p, p.p_tip_world, up) for p in found)
        except ValueError as exc:
            raise InputError("--pivot", str(exc)) from None
    fields = {**_fields(world), "board_poses": boards, "plan": tuple(plan), "pivot": pivots}
    return World(**fields)


def _fields(world: World) -> dict:
    return {k: getattr(world, k) for k in World.__dataclass_fields__}


TWO_FACE_TRIES = 4000
"""Orientations tried for a retake pose showing two faces before one face is enough."""

ONE_FACE_TRIES = 4000
"""Orientations tried for a retake pose showing one face (:func:`place_probe`'s default)."""

UPRIGHT_TRIES = 1500
"""Orientations of the upright probe tried for a retake on a feature of the fixture."""

UPRIGHT_TILT_DEG = 45.0
"""Their largest tilt (:func:`upright_rotations`' default)."""

_CHUNK = 16
"""Orientations passing the vectorised tests handed to :func:`place_probe` at a time."""

_WIDE_MM = 20.0
"""The probe's axis points whose clearance is wider (the prism's) are searched apart."""

_SLACK = 1e-6
"""How far (cosines, pixels, mm) past its limit a vectorised test still lets an
orientation through: :func:`place_probe` tests each one exactly again."""


def _aim_for_two_faces(sim_rig, flag, part, target, rng, clearance):
    """Another hand-held pose on ``target``'s point, two faces seen whole if one is found
    among :data:`TWO_FACE_TRIES` orientations (on a feature of the fixture: the probe
    upright, its tip turned into the surface), else one.

    The pose, and the random numbers drawn, are those of :func:`place_probe` trying the
    same orientations one at a time: they are drawn alike, the tests that draw nothing
    (the tip's contact angle, the prism in both images, the faces towards both cameras,
    the probe's axis clear of the part) are run on all of them at once with a little
    slack, and :func:`place_probe` tries the orientations left, in their order.
    """
    p, n = target.p_world, target.normal_world
    if target.feature is None:
        R = Rotation.random(TWO_FACE_TRIES, random_state=rng).as_matrix()
        two = (R, lambda idx: R[idx])
    else:
        toward = None if target.feature == "A" else -target.normal_world
        two = _upright(part, rng, UPRIGHT_TRIES, toward)
    try:
        return _place(sim_rig, flag, part, p, n, rng, clearance, *two, min_faces=2)
    except ValueError:
        if target.feature is None:
            R = Rotation.random(ONE_FACE_TRIES, random_state=rng).as_matrix()
            two = (R, lambda idx: R[idx])
        return _place(sim_rig, flag, part, p, n, rng, clearance, *two, min_faces=1)


def _place(sim_rig, flag, part, p_world, normal_world, rng, clearance, R_near, exact, *,
           min_faces):  # fmt: skip
    """:func:`place_probe` over the orientations ``exact(indices)`` (K, 3, 3), in order,
    skipping those that ``R_near`` (K, 3, 3: the same to rounding) fails by the tests
    that draw no random number."""
    keep = np.flatnonzero(_may_pass(sim_rig, flag, p_world, normal_world, R_near, min_faces))
    for start in range(0, len(keep), _CHUNK):
        idx = keep[start:start + _CHUNK]
        idx = idx[_axis_clear(clearance, R_near[idx], p_world)]
        if len(idx):
            try:
                return place_probe(sim_rig, flag, part, p_world, normal_world, rng,
                                   clearance=clearance, rotations=exact(idx),
                                   min_faces=min_faces)  # fmt: skip
            except ValueError:
                continue
    # none left: place_probe's own failure
    return place_probe(sim_rig, flag, part, p_world, normal_world, rng, clearance=clearance,
                       rotations=np.empty((0, 3, 3)), min_faces=min_faces)  # fmt: skip


def _may_pass(sim_rig, flag, p_world, normal_world, R, min_faces) -> np.ndarray:
    """(K,) bool: the flag orientations ``R`` (K, 3, 3) with the tip at ``p_world`` that
    may pass :func:`place_probe`'s contact angle, prism-in-view and faces tests."""
    cos_contact = np.cos(np.radians(_MAX_CONTACT_DEG))
    ok = -(R @ D_TIP_FLAG) @ np.asarray(normal_world, float) >= cos_contact - _SLACK
    t = p_world - R @ P_TIP_FLAG  # (K, 3)
    prism = prism_mesh(flag.side_mm, flag.height_mm).vertices
    p = np.einsum("kij,mj->kmi", R, prism) + t[:, None]  # (K, M, 3)
    margin = 20.0 - _SLACK
    for cam in sim_rig.cameras:
        p_cam = cam.T_world_cam.inverse().apply(p.reshape(-1, 3)).reshape(p.shape)
        with np.errstate(invalid="ignore"):
            q = cam.camera.project(p_cam.reshape(-1, 3)).reshape(*p.shape[:2], 2)
            w, h = cam.camera.image_size
            inside = ((q[..., 0] >= margin) & (q[..., 1] >= margin)
                      & (q[..., 0] <= w - 1 - margin) & (q[..., 1] <= h - 1 - margin))  # fmt: skip
        ok &= np.all((p_cam[..., 2] > 400.0 - _SLACK) & inside, axis=1)
    faces = np.zeros(len(R), int)
    for f in flag.faces:
        n = R @ f.normal_flag
        c = R @ f.p_flag.mean(axis=0) + t
        seen = np.ones(len(R), bool)
        for cam in sim_rig.cameras:
            v = cam.T_world_cam.t - c
            seen &= np.einsum("ki,ki->k", n, v) / np.linalg.norm(v, axis=1) > _MIN_FACE_COS - _SLACK
        faces += seen
    return ok & (faces >= min_faces)


def _axis_clear(clearance, R, p_world) -> np.ndarray:
    """(K,) bool: the orientations ``R`` (K, 3, 3) whose probe axis may be clear of the
    part (:func:`place_probe`'s test: each point farther than its radius and 1 mm)."""
    t = p_world - R @ P_TIP_FLAG
    p = np.einsum("kij,mj->kmi", R, _AXIS_PTS) + t[:, None]  # (K, M, 3)
    margin = _AXIS_R + 1.0
    d = clearance.part.fixture_distance_mm(p.reshape(-1, 3)).reshape(len(R), -1)
    for group in (margin > _WIDE_MM, margin <= _WIDE_MM):  # a bounded query each: far quicker
        q = p[:, group].reshape(-1, 3)
        d_part, _ = clearance.tree.query(q, distance_upper_bound=float(margin[group].max()))
        d[:, group] = np.minimum(d[:, group], d_part.reshape(len(R), -1))
    return np.all(d >= margin - _SLACK, axis=1)


def _upright(part, rng, n, toward):
    """:func:`upright_rotations` ``(part, rng, n, toward)`` drawn alike: ``(R_near,
    exact)``, the orientations (n, 3, 3) to rounding, computed at once, and
    ``exact(indices)``, those of the indices as :func:`upright_rotations` computes them
    (from the generator's state at each one's draws)."""
    states, heading, axis, tilt = [], np.empty(n), np.empty((n, 3)), np.empty(n)
    for i in range(n):  # upright_rotations' draws, in its order
        states.append(rng.bit_generator.state)
        heading[i] = rng.uniform(0, 2 * np.pi) if toward is None else rng.uniform(-25, 25)
        axis[i] = rng.normal(size=3)
        tilt[i] = rng.uniform()
    up = -part.T_world_rig.R[:, 1]
    if toward is None:
        h = part.T_world_rig.rotate(np.stack([np.cos(heading), 0 * heading, np.sin(heading)], 1))
    else:
        h = Rotation.from_rotvec(up * np.radians(heading)[:, None]).apply(toward)
    h = h - (h @ up)[:, None] * up
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    R0 = np.stack([h, np.cross(up, h), np.broadcast_to(up, h.shape)], axis=2)
    angle = np.radians(UPRIGHT_TILT_DEG) * np.sqrt(tilt)
    rotvec = axis / np.linalg.norm(axis, axis=1, keepdims=True) * angle[:, None]
    R_near = Rotation.from_rotvec(rotvec).as_matrix() @ R0

    def exact(idx):
        out = np.empty((len(idx), 3, 3))
        for j, i in enumerate(idx):
            g = np.random.Generator(type(rng.bit_generator)())
            g.bit_generator.state = states[i]
            out[j] = upright_rotations(part, g, 1, toward, UPRIGHT_TILT_DEG)[0]
        return out

    return R_near, exact


def _press(pose, p_contact=None, normal=None, hidden=False, alternates=(),
           feature=None) -> PlannedPress:  # fmt: skip
    g = pose.grip
    return PlannedPress(
        pose.T_world_flag,
        (float(g.azimuth_deg), float(g.thumb_top_mm), float(g.forearm_drop_deg)),
        float(pose.skin_albedo),
        np.asarray(pose.tremor_direction, float),
        np.asarray(pose.tremor_axis, float),
        None if p_contact is None else np.asarray(p_contact, float),
        None if normal is None else np.asarray(normal, float),
        bool(hidden),
        alternates,
        feature,
    )


def _tick(progress: Progress | None, step: str, done: int, total: int) -> None:
    if progress is not None:
        progress(step, done, total)
