"""``inspect_session``: a probed block's session by a plan, against a nominal mesh, and the
refusals."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from probescan.app.inspect import inspect_session
from probescan.errors import InputError
from probescan.session.journal import RawFrame, Session

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "inspection"))
from plan_scene import BALL, T_WORLD_PART, plan_dict, probed_block  # noqa: E402

NOISE = 0.003


def make_session(folder: Path, seed: int = 0, noise: float = NOISE):
    """A session of the block's probed ball centres with their covariances; its groups."""
    p, _, groups = probed_block(seed=seed, noise_mm=noise)
    frames = [RawFrame(cam, np.zeros((8, 8), np.uint8)) for cam in ("left", "right")]
    with Session.create(folder) as s:
        for q in p:
            a = s.add_acquisition("probe", frames)
            s.add_point(a.id, q, cov_mm2=np.eye(3) * max(noise, 1e-4) ** 2,
                        meta={"status": "ok", "tip_radius_mm": BALL})  # fmt: skip
        a = s.add_acquisition("probe", frames)
        s.add_point(a.id, [0.0, 0.0, 0.0], meta={"status": "rejected"})
    return groups


def _block_stl(path: Path, in_world: bool = False) -> Path:
    """The block without its bore and slot, in the part frame (or placed in the world)."""
    box = trimesh.creation.box(extents=(80, 40, 20))
    box.apply_translation([40, 20, -10])
    if in_world:
        box.apply_transform(T_WORLD_PART.as_matrix())
    box.export(path)
    return path


def test_plan_report_json_csv(tmp_path):
    groups = make_session(tmp_path / "session")
    plan = tmp_path / "plan.yaml"
    plan.write_text(yaml.safe_dump(plan_dict(groups)), encoding="utf-8")
    doc = inspect_session(tmp_path / "session", tmp_path / "out", plan=plan,
                          nominal=_block_stl(tmp_path / "block.stl"), n_draws=30)  # fmt: skip
    assert (tmp_path / "out" / "report.html").read_text().count("<tr class='pass'>") >= 8
    assert json.loads((tmp_path / "out" / "inspection.json").read_text())["n_pass"] == doc["n_pass"]
    assert (tmp_path / "out" / "report.pdf").read_bytes().startswith(b"%PDF")
    rows = (tmp_path / "out" / "characteristics.csv").read_text().splitlines()
    assert rows[0].startswith("name,type,features") and len(rows) == 11
    c = {x["name"]: x for x in doc["characteristics"]}
    assert abs(c["bore diameter"]["measured"] - 20.0) < 3 * c["bore diameter"]["uncertainty"]
    assert c["flatness of A"]["measured"] < 0.02
    T = np.array(doc["T_part_world"]) @ T_WORLD_PART.as_matrix()
    assert T[:3, 3] == pytest.approx(0, abs=0.02)
    faces = {f["name"]: f for f in doc["features"]}
    assert np.abs(faces["A"]["mesh_deviation_mm"]).max() < 0.02  # the top face on the box


def test_points_against_the_nominal_without_a_plan(tmp_path):
    make_session(tmp_path / "session")
    doc = inspect_session(tmp_path / "session", tmp_path / "out",
                          nominal=_block_stl(tmp_path / "block.stl", in_world=True))  # fmt: skip
    assert doc["n_points"] == 46  # the rejected point is left out
    d = np.array([p["distance_mesh_mm"] for p in doc["points"]])
    # The datum faces' contacts (ball compensated) lie on the box.
    assert np.abs(d[:20]).max() < 0.02
    assert (tmp_path / "out" / "probe_points.csv").exists()


def test_refusals(tmp_path):
    groups = make_session(tmp_path / "session")
    with pytest.raises(InputError, match="nothing to inspect against"):
        inspect_session(tmp_path / "session", tmp_path / "out")
    with pytest.raises(InputError, match="into the session folder"):
        inspect_session(tmp_path / "session", tmp_path / "session" / "r", nominal="x.stl")
    d = plan_dict(groups)
    d["characteristics"].append({"type": "size", "feature": "hole", "nominal": 5,
                                 "tolerance": 0.1})  # fmt: skip
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(d), encoding="utf-8")
    with pytest.raises(InputError, match="plan.json: characteristic size of hole names a missing"):
        inspect_session(tmp_path / "session", tmp_path / "out", plan=plan)
    bad = tmp_path / "bad.yaml"
    bad.write_text("features: [\n", encoding="utf-8")
    with pytest.raises(InputError, match="not valid YAML"):
        inspect_session(tmp_path / "session", tmp_path / "out", plan=bad)
