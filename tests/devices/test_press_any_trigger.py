"""Presses of a trigger other than the virtual operator's own (the operator page's button,
a keyboard, a serial line) over a world: each press moves the virtual operator to the
plan's next pose, its measured tip is that pose's true tip, and the session journals the
plan point, so that ``world compare`` matches each point to its pose."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from probescan.app.operator import Operator, OperatorConfig
from probescan.app.probe_session import load_measurer, probe_session
from probescan.app.world_compare import compare_world
from probescan.devices.open import open_cameras
from probescan.devices.plan import new_world
from probescan.devices.spec import CameraSpec, TriggerSpec
from probescan.devices.virtual import world_runtime
from probescan.devices.world import write_world
from probescan.flag.model import nominal_flag
from probescan.hardware.trigger import VirtualTrigger
from probescan.io.ply import write_ply
from probescan.io.probe import write_probe_calibration
from probescan.io.rig import save_rig
from probescan.probe.measure import MeasureLimits
from probescan.probe.tip_calibration import FaceTipCalibration, calibrate_probe
from probescan.sim.probe_geometry import P_TIP_FLAG
from probescan.sim.rig import paper_rig
from probescan.structured_light.cloud import PointCloud

TIP_TOLERANCE_MM = 0.2
"""A measured tip against its pose's true tip: a few times a tip's error at 800x600, far
below the distance between the two poses' tips (over 10 mm)."""

MAX_TIP_STD_MM = 0.5
"""The probing limit of these sessions: a press's predicted std at 800x600 (about 0.06 to
0.12 mm) accepted, so that world compare takes its point."""
LIMITS = MeasureLimits(max_tip_std_mm=MAX_TIP_STD_MM)


@pytest.fixture(scope="module")
def world_and_files(tmp_path_factory):
    """A world of two hand-held probe poses over the sphere (each pose's contact point
    its true tip, for world compare), its true rig and tip, and a perfect scan (the true
    sphere's vertices in the true left camera's frame)."""
    folder = tmp_path_factory.mktemp("world")
    world = folder / "world.json"
    w = new_world("sphere", binning=2, seed=1, poses=2)  # 800x600: quick
    plan = tuple(dataclasses.replace(p, p_contact=p.T_world_flag.apply(P_TIP_FLAG))
                 for p in w.plan)  # fmt: skip
    write_world(world, dataclasses.replace(w, plan=plan))
    flag = nominal_flag()
    cov = np.eye(3) * 1e-8
    faces = [FaceTipCalibration(f.face_id, "three_planes",
                                f.T_flag_face.inverse().apply(P_TIP_FLAG), cov,
                                np.array(P_TIP_FLAG), cov, 0.0, (), 60.0, 0)
             for f in flag.faces]  # fmt: skip
    rig_json, probe_json = folder / "rig.json", folder / "probe.json"
    save_rig(rig_json, paper_rig(binning=2).stereo)
    write_probe_calibration(probe_json, calibrate_probe(faces, flag))
    runtime = world_runtime(str(world))
    p = runtime.T_world_left.inverse().apply(np.asarray(runtime.part_mesh.vertices))
    n = len(p)
    scan = folder / "cloud.ply"
    write_ply(scan, PointCloud(p, np.ones(n, np.float32), np.ones(n, np.float32),
                               np.arange(n), (1, n)))  # fmt: skip
    return world, rig_json, probe_json, scan


def _true_tips(world) -> np.ndarray:
    """The plan's true tips in the rig's world (the true left camera's frame), (2, 3) mm."""
    runtime = world_runtime(str(world))
    p = np.array([press.T_world_flag.apply(P_TIP_FLAG) for press in runtime.world.plan])
    return runtime.T_world_left.inverse().apply(p)


def _matches_each_pose(world, session, scan) -> None:
    """world compare matches the session's two points to the plan's two poses, in turn,
    each within the tolerance of its pose's tip."""
    rows = compare_world(world, session=session, scan=scan)["points"]["points"]
    assert [(r["plan_point"], r["take"]) for r in rows] == [(1, 1), (2, 1)]
    errors = [r["error_3d_mm"] for r in rows]
    assert max(errors) < TIP_TOLERANCE_MM, errors


def test_the_pages_presses_measure_the_plans_poses_in_turn(tmp_path, world_and_files):
    world, rig_json, probe_json, scan = world_and_files
    cameras = CameraSpec("sim", world=str(world))
    config = OperatorConfig(tmp_path / "session", rig_json, probe_json, cameras,
                            TriggerSpec("keyboard"), max_tip_std_mm=MAX_TIP_STD_MM)  # fmt: skip
    op = Operator(config)
    try:
        tips = np.array([op.press()["p_mm"] for _ in range(2)])
    finally:
        op.close()
    truth = _true_tips(world)
    assert np.linalg.norm(truth[1] - truth[0]) > 10.0
    errors = np.linalg.norm(tips - truth, axis=1)
    assert np.all(errors < TIP_TOLERANCE_MM), errors
    _matches_each_pose(world, tmp_path / "session", scan)


def test_a_keyboard_triggers_presses_measure_the_plans_poses_in_turn(tmp_path, world_and_files):
    world, rig_json, probe_json, scan = world_and_files
    stereo = open_cameras(CameraSpec("sim", world=str(world)), scene="probe")
    trigger = VirtualTrigger([0.0, 0.0], source="keyboard")
    result = probe_session(tmp_path / "s", stereo, trigger, count=2,
                           measurer=load_measurer(probe_json, rig_json, limits=LIMITS))  # fmt: skip
    tips = np.array([a.outcome.measurement.p_world for a in result.acquisitions])
    errors = np.linalg.norm(tips - _true_tips(world), axis=1)
    assert np.all(errors < TIP_TOLERANCE_MM), errors
    _matches_each_pose(world, tmp_path / "s", scan)
