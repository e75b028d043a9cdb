"""A scan through the virtual devices: the same images and cloud as the simulator's own
renders, the truth, and the faults (a dropped frame, another rig, no device)."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.app.scan import default_sequence, scan
from probescan.devices.open import open_cameras, open_scanner, virtual_scanner
from probescan.devices.spec import parse_cameras, parse_projector
from probescan.devices.world import World, write_world
from probescan.errors import HardwareError, InputError
from probescan.io.rig import save_rig
from probescan.sim.objects import default_object
from probescan.sim.rig import paper_rig
from probescan.sim.scan import render_scan

WORLD = World(part="plane", binning=4, seed=4)


@pytest.fixture(scope="module")
def plane_scan(tmp_path_factory):
    out = tmp_path_factory.mktemp("scan")
    scanner = virtual_scanner(WORLD)
    save_rig(out / "rig.json", scanner.truth.true_rig)
    return scan(out / "rig.json", scanner, out / "scan", compare_truth=True)


def test_the_devices_give_the_simulators_images(plane_scan):
    """Each pattern's pair is exactly the simulator's render of it (nothing blended)."""
    import cv2

    sim_rig = paper_rig(binning=4)
    sequence = default_sequence(sim_rig)
    truth = render_scan(sim_rig, [default_object("plane", sim_rig)], sequence, seed=4)
    out = plane_scan.out_dir
    for k in (0, 7, len(sequence.frames) - 1):
        left = cv2.imread(str(out / "left" / f"image_{k:02d}.png"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(left, truth.left[k])


def test_the_plane_against_its_truth(plane_scan):
    d = plane_scan.distance
    assert plane_scan.image_size == (400, 300)
    assert d["n_points"] > 20000
    assert abs(d["mean_mm"]) < 0.005 and d["rms_mm"] < 0.03  # 0.012 mm at this seed


def test_a_dropped_frame_is_grabbed_again_with_the_same_result(plane_scan, tmp_path):
    scanner = virtual_scanner(WORLD)
    scanner.stereo.left.dropouts = frozenset({5, 30})
    save_rig(tmp_path / "rig.json", scanner.truth.true_rig)
    again = scan(tmp_path / "rig.json", scanner, tmp_path / "scan", compare_truth=True)
    np.testing.assert_array_equal(again.reconstruction.cloud.p, plane_scan.reconstruction.cloud.p)


def test_a_rig_of_other_cameras_is_refused(tmp_path):
    scanner = virtual_scanner(WORLD)
    save_rig(tmp_path / "rig.json", paper_rig(binning=8).stereo)  # 200x150, cameras 400x300
    with pytest.raises(InputError, match="gives 400x300 frames, the rig's left camera is 200x150"):
        scan(tmp_path / "rig.json", scanner, tmp_path / "scan")


def test_a_sequence_for_another_projector_is_refused(tmp_path):
    from probescan.structured_light.presets import phase_shift_graycode

    scanner = virtual_scanner(WORLD)
    save_rig(tmp_path / "rig.json", scanner.truth.true_rig)
    with pytest.raises(InputError, match="for a 800x600 projector, the projector is 1024x768"):
        scan(tmp_path / "rig.json", scanner, tmp_path / "scan",
             sequence=phase_shift_graycode(800, 600, steps=4, period_px=16))  # fmt: skip


def test_virtual_and_real_devices_do_not_mix_and_the_truth_is_virtual(tmp_path):
    with pytest.raises(InputError, match="see only the virtual projector"):
        open_scanner(parse_cameras("opencv:0,1"), parse_projector("sim"))
    with pytest.raises(InputError, match="see only the virtual projector"):
        open_scanner(parse_cameras("sim"), parse_projector("sdl:0"))
    write_world(tmp_path / "a.json", WORLD)
    write_world(tmp_path / "b.json", World(part="sphere", binning=4))
    with pytest.raises(InputError, match="not the cameras'"):
        open_scanner(parse_cameras(f"sim:{tmp_path / 'a.json'}"),
                     parse_projector(f"sim:{tmp_path / 'b.json'}"))  # fmt: skip
    with pytest.raises(InputError, match="no such file"):
        open_scanner(parse_cameras(f"sim:{tmp_path / 'c.json'}"),
                     parse_projector(f"sim:{tmp_path / 'c.json'}"))  # fmt: skip


def test_no_camera_is_a_hardware_error_naming_it():
    stereo = open_cameras(parse_cameras("opencv:97,98"))
    with pytest.raises(HardwareError, match="cannot open video device 97"):
        stereo.open()


def test_a_rigid_fit_of_the_true_part_where_the_part_fixes_it(plane_scan, tmp_path):
    assert plane_scan.distance_aligned is None  # a plane slides on itself: no fit
    scanner = virtual_scanner(World(part="blade", binning=4, seed=1))
    save_rig(tmp_path / "rig.json", scanner.truth.true_rig)
    r = scan(tmp_path / "rig.json", scanner, tmp_path / "scan", compare_truth=True,
             max_compare_points=1500)  # the blade's exact distance: about 1 ms a point
    a, d = r.distance_aligned, r.distance
    # with the true rig the fit moves nothing that matters: the same figures within noise
    assert abs(a["mean_mm"] - d["mean_mm"]) < 0.005 and abs(a["std_mm"] - d["std_mm"]) < 0.005
    assert a["alignment_rms_mm"] < 0.05
    assert "distance_to_truth_aligned" in r.to_dict()


def test_a_scan_at_the_worlds_scan_binning_takes_the_rig_binned_to_match(tmp_path):
    """``scan_binning`` 2 on an 800x600 rig: the scan's cameras read out 400x300, exactly
    the 400x300 rig's renders; the full-size rig is refused without ``binning`` and
    binned (written as DIR/rig.json) with it."""
    import cv2

    from probescan.app.reconstruct import load_any_rig

    world = World(part="plane", binning=2, scan_binning=2, seed=4)
    scanner = virtual_scanner(world)
    rig = scanner.truth.true_rig
    assert rig.left.image_size == (800, 600)
    save_rig(tmp_path / "rig.json", rig)
    with pytest.raises(InputError, match="gives 400x300 frames, the rig's left camera is 800x600"):
        scan(tmp_path / "rig.json", scanner, tmp_path / "refused")
    result = scan(tmp_path / "rig.json", virtual_scanner(world), tmp_path / "scan",
                  compare_truth=True, binning=2)  # fmt: skip
    assert result.image_size == (400, 300)
    assert result.to_dict()["camera_binning"] == 2 and result.to_dict()["files"]["rig"]
    written = load_any_rig(tmp_path / "scan" / "rig.json")
    np.testing.assert_allclose(written.left.K, rig.binned(2).left.K)
    sim_rig = paper_rig(binning=4)
    sequence = default_sequence(sim_rig)
    truth = render_scan(sim_rig, [default_object("plane", sim_rig)], sequence, seed=4)
    left = cv2.imread(str(tmp_path / "scan" / "left" / "image_03.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(left, truth.left[3])
    d = result.distance
    assert d["n_points"] > 20000 and abs(d["mean_mm"]) < 0.005 and d["rms_mm"] < 0.03
