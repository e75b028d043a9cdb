"""The case study fixture's inspection plan from a world and a session (``world
inspection-plan``), and ``inspect --compare-truth``: each characteristic beside its truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from probescan.app.case_features import session_presses, write_inspection_plan
from probescan.app.inspect import inspect_session
from probescan.cli.main import main
from probescan.devices.world import PlannedPress, World, read_world, write_world
from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform
from probescan.session.journal import RawFrame, Session
from probescan.sim import case_study as cs
from probescan.sim.rig import paper_rig

NOISE_MM = 0.002


def _press(p=None, n=None, feature=None) -> PlannedPress:
    return PlannedPress(RigidTransform.identity("world", "flag"), (0.0, -60.0, 40.0), 0.5,
                        np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), p, n, feature == "C",
                        (), feature)  # fmt: skip


@pytest.fixture(scope="module")
def contacts():
    """The quick plan's contact points (world), their normals and labels."""
    T = cs.case_study_part(paper_rig()).T_world_rig
    out = []
    for label, slots in cs.feature_candidates(cs.FEATURE_PROBING["quick"],
                                              np.random.default_rng(2)).items():  # fmt: skip
        out += [(T.apply(s[0][0]), T.rotate(s[0][1]), label) for s in slots]
    return out


def _world(tmp_path, contacts) -> str:
    """A world whose plan is a blade press (no feature), then the feature presses."""
    plan = (_press(), *(_press(p, n, f) for p, n, f in contacts))
    path = tmp_path / "world.json"
    write_world(path, World(plan=plan))
    return str(path)


def _session(folder, contacts, *, skip=(), refuse=(), plan_point=False, seed=0):
    """One press per plan press (trigger seq k + 1), a point at the true contact with noise;
    ``skip``: presses without a point; ``refuse``: presses whose point was refused."""
    rng = np.random.default_rng(seed)
    frames = [RawFrame(cam, np.zeros((8, 8), np.uint8)) for cam in ("left", "right")]
    pts = [np.zeros(3)] + [p for p, _, _ in contacts]
    with Session.create(folder) as s:
        for k, q in enumerate(pts):
            meta = {"plan_point": k} if plan_point else {}
            a = s.add_acquisition("probe", frames, trigger_seq=1 if plan_point else k + 1,
                                  meta=meta)  # fmt: skip
            if k in skip:
                continue
            s.add_point(a.id, q + rng.normal(0, NOISE_MM, 3), cov_mm2=np.eye(3) * NOISE_MM**2,
                        meta={"status": "rejected" if k in refuse else "ok",
                              "tip_radius_mm": 0.0})  # fmt: skip


def test_world_keeps_the_feature_labels(tmp_path, contacts):
    world = read_world(_world(tmp_path, contacts))
    assert world.plan[0].feature is None
    assert [p.feature for p in world.plan[1:]] == [f for _, _, f in contacts]
    assert "feature" not in json.loads((tmp_path / "world.json").read_text())["plan"][0]


@pytest.mark.parametrize("plan_point", [False, True])
def test_plan_groups_the_session_points_by_feature(tmp_path, contacts, plan_point):
    world = _world(tmp_path, contacts)
    _session(tmp_path / "s", contacts, skip=(3,), refuse=(5,), plan_point=plan_point)
    presses = session_presses(tmp_path / "s")
    assert [k for _, k in presses] == [k for k in range(len(contacts) + 1) if k not in (3, 5)]
    doc = write_inspection_plan(world, tmp_path / "s", tmp_path / "plan.yaml")
    plan = yaml.safe_load((tmp_path / "plan.yaml").read_text())
    by_name = {f["name"]: f for f in plan["features"]}
    labels = [f for _, _, f in contacts]
    point_of = dict((k, i) for i, k in presses)
    want_a = [point_of[k] for k in range(1, len(labels) + 1) if labels[k - 1] == "A"
              and k in point_of]  # fmt: skip
    assert by_name["A"]["points"] == want_a
    assert doc["features"]["A"] == len(want_a)
    assert set(doc["truth"]) == set(cs.FIXTURE_TRUTH)


def test_compare_truth_puts_each_characteristic_beside_its_truth(tmp_path, contacts):
    world = _world(tmp_path, contacts)
    _session(tmp_path / "s", contacts)
    write_inspection_plan(world, tmp_path / "s", tmp_path / "plan.yaml")
    doc = inspect_session(tmp_path / "s", tmp_path / "report", plan=tmp_path / "plan.yaml",
                          n_draws=10, compare_truth=world)  # fmt: skip
    for c in doc["characteristics"]:
        assert c["truth"] == cs.FIXTURE_TRUTH[c["name"]]
        assert c["error"] == pytest.approx(c["measured"] - c["truth"])
        assert abs(c["error"]) < 0.02, c["name"]
        assert c["status"] == "pass"
    header = (tmp_path / "report" / "characteristics.csv").read_text().splitlines()[0]
    assert header.endswith(",truth,error")
    assert "<th>truth</th>" in (tmp_path / "report" / "report.html").read_text()


def test_repeated_presses_of_a_point_are_averaged(tmp_path, contacts):
    """Each of C's points pressed three times (three plan presses at one contact point):
    the plan lists each point's presses and averages them; the others stay flat."""
    repeated = [c for c in contacts for _ in range(3 if c[2] == "C" else 1)]
    world = _world(tmp_path, repeated)
    first_c = 1 + next(k for k, (_, _, f) in enumerate(repeated) if f == "C")
    _session(tmp_path / "s", repeated, refuse=(first_c,))  # one press of C's first refused
    write_inspection_plan(world, tmp_path / "s", tmp_path / "plan.yaml")
    by_name = {f["name"]: f for f in yaml.safe_load((tmp_path / "plan.yaml").read_text())
               ["features"]}  # fmt: skip
    c = by_name["C"]
    assert c["average_repeats"] is True
    assert [len(g) for g in c["points"]] == [2] + [3] * (sum(f == "C" for *_, f in contacts) - 1)
    assert "average_repeats" not in by_name["A"]
    assert all(isinstance(i, int) for i in by_name["A"]["points"])
    doc = inspect_session(tmp_path / "s", tmp_path / "report", plan=tmp_path / "plan.yaml",
                          n_draws=4, compare_truth=world)  # fmt: skip
    perp = next(x for x in doc["characteristics"] if x["name"] == "C perpendicular to A")
    assert abs(perp["error"]) < 0.01


def test_bad_inputs_are_one_line(tmp_path, contacts, capsys):
    world = _world(tmp_path, contacts)
    # a session without the slot's points
    n_slot = [k + 1 for k, (_, _, f) in enumerate(contacts) if f.startswith("slot")]
    _session(tmp_path / "s", contacts, skip=n_slot)
    with pytest.raises(InputError, match="no accepted point on feature slot_a, slot_b"):
        write_inspection_plan(world, tmp_path / "s", tmp_path / "plan.yaml")
    assert not (tmp_path / "plan.yaml").exists()
    # a world without feature presses
    write_world(tmp_path / "plain.json", World(plan=(_press(),)))
    rc = main(["world", "inspection-plan", str(tmp_path / "plain.json"), "--session",
               str(tmp_path / "s"), "-o", str(tmp_path / "plan.yaml")])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "probes no feature" in err[0]
    # --compare-truth without a plan
    (tmp_path / "part.stl").write_text("solid x\nendsolid x\n")
    with pytest.raises(InputError, match="compares a plan's characteristics"):
        inspect_session(tmp_path / "s", tmp_path / "r", nominal=tmp_path / "part.stl",
                        compare_truth=world)  # fmt: skip
