"""Device spec strings and the world file: what is accepted, what is refused and why."""

from __future__ import annotations

import json

import numpy as np
import pytest

from probescan.devices.plan import new_world
from probescan.devices.spec import parse_cameras, parse_projector, parse_trigger
from probescan.devices.world import World, read_world, write_world
from probescan.errors import InputError


@pytest.mark.parametrize(
    ("text", "kind", "world"),
    [("sim", "sim", None), ("sim:w.json", "sim", "w.json"), ("opencv:0,2", "opencv", None),
     ("genicam:/opt/x.cti", "genicam", None)],
)  # fmt: skip
def test_camera_specs(text, kind, world):
    spec = parse_cameras(text)
    assert spec.kind == kind and spec.world == world


@pytest.mark.parametrize("text", ["sim:", "opencv:1,1", "opencv:1", "usb:0", "genicam:"])
def test_bad_camera_specs_say_the_accepted_forms(text):
    with pytest.raises(InputError, match="--cameras"):
        parse_cameras(text)


def test_projector_and_trigger_specs():
    assert parse_projector("sdl:1").display == 1
    assert parse_projector("sim:w.json").world == "w.json"
    assert parse_projector("sim").world is None
    assert parse_trigger("sim:w.json").world == "w.json"
    assert parse_trigger("serial:/dev/ttyACM0").port == "/dev/ttyACM0"
    for bad in ("sdl", "sdl:x", "hdmi:0"):
        with pytest.raises(InputError, match="--projector.*sim\\[:WORLD\\] or sdl:DISPLAY"):
            parse_projector(bad)
    for bad in ("keyboard:1", "serial", "radio"):
        with pytest.raises(InputError, match="--trigger"):
            parse_trigger(bad)


def test_world_round_trip_keeps_every_pose_exactly(tmp_path):
    world = new_world("sphere", binning=8, scan_binning=2, seed=3, board_views=2, poses=2)
    assert len(world.board_poses) == 2 and len(world.plan) == 2 and world.scan_binning == 2
    write_world(tmp_path / "w.json", world)
    again = read_world(tmp_path / "w.json")
    assert again.to_dict() == world.to_dict()
    for a, b in zip(world.plan, again.plan, strict=True):
        np.testing.assert_array_equal(a.T_world_flag.R, b.T_world_flag.R)
        np.testing.assert_array_equal(a.tremor_axis, b.tremor_axis)
    assert again.board_poses[0].src == "board"


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        ("{", "not a JSON file"),
        ('{"format": "probescan.stereo_rig", "version": 1}', "format is 'probescan.stereo_rig'"),
        ('{"format": "probescan.world", "version": 9, "part": "sphere"}', "version 9 is newer"),
        ('{"format": "probescan.world", "version": 1}', "missing key 'part'"),
        ('{"format": "probescan.world", "version": 1, "part": "cube"}', "unknown part 'cube'"),
        ('{"format": "probescan.world", "version": 1, "part": "sphere", "binning": 0.5}',
         "binning must be 1 or more"),
        ('{"format": "probescan.world", "version": 1, "part": "sphere", "scan_binning": 0}',
         "scan_binning must be 1 or more"),
        ('{"format": "probescan.world", "version": 1, "part": "sphere",'
         ' "plan": [{"R": [1, 2], "t": [0, 0, 0]}]}', "malformed world"),
    ],
)  # fmt: skip
def test_bad_world_files_name_the_problem(tmp_path, content, problem):
    path = tmp_path / "w.json"
    path.write_text(content)
    with pytest.raises(InputError, match=problem) as err:
        read_world(path)
    assert err.value.source == str(path)
    with pytest.raises(InputError, match="no such file"):
        read_world(tmp_path / "missing.json")


def test_bad_world_settings():
    with pytest.raises(InputError, match="exposure_s exceeds"):
        World(timing=type(World().timing)(camera_period_s=0.01, exposure_s=0.02))
    with pytest.raises(InputError, match="are on the case study.s part"):
        new_world("sphere", points=(2, 0))


def test_world_file_is_versioned_json(tmp_path):
    write_world(tmp_path / "w.json", World(part="plane"))
    data = json.loads((tmp_path / "w.json").read_text())
    assert data["format"] == "probescan.world" and data["version"] == 1
