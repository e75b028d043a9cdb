"""The virtual operator: pose k held at press k on the world's virtual clock, each press's
pair that pose's render; with retakes, a refused point taken again at its next alternate
pose."""

from __future__ import annotations

import threading
import time

import numpy as np

from probescan.app.probe_session import probe_session
from probescan.devices import virtual
from probescan.devices.open import open_cameras, open_trigger
from probescan.devices.plan import new_world
from probescan.devices.spec import parse_cameras, parse_trigger
from probescan.devices.virtual import world_runtime
from probescan.devices.world import PlannedPress, Timing, next_press, write_world


class _SleepRecorder:
    """``time`` for devices.virtual: real, recording the longest wall sleep asked for."""

    def __init__(self):
        self.longest_s = 0.0

    def __getattr__(self, name):
        return getattr(time, name)

    def sleep(self, seconds):
        self.longest_s = max(self.longest_s, seconds)
        time.sleep(seconds)


def test_each_press_keeps_the_pair_of_its_pose_on_the_virtual_clock(tmp_path, monkeypatch):
    world = tmp_path / "w.json"
    write_world(world, new_world("sphere", binning=4, seed=1, poses=2,
                                 timing=Timing(press_interval_s=30.0)))  # fmt: skip
    spec = f"sim:{world}"
    wall = _SleepRecorder()
    monkeypatch.setattr(virtual, "time", wall)
    stereo = open_cameras(parse_cameras(spec), scene="probe")
    trigger = open_trigger(parse_trigger(spec))
    result = probe_session(tmp_path / "s", stereo, trigger, idle_timeout_s=5.0)
    assert wall.longest_s < 1.0  # a press a 30 s hold on the virtual clock, none on the wall's
    assert [a.event.seq for a in result.acquisitions] == [1, 2]
    assert [a.event.time_s for a in result.acquisitions] == [15.0, 45.0]
    runtime = world_runtime(str(world))
    views = [runtime.press_view("probe", k) for k in range(2)]
    for k, acq in enumerate(result.acquisitions):
        np.testing.assert_array_equal(acq.pair.left.image, views[k][0])
        np.testing.assert_array_equal(acq.pair.right.image, views[k][1])
        assert len(acq.record.frames) == 2
    assert not np.array_equal(views[0][0], views[1][0])


def _press(alternates=()):
    return PlannedPress(None, (0.0, 0.0, 0.0), 0.5, None, None, alternates=alternates)


def test_the_operator_takes_a_refused_point_again_at_its_next_alternate():
    plan = (_press((_press(), _press())), _press())
    assert next_press(plan, 0, 0, accepted=False) == (0, 1)
    assert next_press(plan, 0, 1, accepted=False) == (0, 2)
    assert next_press(plan, 0, 2, accepted=False) == (1, 0)  # no alternate left
    assert next_press(plan, 0, 1, accepted=True) == (1, 0)
    assert next_press(plan, 1, 0, accepted=False) == (2, 0)  # the plan is through


def test_the_trigger_waits_for_each_outcome_and_ends_with_the_plan(tmp_path):
    world = tmp_path / "w.json"
    write_world(world, new_world("case-study", seed=0, points=(1, 1), retakes=1))
    runtime = world_runtime(str(world))
    assert all(len(p.alternates) == 1 for p in runtime.world.plan)
    trigger = open_trigger(parse_trigger(f"sim:{world}"), retakes=True)
    runtime.start_over()
    first = trigger.wait(0.1)
    assert first.seq == 1 and runtime.held == (0, 0)
    assert trigger.wait(0.05) is None  # no press before the operator saw the outcome
    trigger.report_outcome(False)
    assert trigger.wait(0.1).seq == 2 and runtime.held == (0, 1)
    trigger.report_outcome(False)  # no alternate left: on to the next point
    assert trigger.wait(0.1).seq == 3 and runtime.held == (1, 0)
    trigger.report_outcome(True)
    assert trigger.wait(0.1) is None and trigger.done


class _FakeWallClock:
    """``time`` for devices.virtual: sleeping advances it, nothing waits."""

    def __init__(self):
        self.now_s = 0.0

    def monotonic(self):
        return self.now_s

    def sleep(self, seconds):
        self.now_s += seconds

    def perf_counter(self):
        return self.now_s


def test_pairs_without_a_press_come_at_the_camera_rate(tmp_path, monkeypatch):
    world = tmp_path / "w.json"
    write_world(world, new_world("sphere", binning=4, seed=1, poses=2))
    runtime = world_runtime(str(world))
    image = np.zeros((4, 4), np.uint8)
    monkeypatch.setattr(runtime, "prefetch", lambda scene: None)
    monkeypatch.setattr(runtime, "press_view", lambda scene, point, take=0: (image, image))
    wall = _FakeWallClock()
    monkeypatch.setattr(virtual, "time", wall)
    left, right = (virtual.WorldCamera(runtime, side, "probe") for side in (0, 1))
    left.open()
    right.open()
    for _ in range(10):
        left.grab(1.0)
        right.grab(1.0)
    period = runtime.world.timing.camera_period_s
    # frame n of each camera comes n periods after the open: ten pairs in ten periods, not
    # the eighteen of a camera that waits a whole period per frame after the other's
    assert abs(wall.now_s - 10 * period) < 1e-9


def test_a_view_asked_for_now_waits_for_one_render_ahead_at_most(tmp_path, monkeypatch):
    world = tmp_path / "w.json"
    write_world(world, new_world("sphere", binning=4, seed=1, poses=6))
    runtime = world_runtime(str(world))
    runtime._workers = 1
    started, release, last = [], threading.Event(), threading.Event()

    def render(scene, point, take):
        started.append((point, take))
        if (point, take) == (0, 0):
            release.wait(10.0)
        if point == 5:
            last.set()
        return (np.zeros((2, 2), np.uint8),) * 2

    monkeypatch.setattr(runtime, "_render_press", render)
    runtime.prefetch("probe")
    retake = runtime._view_future("probe", 0, 1)  # point 0 refused: its next take, now
    release.set()
    retake.result(10.0)
    assert last.wait(10.0)
    # the retake right after the render in hand, then the plan in order, each once
    assert started == [(0, 0), (0, 1), (1, 0), (2, 0), (3, 0), (4, 0), (5, 0)]
