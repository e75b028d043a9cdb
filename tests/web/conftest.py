"""Fixtures of the operator page's tests: the virtual rig's calibration files."""

from __future__ import annotations

import numpy as np
import pytest


def write_virtual_probe_files(folder):
    """rig.json of the true paper rig and probe.json of the virtual probe's true tip."""
    from probescan.flag.model import nominal_flag
    from probescan.io.probe import write_probe_calibration
    from probescan.io.rig import save_rig
    from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe
    from probescan.sim.probe_geometry import P_TIP_FLAG
    from probescan.sim.rig import paper_rig

    flag = nominal_flag()
    faces = []
    for face in flag.faces:
        cov = np.eye(3) * 1e-8
        p_face = face.T_flag_face.inverse().apply(P_TIP_FLAG)
        faces.append(FaceTipCalibration(face.face_id, "three_planes", p_face, cov,
                                        np.array(P_TIP_FLAG), cov, 0.0, (), 60.0, 0))  # fmt: skip
    rig_json, probe_json = folder / "rig.json", folder / "probe.json"
    save_rig(rig_json, paper_rig().stereo)
    write_probe_calibration(probe_json, calibrate_probe(faces, flag))
    return rig_json, probe_json


@pytest.fixture(scope="session")
def probe_files(tmp_path_factory):
    """(rig.json, probe.json) of the virtual rig, the probe calibrated after the rig."""
    return write_virtual_probe_files(tmp_path_factory.mktemp("calibration"))
