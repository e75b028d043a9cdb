"""Probed features on the virtual rig: a block with a ball tip, and the case study's fixture.

The block (80 x 40 x 20 mm, the part frame's origin at a corner of its top face A, the
material at z < 0, y > 0, x > 0) stands about 700 mm in front of the paper rig, its top
turned towards the cameras. Every contact is probed by the tracked probe: the ball's
centre one radius off the surface, the stylus leaning out of the material, the flag
turned until a face shows to both cameras; the flag's corners are projected with pixel
noise and :func:`probescan.probe.measure.measure_tip` gives each centre with its
covariance, as a real acquisition would. :func:`block_plan` is the inspection plan of the
drawing (bore diameter, position and perpendicularity to A, flatness of A, B square to A,
the slot's width and distance from C); :func:`run_block_study` evaluates it with the
measured points and gives each characteristic beside its truth.

The case study's fixture (:mod:`probescan.sim.case_study`: datum A on the base, datum B on
a stop, datum C on the jaw's inner face, a 24 mm bore and a 16 mm slot in the base) is
probed by the plan of :func:`~probescan.sim.case_study.feature_targets` with the sharp bent
tip (B's and C's points pressed several times, averaged by the plan);
:func:`run_fixture_study` measures each press from the flag's projected corners with
pixel noise and a tip calibration whose error per face is drawn from its own covariance
(the rig is the true one), takes a press again with the probe held another way while it
is refused (as the operator does on the live feedback), and evaluates
:func:`~probescan.sim.case_study.fixture_inspection_plan`: its Monte-Carlo counts each
face's calibration error as the truth has it, one error shared by the presses through
that face (their sensitivities, :class:`~probescan.inspection.shared_errors.SharedErrors`),
or, with ``shared_errors=False``, as independent between presses. :func:`rendered_presses`
renders presses of the plan instead, for the corner noise the renderer really gives.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from probescan.camera.model import StereoRig
from probescan.errors import EstimationError
from probescan.flag.detect import detect_faces
from probescan.flag.model import FlagModel
from probescan.geometry.transform import RigidTransform
from probescan.inspection.plan import evaluate_plan, plan_from_dict
from probescan.inspection.shared_errors import SharedErrors
from probescan.probe.measure import measure_tip, measure_tip_from_detections
from probescan.probe.synthetic import observe_flag, pose_with_tip_at, visible_faces
from probescan.probe.tip_calibration import (
    FaceTipCalibration,
    ProbeCalibration,
    TipSpec,
    calibrate_probe,
)
from probescan.sim import flag as sim_flag
from probescan.sim import flag_probe
from probescan.sim.case_study import (
    FIXTURE_TRUTH,
    FeatureProbing,
    ProbingTarget,
    case_study_part,
    case_study_room,
    feature_targets,
    fixture_inspection_plan,
    place_probe,
    upright_rotations,
)
from probescan.sim.probe_geometry import P_TIP_FLAG
from probescan.sim.rig import SimRig

TIP_FLAG = np.array([0.0, 0.0, -160.0])
"""The ball's centre in the flag frame: 160 mm below the top face, on the prism's axis."""
BALL_RADIUS_MM = 1.5
BORE = (30.0, 20.0, 10.0)  # centre x, y and radius, part frame
SLOT = (60.0, 6.0)  # middle x and half width
TRUTH = {"bore diameter": 20.0, "bore position": 0.0, "bore perpendicular to A": 0.0,
         "flatness of A": 0.0, "B perpendicular to A": 0.0, "slot width": 12.0,
         "slot from C": SLOT[0]}  # fmt: skip


def block_pose(tilt_deg: float = 35.0) -> RigidTransform:
    """``T_world_part``: the top face turned up (world -y) and towards the cameras."""
    z = np.array([0.0, -np.cos(np.radians(tilt_deg)), -np.sin(np.radians(tilt_deg))])
    x = np.array([1.0, 0.0, 0.0])
    R = np.column_stack([x, np.cross(z, x), z])
    return RigidTransform(R, np.array([-40.0, 110.0, 690.0]), "world", "part")


def _contacts(rng: np.random.Generator, n_bore: int) -> tuple[dict[str, np.ndarray], dict]:
    """Contact points and outward normals (part frame) of each probed feature."""
    xy = rng.uniform([5, 5], [75, 35], (12, 2))
    xz = rng.uniform([5, -18], [75, -4], (8, 2))
    yz = rng.uniform([5, -18], [35, -4], (5, 2))
    t = np.linspace(0, 2 * np.pi, n_bore, endpoint=False) + rng.uniform(0, 0.2)
    z = np.resize([-4.0, -10.0, -16.0], n_bore)
    ys, zs = rng.uniform(5, 35, (2, 6)), rng.uniform(-8, -3, (2, 6))
    out = {
        "A": (np.column_stack([xy, np.zeros(12)]), np.array([0, 0, 1.0])),
        "B": (np.column_stack([xz[:, 0], np.zeros(8), xz[:, 1]]), np.array([0, -1.0, 0])),
        "C": (np.column_stack([np.zeros(5), yz[:, 0], yz[:, 1]]), np.array([-1.0, 0, 0])),
        "bore": (np.column_stack([BORE[0] + BORE[2] * np.cos(t), BORE[1] + BORE[2] * np.sin(t),
                                  z]), -np.column_stack([np.cos(t), np.sin(t), 0 * t])),
        "slot_a": (np.column_stack([np.full(6, SLOT[0] - SLOT[1]), ys[0], zs[0]]),
                   np.array([1.0, 0, 0])),
        "slot_b": (np.column_stack([np.full(6, SLOT[0] + SLOT[1]), ys[1], zs[1]]),
                   np.array([-1.0, 0, 0])),
    }  # fmt: skip
    groups, start = {}, 1
    for name, (p, _) in out.items():
        groups[name] = list(range(start, start + len(p)))
        start += len(p)
    return out, groups


def exact_calibration(flag: FlagModel, std_mm: float = 0.002) -> ProbeCalibration:
    """Every face's ball-tip calibration at the true centre, with ``std_mm`` per axis."""
    faces = []
    for face in flag.faces:
        cov = np.eye(3) * std_mm**2
        p_face = face.T_flag_face.inverse().apply(TIP_FLAG)
        faces.append(FaceTipCalibration(face.face_id, "three_planes", p_face, cov,
                                        TIP_FLAG.copy(), cov, 0.0, (), 60.0, 0))  # fmt: skip
    return calibrate_probe(faces, flag, tip=TipSpec("ball", BALL_RADIUS_MM))


def _stylus(normal_world: np.ndarray, up_world: np.ndarray, rng) -> np.ndarray:
    """A stylus direction out of the material: between the surface normal and the part's up,
    within 20 deg of random."""
    d = normal_world + 1.5 * up_world
    d /= np.linalg.norm(d)
    tilt = Rotation.from_rotvec(rng.normal(0, np.radians(8.0), 3)).as_matrix()
    return tilt @ d


def probe_block(
    rig: StereoRig,
    flag: FlagModel,
    calibration: ProbeCalibration,
    rng: np.random.Generator,
    *,
    sigma_px: float = 0.1,
    n_bore: int = 24,
) -> tuple[np.ndarray, np.ndarray, list[int], dict[str, list[int]], RigidTransform]:
    """The measured ball centres (N, 3), their covariances (N, 3, 3), ids, groups, pose."""
    T = block_pose()
    contacts, groups = _contacts(rng, n_bore)
    up = T.rotate([0.0, 0.0, 1.0])
    p_out, cov_out = [], []
    for name, (p_part, n_part) in contacts.items():
        n_part = np.broadcast_to(n_part, p_part.shape)
        for q, n in zip(p_part, n_part, strict=True):
            n_world = T.rotate(n)
            centre = T.apply(q) + BALL_RADIUS_MM * n_world
            for _ in range(200):
                pose = pose_with_tip_at(centre, TIP_FLAG, _stylus(n_world, up, rng),
                                        rng.uniform(0, 2 * np.pi))  # fmt: skip
                if len(visible_faces(rig, flag, pose)) >= 2:
                    break
            else:
                raise RuntimeError(f"no flag pose shows two faces for a point of {name}")
            obs = observe_flag(rig, flag, pose, sigma_px=sigma_px, rng=rng)
            m = measure_tip(obs, rig, flag, calibration, sigma_px=sigma_px)
            p_out.append(m.p_world)
            cov_out.append(m.cov)
    n = len(p_out)
    return np.array(p_out), np.array(cov_out), list(range(1, n + 1)), groups, T


def block_plan(groups: dict[str, list[int]], T_world_part: RigidTransform) -> dict[str, Any]:
    """The block's inspection plan (the dict of a YAML plan file)."""
    out = {k: T_world_part.rotate(v).tolist()
           for k, v in (("A", [0, 0, 1.0]), ("B", [0, -1.0, 0]), ("C", [-1.0, 0, 0]))}  # fmt: skip
    return {
        "features": [
            {"name": "A", "kind": "plane", "points": groups["A"], "outward": out["A"]},
            {"name": "B", "kind": "plane", "points": groups["B"], "outward": out["B"]},
            {"name": "C", "kind": "plane", "points": groups["C"], "outward": out["C"]},
            {"name": "bore", "kind": "cylinder", "points": groups["bore"], "material": "outside"},
            {
                "name": "slot",
                "kind": "slot",
                "points_a": groups["slot_a"],
                "points_b": groups["slot_b"],
                "material": "outside",
            },
        ],  # fmt: skip
        "alignment": {"primary": "A", "secondary": "B", "tertiary": "C"},
        "characteristics": [
            {
                "name": "bore diameter",
                "type": "size",
                "feature": "bore",
                "nominal": 20.0,
                "tolerance": 0.05,
            },
            {
                "name": "bore position",
                "type": "position",
                "feature": "bore",
                "nominal": [BORE[0], BORE[1], 0.0],
                "tolerance": 0.1,
            },
            {
                "name": "bore perpendicular to A",
                "type": "perpendicularity",
                "feature": "bore",
                "datum": "A",
                "tolerance": 0.05,
            },
            {"name": "flatness of A", "type": "flatness", "feature": "A", "tolerance": 0.05},
            {
                "name": "B perpendicular to A",
                "type": "perpendicularity",
                "feature": "B",
                "datum": "A",
                "tolerance": 0.05,
            },
            {
                "name": "slot width",
                "type": "size",
                "feature": "slot",
                "nominal": 12.0,
                "tolerance": 0.05,
            },
            {
                "name": "slot from C",
                "type": "distance",
                "features": ["C", "slot"],
                "nominal": SLOT[0],
                "tolerance": 0.1,
            },
        ],  # fmt: skip
    }


@dataclass(frozen=True)
class StudyRow:
    """One characteristic of one seed: measured, its uncertainty (k = 1), the truth, the
    noise floor (what a perfect part reads, for form, orientation and position)."""

    seed: int
    name: str
    measured: float
    uncertainty: float
    truth: float
    point_std_mm: float
    noise_floor: float

    @property
    def error(self) -> float:
        return self.measured - self.truth


def run_block_study(
    rig: StereoRig, flag: FlagModel, seeds, *, sigma_px: float = 0.1, n_draws: int = 60
) -> list[StudyRow]:
    """Probe the block and evaluate its plan at each seed; the rows of every characteristic."""
    cal = exact_calibration(flag)
    rows = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        p, cov, ids, groups, T = probe_block(rig, flag, cal, rng, sigma_px=sigma_px)
        result = evaluate_plan(plan_from_dict(block_plan(groups, T), "block plan"), p, ids=ids,
                               cov=cov, tip_radius_mm=BALL_RADIUS_MM, n_draws=n_draws,
                               rng=seed)  # fmt: skip
        std = float(np.mean(np.sqrt(np.einsum("nii->n", cov))))
        for c in result.characteristics:
            rows.append(StudyRow(seed, c.spec.name, c.measured, c.uncertainty,
                                 TRUTH[c.spec.name], std, c.noise_floor))  # fmt: skip
    return rows


# ------------------------------------------------------------------ the case study's fixture
MAX_TAKES = 7
"""Presses of one point at most: the first and six retakes, as the demo's operator."""


def sharp_calibration(
    flag: FlagModel, std_mm: float, rng: np.random.Generator | None = None
) -> ProbeCalibration:
    """Every face's sharp-tip calibration with covariance ``std_mm``^2 per axis, at the true
    tip moved by an error drawn from that covariance (``rng``; None: at the true tip)."""
    faces = []
    for face in flag.faces:
        cov = np.eye(3) * max(std_mm, 1e-6) ** 2
        err = np.zeros(3) if rng is None else rng.normal(0.0, std_mm, 3)
        p_flag = P_TIP_FLAG + err
        p_face = face.T_flag_face.inverse().apply(p_flag)
        faces.append(FaceTipCalibration(face.face_id, "three_planes", p_face, cov,
                                        p_flag, cov, 0.0, (), 60.0, 0))  # fmt: skip
    return calibrate_probe(faces, flag, tip=TipSpec("sharp", 0.0))


def _groups(targets: list[ProbingTarget], probing: FeatureProbing) -> dict[str, list]:
    """The ids (from 1, in order) of each feature's points; of a feature pressed several
    times a point, a list of each point's presses."""
    out: dict[str, list] = {}
    for k, t in enumerate(targets):
        ids = out.setdefault(t.feature, [])
        if probing.presses(t.feature) == 1:
            ids.append(k + 1)
        elif ids and np.array_equal(targets[k - 1].p_world, t.p_world):
            ids[-1].append(k + 1)
        else:
            ids.append([k + 1])
    return out


def probe_fixture(
    sim_rig: SimRig,
    flag: FlagModel,
    targets: list[ProbingTarget],
    calibration: ProbeCalibration,
    rng: np.random.Generator,
    *,
    sigma_px: float,
) -> tuple[np.ndarray, np.ndarray, list[int], SharedErrors]:
    """Each target's tip measured from projected corners (``sigma_px`` noise, the noise
    estimated from the fit's residuals as on images), a refused press taken again with
    the probe held another way (at most :data:`MAX_TAKES` presses): the points (N, 3),
    covariances (N, 3, 3), the presses each took, and the points' shared errors (each
    face's tip calibration).

    Raises
    ------
    RuntimeError
        A point refused at every press.
    """
    part = case_study_part(sim_rig)
    p_out, cov_out, takes, sens, covs = [], [], [], [], {}
    for t in targets:
        pose = t.pose.T_world_flag
        for take in range(MAX_TAKES):
            if take:
                R = upright_rotations(part, rng, 1500, None if t.feature == "A"
                                       else -t.normal_world)  # fmt: skip
                pose = place_probe(sim_rig, flag, part, t.p_world, t.normal_world, rng,
                                   rotations=R).T_world_flag  # fmt: skip
            obs = observe_flag(sim_rig.stereo, flag, pose, sigma_px=sigma_px, rng=rng)
            try:
                m = measure_tip(obs, sim_rig.stereo, flag, calibration)
            except EstimationError:
                continue
            if m.accepted:
                break
        else:
            raise RuntimeError(f"point {t.index} ({t.feature}) refused at {MAX_TAKES} presses")
        p_out.append(m.p_world)
        cov_out.append(m.cov)
        takes.append(take + 1)
        sens.append({name: e.sensitivity for name, e in m.shared_errors.items()})
        covs.update({name: e.cov for name, e in m.shared_errors.items()})
    shared = SharedErrors.from_sensitivities(sens, covs)
    return np.array(p_out), np.array(cov_out), takes, shared


def run_fixture_study(
    sim_rig: SimRig,
    flag: FlagModel,
    seeds,
    probing: FeatureProbing,
    *,
    sigma_px: float,
    calibration_std_mm: float,
    n_draws: int = 60,
    shared_errors: bool = True,
) -> tuple[list[StudyRow], list[int], list[tuple[int, str]]]:
    """The fixture's plan probed and evaluated at each seed (module doc): its rows, the
    presses each point took, and the seeds left out with the reason (a point refused at
    every press: its tip std over the operator's limit however the probe was held).
    ``shared_errors``: the Monte-Carlo draws one calibration error per face for all its
    presses (as the truth has it); False: each press's whole covariance independently."""
    rows, takes, left_out = [], [], []
    part = case_study_part(sim_rig)
    for seed in seeds:
        rng = np.random.default_rng(seed)
        targets = feature_targets(sim_rig, flag, part, probing, rng)
        cal = sharp_calibration(flag, calibration_std_mm, rng)
        try:
            p, cov, took, shared = probe_fixture(sim_rig, flag, targets, cal, rng,
                                                 sigma_px=sigma_px)  # fmt: skip
        except RuntimeError as exc:
            left_out.append((seed, str(exc)))
            continue
        takes += took
        ids = list(range(1, len(p) + 1))
        plan = plan_from_dict(fixture_inspection_plan(_groups(targets, probing)), "fixture plan")
        result = evaluate_plan(plan, p, ids=ids, cov=cov, n_draws=n_draws, rng=seed,
                               shared=shared if shared_errors else None)  # fmt: skip
        std = float(np.mean(np.sqrt(np.einsum("nii->n", cov))))
        for c in result.characteristics:
            rows.append(StudyRow(seed, c.spec.name, c.measured, c.uncertainty,
                                 FIXTURE_TRUTH[c.spec.name], std, c.noise_floor))  # fmt: skip
    return rows, takes, left_out


@dataclass(frozen=True)
class RenderedPress:
    """One rendered press of the fixture's plan, measured with the true rig and tip.

    ``sigma_px``: the corner noise each pose fit estimated from its residuals (one per
    pose: joint or per face); ``error_mm`` (3,): measured minus true contact point;
    ``error_normal_mm``: its component along the surface normal; ``std_mm``,
    ``std_normal_mm``: the predicted 3-D std and the predicted std along the normal."""

    index: int
    feature: str
    faces: tuple[int, ...]
    sigma_px: tuple[float, ...]
    error_mm: np.ndarray
    error_normal_mm: float
    std_mm: float
    std_normal_mm: float
    accepted: bool


def rendered_presses(
    sim_rig: SimRig, flag: FlagModel, probing: FeatureProbing, seed: int, n: int
) -> list[RenderedPress]:
    """The first ``n`` presses of the fixture's plan rendered (the case study's quick
    renders, the room without clutter) and measured from the detected faces with the true
    rig and an exact tip calibration; a press with no face in both images is left out."""
    part = case_study_part(sim_rig)
    targets = feature_targets(sim_rig, flag, part, probing, np.random.default_rng(seed))[:n]
    cal = sharp_calibration(flag, 0.0)
    room = case_study_room(sim_rig, flag, part.scene_objects, seed + 29, realism=flag_probe.QUICK,
                           clutter=False)  # fmt: skip
    out = []
    for t in targets:
        left, right = sim_flag.render_probe_images(
            sim_rig, flag, t.pose, room, seed=seed * 7919 + 5000 + t.index,
            realism=flag_probe.QUICK, near=part.scene_objects, threads=False,
        )  # fmt: skip
        try:
            m = measure_tip_from_detections(detect_faces(left, flag), detect_faces(right, flag),
                                            sim_rig.stereo, flag, cal)  # fmt: skip
        except EstimationError:
            continue
        e = m.p_world - t.p_world
        n_w = t.normal_world
        out.append(RenderedPress(t.index, t.feature, m.face_ids,
                                 tuple(p.sigma_px_estimated for p in m.poses), e,
                                 float(e @ n_w), m.std_mm, float(np.sqrt(n_w @ m.cov @ n_w)),
                                 m.accepted))  # fmt: skip
    return out
