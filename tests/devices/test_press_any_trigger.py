"""Presses of a trigger other than the virtual operator's own (the operator page's button,
a keyboard, a serial line) over a world: each press moves the virtual operator to the
plan's next pose, and its measured tip is that pose's true tip."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.app.operator import Operator, OperatorConfig
from probescan.app.probe_session import load_measurer, probe_session
from probescan.devices.open import open_cameras
from probescan.devices.plan import new_world
from probescan.devices.spec import CameraSpec, TriggerSpec
from probescan.devices.virtual import world_runtime
from probescan.devices.world import write_world
from probescan.flag.model import nominal_flag
from probescan.hardware.trigger import VirtualTrigger
from probescan.io.probe import write_probe_calibration
from probescan.io.rig import save_rig
from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe
from probescan.sim.probe_geometry import P_TIP_FLAG
from probescan.sim.rig import paper_rig

TIP_TOLERANCE_MM = 0.2
"""A measured tip against its pose's true tip: a few times a tip's error at 800x600, far
below the distance between the two poses' tips (over 10 mm)."""


@pytest.fixture(scope="module")
def world_and_files(tmp_path_factory):
    """A world of two hand-held probe poses over the sphere, its true rig and tip."""
    folder = tmp_path_factory.mktemp("world")
    world = folder / "world.json"
    write_world(world, new_world("sphere", binning=2, seed=1, poses=2))  # 800x600: quick
    flag = nominal_flag()
    cov = np.eye(3) * 1e-8
    faces = [FaceTipCalibration(f.face_id, "three_planes",
                                f.T_flag_face.inverse().apply(P_TIP_FLAG), cov,
                                np.array(P_TIP_FLAG), cov, 0.0, (), 60.0, 0)
             for f in flag.faces]  # fmt: skip
    rig_json, probe_json = folder / "rig.json", folder / "probe.json"
    save_rig(rig_json, paper_rig(binning=2).stereo)
    write_probe_calibration(probe_json, calibrate_probe(faces, flag))
    return world, rig_json, probe_json


def _true_tips(world) -> np.ndarray:
    """The plan's true tips in the rig's world (the true left camera's frame), (2, 3) mm."""
    runtime = world_runtime(str(world))
    p = np.array([press.T_world_flag.apply(P_TIP_FLAG) for press in runtime.world.plan])
    return runtime.T_world_left.inverse().apply(p)


def test_the_pages_presses_measure_the_plans_poses_in_turn(tmp_path, world_and_files):
    world, rig_json, probe_json = world_and_files
    cameras = CameraSpec("sim", world=str(world))
    config = OperatorConfig(tmp_path / "session", rig_json, probe_json, cameras,
                            TriggerSpec("keyboard"))  # fmt: skip
    op = Operator(config)
    try:
        tips = np.array([op.press()["p_mm"] for _ in range(2)])
    finally:
        op.close()
    truth = _true_tips(world)
    assert np.linalg.norm(truth[1] - truth[0]) > 10.0
    errors = np.linalg.norm(tips - truth, axis=1)
    assert np.all(errors < TIP_TOLERANCE_MM), errors


def test_a_keyboard_triggers_presses_measure_the_plans_poses_in_turn(tmp_path, world_and_files):
    world, rig_json, probe_json = world_and_files
    stereo = open_cameras(CameraSpec("sim", world=str(world)), scene="probe")
    trigger = VirtualTrigger([0.0, 0.0], source="keyboard")
    result = probe_session(tmp_path / "s", stereo, trigger, count=2,
                           measurer=load_measurer(probe_json, rig_json))  # fmt: skip
    tips = np.array([a.outcome.measurement.p_world for a in result.acquisitions])
    errors = np.linalg.norm(tips - _true_tips(world), axis=1)
    assert np.all(errors < TIP_TOLERANCE_MM), errors
