"""The pivot calibration over the virtual devices: the tip against the truth, a press with
no flag in view, a rig of other cameras."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.app.calibrate_probe import calibrate_pivot
from probescan.app.world import make_world
from probescan.errors import EstimationError, InputError
from probescan.io.probe import read_probe_calibration
from probescan.io.rig import save_rig
from probescan.sim.probe_geometry import P_TIP_FLAG
from probescan.sim.rig import paper_rig


@pytest.fixture(scope="module")
def pivot_world(tmp_path_factory):
    d = tmp_path_factory.mktemp("pivot")
    make_world(d / "w.json", pivot=14, press_interval_s=0.8, true_rig_out=d / "rig.json")
    return d


def test_pivoting_finds_the_tip(pivot_world, tmp_path):
    w = f"sim:{pivot_world / 'w.json'}"
    seen = []
    result = calibrate_pivot(pivot_world / "rig.json", w, w, 14, tmp_path / "probe.json",
                             on_press=seen.append, compare_truth=True)  # fmt: skip
    assert len(seen) == 14
    # presses where no face is in both cameras are reported, not fatal
    assert all(r.reason for r in seen if not r.faces)
    done = [f for f in result.faces if "error" not in f]
    assert done and all(f["n_poses"] >= 10 and f["tip_error_mm"] < 0.15 for f in done)
    cal = read_probe_calibration(tmp_path / "probe.json")
    for face in cal.faces:
        assert np.linalg.norm(face.p_tip_flag - P_TIP_FLAG) < 0.15  # 0.035 mm at this seed
        assert face.rms_mm < 0.1
    # a face seen too seldom is named with its count
    assert all("needed" in f["error"] for f in result.faces if "error" in f)
    with pytest.raises(EstimationError, match="needed"):
        calibrate_pivot(pivot_world / "rig.json", w, w, 14, tmp_path / "p2.json", min_poses=15)


def test_a_rig_of_other_cameras_is_refused(pivot_world, tmp_path):
    save_rig(tmp_path / "small.json", paper_rig(binning=2).stereo)
    w = f"sim:{pivot_world / 'w.json'}"
    with pytest.raises(InputError, match="gives 1600x1200 frames, the rig.s left camera is 800x"):
        calibrate_pivot(tmp_path / "small.json", w, w, 14, tmp_path / "probe.json")
    assert not (tmp_path / "probe.json").exists()


def test_three_planes_find_the_tip_face_by_face(tmp_path):
    from probescan.app.calibrate_probe import calibrate_planes

    make_world(tmp_path / "w.json", true_rig_out=tmp_path / "rig.json")
    w = f"sim:{tmp_path / 'w.json'}"
    steps = []
    result = calibrate_planes(tmp_path / "rig.json", w, w, w, tmp_path / "probe.json",
                              faces=(7,), on_step=steps.append, compare_truth=True)  # fmt: skip
    assert sum("put the plate" in s for s in steps) == 3
    (face,) = result.faces
    assert min(face["plane_points"]) > 20_000  # 300 x 320 px regions of interest
    assert max(face["plane_rms_mm"]) < 0.01 and face["angle_deg"] > 40
    assert face["tip_error_mm"] < 0.05  # the command's own comparison with the truth
    (cal,) = read_probe_calibration(tmp_path / "probe.json").faces
    assert np.linalg.norm(cal.p_tip_flag - P_TIP_FLAG) < 0.05  # 0.010 mm at seed 0
    with pytest.raises(InputError, match="no face \\[9\\]"):
        calibrate_planes(tmp_path / "rig.json", w, w, w, tmp_path / "p.json", faces=(9,))
    with pytest.raises(InputError, match="see only the virtual projector"):
        calibrate_planes(tmp_path / "rig.json", w, "sdl:0", w, tmp_path / "p.json", faces=(7,))


def test_the_flag_bundle_names_faces_never_seen_together(tmp_path):
    """Three free-hand views cannot link every face: the refusal names them, nothing is
    written (a full measurement of the flag is tests/probe/test_flag_bundle.py's)."""
    from probescan.app.calibrate_probe import calibrate_flag

    make_world(tmp_path / "w.json", poses=3, press_interval_s=0.8,
               true_rig_out=tmp_path / "rig.json")  # fmt: skip
    w = f"sim:{tmp_path / 'w.json'}"
    seen = []
    with pytest.raises(EstimationError, match="never seen together with another face"):
        calibrate_flag(tmp_path / "rig.json", w, w, 3, tmp_path / "flag.json",
                       on_press=seen.append)  # fmt: skip
    assert len(seen) == 3 and all(r.reason or len(r.faces) >= 2 for r in seen)
    assert not (tmp_path / "flag.json").exists()
