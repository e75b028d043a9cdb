"""A new virtual world: the board's poses and the operator's probing plan, drawn once and
written down (``world.json``) so that every later command sees the same ones."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from probescan.devices.world import PlannedPress, Timing, World
from probescan.errors import InputError
from probescan.flag.model import nominal_flag
from probescan.sim import flag_probe
from probescan.sim.boards import PAPER_BOARD, board_poses_handheld
from probescan.sim.case_study import (
    FEATURE_PROBING,
    _Clearance,
    case_study_part,
    pivot_poses,
    probing_plan,
)
from probescan.sim.placement import place_among, random_orientations, upright_orientations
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
"""Orientations tried for a retake pose showing one face (as many as
:func:`~probescan.sim.case_study.place_probe` tries by default)."""

UPRIGHT_TRIES = 1500
"""Orientations of the upright probe tried for a retake on a feature of the fixture."""


def _aim_for_two_faces(sim_rig, flag, part, target, rng, clearance):
    """Another hand-held pose on ``target``'s point, two faces seen whole if one is found
    among :data:`TWO_FACE_TRIES` orientations (on a feature of the fixture: the probe
    upright, its tip turned into the surface), else one: the pose, and the random numbers
    drawn, of :func:`~probescan.sim.case_study.place_probe` trying them one at a time
    (:func:`~probescan.sim.placement.place_among`)."""
    p, n = target.p_world, target.normal_world
    if target.feature is None:
        R = random_orientations(rng, TWO_FACE_TRIES)
    else:
        toward = None if target.feature == "A" else -target.normal_world
        R = upright_orientations(part, rng, UPRIGHT_TRIES, toward)
    try:
        return place_among(sim_rig, flag, part, p, n, rng, R, clearance=clearance, min_faces=2)
    except ValueError:
        if target.feature is None:
            R = random_orientations(rng, ONE_FACE_TRIES)
        return place_among(sim_rig, flag, part, p, n, rng, R, clearance=clearance)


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
