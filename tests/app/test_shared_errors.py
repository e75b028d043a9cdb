"""The probed points' shared errors in the session journal: written with each tip, read back
with their sources' covariances from the session's calibration files; an older journal
without them inspects as before, with one warning."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from probescan.app.inspect import inspect_session
from probescan.app.probe_session import TipOutcome, journal_tip, load_measurer
from probescan.app.shared_errors import read_shared_errors
from probescan.camera.rig_covariance import RigCovariance, rig_parameter_names
from probescan.flag.model import nominal_flag
from probescan.inspection.plan import evaluate_plan, plan_from_dict
from probescan.io.probe import write_probe_calibration
from probescan.io.rig import save_rig
from probescan.io.rig_covariance import KEY, covariance_to_dict
from probescan.probe.measure import MeasureLimits, measure_tip
from probescan.probe.synthetic import observe_flag, random_flag_pose, visible_faces
from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe
from probescan.session.journal import RawFrame, Session
from probescan.sim.rig import paper_rig

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "inspection"))
from plan_scene import BALL, plan_dict, probed_block  # noqa: E402

TIP_FLAG = np.array([0.0, 0.0, -160.0])
FRAMES = [RawFrame(cam, np.zeros((8, 8), np.uint8)) for cam in ("left", "right")]


def _files(tmp_path, rig, flag):
    """probe.json (each face its own covariance) and rig.json with a 24-parameter
    covariance."""
    faces = []
    for face in flag.faces:
        cov = np.diag([1.0, 2.0, 3.0]) * (0.003 + 0.0005 * face.face_id) ** 2
        faces.append(FaceTipCalibration(face.face_id, "three_planes",
                                        face.T_flag_face.inverse().apply(TIP_FLAG), cov,
                                        TIP_FLAG.copy(), cov, 0.0, (), 60.0, 0))  # fmt: skip
    write_probe_calibration(tmp_path / "probe.json", calibrate_probe(faces, flag))
    names = tuple(rig_parameter_names(rig))
    rng = np.random.default_rng(1)
    scale = np.r_[np.full(8, 0.3), np.full(3, 2e-5), np.full(3, 0.01),
                  np.full(len(names) - 14, 1e-4)]  # fmt: skip
    A = rng.normal(size=(len(names), len(names))) * scale[:, None]
    cov = RigCovariance(names, A @ A.T / len(names), 0.05, 1000, 100)
    save_rig(tmp_path / "rig.json", rig, metadata={KEY: covariance_to_dict(cov)})
    return tmp_path / "probe.json", tmp_path / "rig.json"


def _pose_with_face(rig, flag, rng, face_id):
    for _ in range(2000):
        T = random_flag_pose(rig, rng, tilt_deg=40.0)
        if face_id in visible_faces(rig, flag, T):
            return T
    raise AssertionError("no pose shows that face")


def test_journalled_sensitivities_give_each_point_its_shared_part_and_their_correlation(tmp_path):
    rig, flag = paper_rig().stereo, nominal_flag()
    probe_json, rig_json = _files(tmp_path, rig, flag)
    measurer = load_measurer(probe_json, rig_json)
    rng = np.random.default_rng(3)
    first = visible_faces(rig, flag, random_flag_pose(rig, rng, tilt_deg=40.0))[0]
    poses = [_pose_with_face(rig, flag, rng, first) for _ in range(2)]
    tips = []
    with Session.create(tmp_path / "s") as s:
        cal_ids = {kind: s.add_calibration(kind, path).id for kind, path in measurer.files}
        for T in poses:
            obs = observe_flag(rig, flag, T, sigma_px=0.03, rng=rng, face_ids=[first])
            m = measure_tip(obs, rig, flag, measurer.calibration, sigma_px=0.03,
                            limits=MeasureLimits(max_tip_std_mm=np.inf),
                            rig_uncertainty=measurer.rig_uncertainty)  # fmt: skip
            a = s.add_acquisition("probe", FRAMES, calibration_ids=cal_ids.values())
            tips.append((journal_tip(s, a.id, TipOutcome("ok", "", m), cal_ids), m))
    shared, warning = read_shared_errors(tmp_path / "s", [i for i, _ in tips])
    assert warning is None
    assert set(shared.sources) == {f"tip#{cal_ids['tip']}:face{first}", f"rig#{cal_ids['rig']}"}
    for n, (_, m) in enumerate(tips):
        part = m.cov_calibration + m.cov_rig
        np.testing.assert_allclose(shared.cov()[n], part, rtol=0, atol=1e-6 * np.trace(part))
    # the two presses' errors are correlated: one face's calibration, one rig
    (_, m1), (_, m2) = tips
    cross = sum(m1.shared_errors[k].sensitivity @ m1.shared_errors[k].cov
                @ m2.shared_errors[k].sensitivity.T for k in m1.shared_errors)  # fmt: skip
    G = shared.gain
    np.testing.assert_allclose(G[0] @ G[1].T, cross, rtol=0, atol=1e-6 * np.trace(cross))
    assert np.trace(cross) > 0.5 * np.sqrt(np.trace(m1.cov_calibration + m1.cov_rig)
                                           * np.trace(m2.cov_calibration + m2.cov_rig))  # fmt: skip


@pytest.fixture
def old_session(tmp_path):
    """A session journalled without shared errors (an older probescan's)."""
    p, _, groups = probed_block(seed=0, noise_mm=0.003)
    with Session.create(tmp_path / "session") as s:
        for q in p:
            a = s.add_acquisition("probe", FRAMES)
            s.add_point(a.id, q, cov_mm2=np.eye(3) * 0.003**2,
                        meta={"status": "ok", "tip_radius_mm": BALL})  # fmt: skip
    plan = tmp_path / "plan.yaml"
    plan.write_text(yaml.safe_dump(plan_dict(groups)), encoding="utf-8")
    return tmp_path / "session", plan, p


def test_an_old_journal_inspects_as_independent_with_one_warning(tmp_path, old_session):
    session, plan, p = old_session
    doc = inspect_session(session, tmp_path / "out", plan=plan, n_draws=4)
    said = [w for w in doc["warnings"] if "without their shared errors" in w]
    assert len(said) == 1 and "treated as independent" in said[0]
    ids = list(range(1, len(p) + 1))
    alone = evaluate_plan(plan_from_dict(yaml.safe_load(plan.read_text())), p, ids=ids,
                          cov=np.tile(np.eye(3) * 0.003**2, (len(p), 1, 1)), tip_radius_mm=BALL,
                          n_draws=4, rng=0)  # fmt: skip
    for c, a in zip(doc["characteristics"], alone.characteristics, strict=True):
        assert c["uncertainty"] == pytest.approx(a.uncertainty, rel=1e-12)
