"""The case study fixture's bore, slot and datum faces: their truth, and their inspection plan
on exact points and on the flag's projected corners."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from probescan.flag.model import nominal_flag
from probescan.geometry.transform import RigidTransform
from probescan.inspection.plan import evaluate_plan, plan_from_dict
from probescan.probe.measure import measure_tip
from probescan.probe.synthetic import observe_flag, visible_faces
from probescan.sim import case_study as cs
from probescan.sim.feature_study import sharp_calibration
from probescan.sim.probe_geometry import P_TIP_FLAG
from probescan.sim.rig import paper_rig

PLAN = cs.FEATURE_PROBING["quick"]


@pytest.fixture(scope="module")
def part():
    return cs.case_study_part(paper_rig())


def test_base_plate_mesh_is_the_plate_less_its_bore_and_slot():
    mesh = trimesh.Trimesh(*(lambda m: (m.vertices, m.faces))(cs._bored_block(
        cs.BORE_AXIS_MM, 18.0, cs.BORE_RADIUS_MM, (80.0, 92.0))))  # fmt: skip
    assert mesh.is_watertight and mesh.is_winding_consistent
    # the 256-gon's area is within 1e-4 of the circle's
    assert mesh.volume == pytest.approx(36 * 36 * 12 - np.pi * 144 * 12, rel=1e-4)
    base = cs.base_plate_mesh()
    (x0, x1), (y0, y1), (z0, z1) = cs.FIXTURE_BOXES_MM["base"]
    slot = np.diff(cs.SLOT_X_MM)[0] * np.diff(cs.SLOT_Z_MM)[0] * cs.SLOT_DEPTH_MM
    full = (x1 - x0) * (y1 - y0) * (z1 - z0)
    assert base.volume == pytest.approx(full - np.pi * 144 * 12 - slot, rel=1e-5)
    np.testing.assert_allclose(base.bounds, [[x0, y0, z0], [x1, y1, z1]])


def test_feature_points_lie_on_the_fixture_with_outward_normals(part):
    T = part.T_world_rig
    cand = cs.feature_candidates(PLAN, np.random.default_rng(3))
    assert {k: len(v) for k, v in cand.items()} == PLAN.counts
    for label, slots in cand.items():
        for slot in slots:
            for p_rig, n_rig in slot:
                p, n = T.apply(p_rig), T.rotate(n_rig)
                d = part.distance_mm(np.array([p, p + 0.5 * n, p - 0.5 * n]))
                assert abs(d[0]) < 1e-9, label
                assert d[1] == pytest.approx(0.5, abs=1e-9), label
                assert d[2] < 0, label
    bore = np.array([s[0][0] for s in cand["bore"]])
    r = np.hypot(bore[:, 0] - cs.BORE_AXIS_MM[0], bore[:, 2] - cs.BORE_AXIS_MM[1])
    np.testing.assert_allclose(r, cs.BORE_RADIUS_MM)
    # datum A spread over the face between the jaw and the hub, both sides of the bore
    a = np.array([s[0][0] for s in cand["A"]])
    assert np.ptp(a[:, 0]) > 150 and np.ptp(a[:, 2]) > 50
    b = np.array([s[0][0] for s in cand["B"]])
    assert np.ptp(b[:, 1]) > 12 and np.ptp(b[:, 2]) > 30


def _contacts(part, seed: int):
    """Each feature's first candidate points (world) and normals, ids from 1, grouped."""
    T = part.T_world_rig
    p, n, groups = [], [], {}
    for label, slots in cs.feature_candidates(PLAN, np.random.default_rng(seed)).items():
        for slot in slots:
            p.append(T.apply(slot[0][0]))
            n.append(T.rotate(slot[0][1]))
            groups.setdefault(label, []).append(len(p))
    return np.array(p), np.array(n), groups


def test_plan_on_exact_points_gives_the_truth(part):
    p, _, groups = _contacts(part, 0)
    plan = plan_from_dict(cs.fixture_inspection_plan(groups), "fixture")
    result = evaluate_plan(plan, p, ids=range(1, len(p) + 1), n_draws=0)
    for c in result.characteristics:
        assert c.measured == pytest.approx(cs.FIXTURE_TRUTH[c.spec.name], abs=1e-6), c.spec.name
        assert c.passed
    # the part frame: z up out of A, y from B into the stop, x from C into the jaw
    T, R = result.T_part_world, part.T_world_rig.R
    np.testing.assert_allclose(T.R, np.stack([R[:, 2], -R[:, 0], -R[:, 1]]), atol=1e-9)


def _upright_pose(part, flag, rig, p, n, rng) -> RigidTransform:
    """A flag pose with its tip at p, upright and its bent tip into the surface, a face in
    view of both cameras (no clearance search: the corners are projected, not rendered)."""
    for R in cs.upright_rotations(part, rng, 400, None if n @ part.T_world_rig.R[:, 1] < -0.9
                                  else -n):  # fmt: skip
        if -(R @ cs.D_TIP_FLAG) @ n < np.cos(np.radians(60.0)):
            continue
        T = RigidTransform(R, p - R @ P_TIP_FLAG, "world", "flag")
        if len(visible_faces(rig, flag, T)) >= 2:
            return T
    raise AssertionError(f"no pose at {p}")


def test_plan_on_projected_corners_meets_the_targets(part):
    """Corners with 0.025 px of noise (about what the renders give), the exact tip: the bore's
    diameter within 0.02 mm and inside 3 predicted std, datum A's and B's flatness and B's
    perpendicularity to A within 0.02 mm."""
    rig, flag = paper_rig().stereo, nominal_flag()
    rng = np.random.default_rng(5)
    p_true, n, groups = _contacts(part, 5)
    cal = sharp_calibration(flag, 0.001)
    p, cov = [], []
    for q, nrm in zip(p_true, n, strict=True):
        T = _upright_pose(part, flag, rig, q, nrm, rng)
        m = measure_tip(observe_flag(rig, flag, T, sigma_px=0.025, rng=rng), rig, flag, cal,
                        sigma_px=0.025)  # fmt: skip
        p.append(m.p_world)
        cov.append(m.cov)
    plan = plan_from_dict(cs.fixture_inspection_plan(groups), "fixture")
    result = evaluate_plan(plan, np.array(p), ids=range(1, len(p) + 1), cov=np.array(cov),
                           n_draws=10, rng=1)  # fmt: skip
    c = {r.spec.name: r for r in result.characteristics}
    e = c["bore diameter"].measured - cs.FIXTURE_TRUTH["bore diameter"]
    assert abs(e) < 0.02 and abs(e) < 3 * c["bore diameter"].uncertainty
    assert abs(c["slot width"].measured - cs.FIXTURE_TRUTH["slot width"]) < 0.02
    for name in ("flatness of A", "flatness of B", "B perpendicular to A"):
        assert 0 <= c[name].measured < 0.02, name
    # the position (zero on the true part) reads no more than the probing noise's own
    assert c["bore position"].measured < 2 * c["bore position"].noise_floor


def test_an_uncertainty_wider_than_the_tolerance_is_warned(part):
    p, _, groups = _contacts(part, 1)
    rng = np.random.default_rng(4)
    cov = np.tile(np.eye(3) * 0.05**2, (len(p), 1, 1))
    plan = plan_from_dict(cs.fixture_inspection_plan(groups), "fixture")
    result = evaluate_plan(plan, p + rng.normal(0, 0.05, p.shape), ids=range(1, len(p) + 1),
                           cov=cov, n_draws=12, rng=2)  # fmt: skip
    assert any(w.startswith("bore diameter: its uncertainty") for w in result.warnings)
    quiet = evaluate_plan(plan, p, ids=range(1, len(p) + 1), cov=cov / 1e4, n_draws=12, rng=2)
    assert not any("its uncertainty" in w for w in quiet.warnings)


def test_a_slots_perpendicularity_is_its_faces_zone_not_its_width(part):
    p, _, groups = _contacts(part, 0)
    d = cs.fixture_inspection_plan(groups)
    d["characteristics"].append({"name": "slot perpendicular to A", "type": "perpendicularity",
                                 "feature": "slot", "datum": "A", "tolerance": 0.05})  # fmt: skip
    ids = range(1, len(p) + 1)
    exact = evaluate_plan(plan_from_dict(d, "fixture"), p, ids=ids, n_draws=0)
    assert exact.characteristics[-1].measured == pytest.approx(0.0, abs=1e-9)
    # face b's highest point moved 0.01 mm into the slot: a zone of up to 0.01 mm
    q = p.copy()
    b = groups["slot_b"]
    k = b[int(np.argmax(q[np.array(b) - 1] @ -part.T_world_rig.R[:, 1]))] - 1
    q[k] += 0.01 * part.T_world_rig.R[:, 0] * -1
    moved = evaluate_plan(plan_from_dict(d, "fixture"), q, ids=ids, n_draws=0)
    assert 0.004 < moved.characteristics[-1].measured < 0.011
