"""Fixtures of the operator page's tests: the virtual rig's calibration files."""

from __future__ import annotations

import numpy as np
import pytest

RIG_PARAMETER_STD = {"fx": 0.06, "fy": 0.06, "cx": 0.06, "cy": 0.06, "rx": 6e-6, "ry": 6e-6,
                     "rz": 6e-6, "tx": 0.004, "ty": 0.004, "tz": 0.004}  # fmt: skip
"""The test rig's calibration std per parameter (px, rad, mm; distortion 2e-5): its part
of a tip's std is a few hundredths of a mm, larger than the press's own, as on the
virtual world's calibrated rig."""


def rig_covariance_block(stereo) -> dict:
    """A diagonal calibration covariance of ``stereo``'s parameters (RIG_PARAMETER_STD),
    as rig.json's ``calibration_covariance`` holds it."""
    from probescan.camera.rig_covariance import RigCovariance, rig_parameter_names
    from probescan.io.rig_covariance import covariance_to_dict

    names = rig_parameter_names(stereo)
    std = [RIG_PARAMETER_STD.get(n.split(".")[-1], 2e-5) for n in names]
    return covariance_to_dict(RigCovariance(names, np.diag(np.square(std)), 0.05, 1000, 100))


def write_virtual_probe_files(folder):
    """rig.json of the true paper rig, with a calibration covariance
    (:func:`rig_covariance_block`), and probe.json of the virtual probe's true tip."""
    from probescan.flag.model import nominal_flag
    from probescan.io.probe import write_probe_calibration
    from probescan.io.rig import save_rig
    from probescan.io.rig_covariance import KEY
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
    stereo = paper_rig().stereo
    save_rig(rig_json, stereo, metadata={KEY: rig_covariance_block(stereo)})
    write_probe_calibration(probe_json, calibrate_probe(faces, flag))
    return rig_json, probe_json


@pytest.fixture(scope="session")
def probe_files(tmp_path_factory):
    """(rig.json, probe.json) of the virtual rig, the probe calibrated after the rig."""
    return write_virtual_probe_files(tmp_path_factory.mktemp("calibration"))


def write_scan_world(folder):
    """world.json of the plane, scanned at 400x300 (the paper rig's cameras binned 4 in
    scans: a scan renders in seconds); no probe pose (the live view shows the board)."""
    from probescan.devices.plan import new_world
    from probescan.devices.world import write_world

    path = folder / "world.json"
    write_world(path, new_world("plane", scan_binning=4.0))
    return path


@pytest.fixture(scope="session")
def scan_world(tmp_path_factory):
    """A world file whose part (a plane) scans in seconds (:func:`write_scan_world`)."""
    return write_scan_world(tmp_path_factory.mktemp("world"))


def points_off_the_plane(world_json, offsets_mm, *, spacing_mm: float = 25.0) -> np.ndarray:
    """Points (N, 3) in the rig's world (the true left camera's frame), mm, at signed
    distances ``offsets_mm`` (N,) from the world's true plane (positive towards the
    scanner), over it on a grid of two columns ``spacing_mm`` apart from its centre."""
    from probescan.devices.virtual import world_runtime

    runtime = world_runtime(str(world_json))
    plane = runtime.test_object.truth
    T_left_world = runtime.T_world_left.inverse()
    p0 = T_left_world.apply(plane.point_world[None])[0]
    n = T_left_world.R @ plane.normal_world
    u = np.cross(n, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    return np.array([p0 + spacing_mm * ((k % 2) * u + (k // 2) * v) + off * n
                     for k, off in enumerate(offsets_mm)])  # fmt: skip
