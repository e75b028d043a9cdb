"""``probescan probe --max-tip-std-mm``: a press over the operator's limit is refused with
its reason and never stored as a good point; under the limit it is stored."""

from __future__ import annotations

import json

import numpy as np
import pytest

from probescan.app.features import read_session_points
from probescan.cli.main import main
from probescan.errors import InputError
from probescan.flag.model import nominal_flag
from probescan.io.probe import write_probe_calibration
from probescan.io.rig import save_rig
from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe
from probescan.sim.probe_geometry import P_TIP_FLAG
from probescan.sim.rig import paper_rig


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """rig.json of the true paper rig (no covariance) and probe.json of the true tip."""
    folder = tmp_path_factory.mktemp("probe_limit")
    flag = nominal_flag()
    cov = np.eye(3) * 1e-8
    tip = np.array(P_TIP_FLAG)
    faces = [
        FaceTipCalibration(f.face_id, "three_planes", f.T_flag_face.inverse().apply(tip), cov,
                           tip, cov, 0.0, (), 60.0, 0)
        for f in flag.faces
    ]  # fmt: skip
    rig_json, probe_json = folder / "rig.json", folder / "probe.json"
    save_rig(rig_json, paper_rig().stereo)
    write_probe_calibration(probe_json, calibrate_probe(faces, flag))
    return ["probe", "--cameras", "sim", "--trigger", "sim", "--count", "1", "--probe",
            str(probe_json), "--rig", str(rig_json), "--json"]  # fmt: skip


def _press(argv, capsys):
    assert main(argv) == 0
    out = capsys.readouterr()
    (line,) = [json.loads(x) for x in out.out.splitlines()]
    return line, out.err


def test_a_press_over_the_limit_is_refused_and_never_stored(setup, tmp_path, capsys):
    session = tmp_path / "tight"
    line, err = _press([*setup, "--session", str(session), "--max-tip-std-mm", "0.0001"], capsys)
    assert line["status"] == "rejected" and not line["measured"]
    reason = line["reason"]
    assert "> 0.0001 mm" in reason and "deg from the left/right camera" in reason, reason
    assert f"tip std {line['std_press_mm']:.3f} mm" in reason  # the figure held to the limit
    assert "no calibration covariance" in err  # the rig term is left out, and said so
    with pytest.raises(InputError, match="no accepted probed point"):
        read_session_points(session)
    assert "take it again" in err or "0 tip(s) measured" in err


def test_a_press_under_the_limit_is_stored(setup, tmp_path, capsys):
    session = tmp_path / "loose"
    line, _ = _press([*setup, "--session", str(session), "--max-tip-std-mm", "1"], capsys)
    assert line["status"] == "ok" and line["measured"] and line["reason"] == ""
    assert line["std_press_mm"] < 1.0 and line["std_rig_mm"] == 0.0
    points = read_session_points(session)
    assert points.ids == (line["point_id"],)
    assert np.allclose(points.p[0], line["p_world_mm"]) and points.cov is not None
