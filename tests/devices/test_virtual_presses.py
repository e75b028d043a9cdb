"""The virtual operator: pose k held from k to k + 1 press intervals after the cameras
open, the button pressed half way; each press's pair is that pose's render."""

from __future__ import annotations

import numpy as np

from probescan.app.probe_session import probe_session
from probescan.devices.open import open_cameras, open_trigger
from probescan.devices.plan import new_world
from probescan.devices.spec import parse_cameras, parse_trigger
from probescan.devices.virtual import world_runtime
from probescan.devices.world import Timing, write_world


def test_each_press_keeps_the_pair_of_its_pose(tmp_path):
    world = tmp_path / "w.json"
    write_world(world, new_world("sphere", binning=4, seed=1, poses=2,
                                 timing=Timing(press_interval_s=0.6)))  # fmt: skip
    spec = f"sim:{world}"
    stereo = open_cameras(parse_cameras(spec), scene="probe")
    trigger = open_trigger(parse_trigger(spec))
    result = probe_session(tmp_path / "s", stereo, trigger, idle_timeout_s=5.0)
    assert [a.event.seq for a in result.acquisitions] == [1, 2]
    runtime = world_runtime(str(world))
    views = runtime.press_views("probe")
    for k, acq in enumerate(result.acquisitions):
        np.testing.assert_array_equal(acq.pair.left.image, views[k][0])
        np.testing.assert_array_equal(acq.pair.right.image, views[k][1])
        assert len(acq.record.frames) == 2
    assert not np.array_equal(views[0][0], views[1][0])


def test_a_slow_start_loses_no_pose(tmp_path, monkeypatch):
    """The operator starts with the cameras' first frame, not their opening: a loop that
    takes a second to start streaming (a detector starting up) still gets pose 0 first."""
    import time

    from probescan.hardware.camera import StereoCapture

    world = tmp_path / "w.json"
    write_world(world, new_world("sphere", binning=4, seed=2, poses=2,
                                 timing=Timing(press_interval_s=0.5)))  # fmt: skip
    start = StereoCapture.start

    def slow_start(self):
        time.sleep(1.2)
        start(self)

    monkeypatch.setattr(StereoCapture, "start", slow_start)
    spec = f"sim:{world}"
    result = probe_session(tmp_path / "s", open_cameras(parse_cameras(spec), scene="probe"),
                           open_trigger(parse_trigger(spec)), idle_timeout_s=5.0)  # fmt: skip
    views = world_runtime(str(world)).press_views("probe")
    for k, acq in enumerate(result.acquisitions):
        np.testing.assert_array_equal(acq.pair.left.image, views[k][0])
        assert abs(acq.delay_s) < 0.1
